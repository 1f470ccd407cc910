//! Sending URScript to the controller's script port (secondary interface, 30002).

use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

/// The secondary interface, where a program is sent as text.
pub const SECONDARY_PORT: u16 = 30002;

/// Why a program was not sent.
#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    #[error("URScript program is not of the form `def name(): … end`: {0}")]
    Malformed(&'static str),
    #[error("script port {address}: {what} timed out after {seconds:.1} s")]
    Timeout { address: String, what: &'static str, seconds: f64 },
    #[error("script port {address}: {source}")]
    Io { address: String, source: std::io::Error },
}

/// Sends `program` (a whole `def …(): … end` program) to `address`; the controller
/// stops whatever program runs and starts this one.
pub async fn send_program(address: &str, program: &str, timeout: Duration) -> Result<(), ScriptError> {
    let trimmed = program.trim();
    if !trimmed.starts_with("def ") {
        return Err(ScriptError::Malformed("it does not start with `def`"));
    }
    if !trimmed.ends_with("end") {
        return Err(ScriptError::Malformed("it does not end with `end`"));
    }
    if !program.is_ascii() {
        return Err(ScriptError::Malformed("it has non-ASCII characters, which the controller rejects"));
    }
    let seconds = timeout.as_secs_f64();
    let io = |source| ScriptError::Io { address: address.to_string(), source };
    let mut stream = tokio::time::timeout(timeout, TcpStream::connect(address))
        .await
        .map_err(|_| ScriptError::Timeout { address: address.into(), what: "connect", seconds })?
        .map_err(io)?;
    let text = format!("{trimmed}\n");
    tokio::time::timeout(timeout, async {
        stream.write_all(text.as_bytes()).await?;
        stream.shutdown().await
    })
    .await
    .map_err(|_| ScriptError::Timeout { address: address.into(), what: "sending the program", seconds })?
    .map_err(io)
}
