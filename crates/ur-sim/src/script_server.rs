//! The script ports (primary 30001, secondary 30002, real-time 30003): a client
//! sends URScript text; a program `def name(): … end` replaces the running one.
//! (A real controller also streams robot-state packages on these ports; clients
//! that only upload scripts ignore them, and the simulator sends none.)

use crate::program::Program;
use crate::server::TcpServer;
use crate::state::SharedState;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::AsyncReadExt;
use tokio::net::TcpStream;
use ur_rtde::modes::RuntimeState;

/// A program is complete when no byte has arrived for this long (or the client
/// closed): URScript has no length prefix.
const QUIET: Duration = Duration::from_millis(100);

/// Starts a script port on `bind`.
pub async fn start(bind: &str, state: SharedState) -> std::io::Result<TcpServer> {
    TcpServer::start(bind, move |stream, _| serve(stream, Arc::clone(&state))).await
}

async fn serve(mut stream: TcpStream, state: SharedState) {
    let mut text = Vec::new();
    let mut chunk = [0u8; 8192];
    loop {
        match tokio::time::timeout(QUIET, stream.read(&mut chunk)).await {
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(n)) => text.extend_from_slice(&chunk[..n]),
            Err(_) if !text.is_empty() => {
                run(&text, &state);
                text.clear();
            }
            Err(_) => {}
        }
    }
    if !text.is_empty() {
        run(&text, &state);
    }
}

/// Starts a received program: the controller runs the last `def … end` it got.
fn run(text: &[u8], state: &SharedState) {
    let program = String::from_utf8_lossy(text).into_owned();
    let mut s = state.lock().expect("state lock");
    if program.trim_start().starts_with("def ") && program.trim_end().ends_with("end") {
        s.runtime_state = RuntimeState::Playing;
        s.program = Some(Program::of_script(&program));
        s.motion = None;
        s.outputs.insert("output_int_register_0".into(), ur_rtde::Value::Int32(1));
        s.outputs.insert(crate::program::pr3::OUT_STATE.into(), ur_rtde::Value::Int32(crate::program::pr3::STATE_IDLE));
        s.pr3_watchdog.1 = s.timestamp;
        s.script = Some(program);
    } else {
        // A bare statement runs as a one-line program and ends at once.
        s.script = Some(program);
        s.runtime_state = RuntimeState::Stopped;
    }
}
