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

/// Starts a received program: the controller runs the last `def … end` it got,
/// replacing the one that runs. A program the controller cannot compile is refused
/// (the old one stops all the same) with the line named in the log; in local
/// control every script is dropped, as a controller drops it, and only the log says
/// so.
fn run(text: &[u8], state: &SharedState) {
    let program = String::from_utf8_lossy(text).into_owned();
    let mut s = state.lock().expect("state lock");
    if !s.remote_control {
        s.log("script dropped: the robot is in local control (remote control is off)");
        return;
    }
    s.script = Some(program.clone());
    if !(program.trim_start().starts_with("def ") && program.trim_end().ends_with("end")) {
        // A bare statement runs as a one-line program and ends at once.
        s.stop_program("a one-line script ran");
        return;
    }
    s.stop_program("replaced by a new program");
    match Program::of_script(&program) {
        Ok(p) => {
            s.log(format!("program {} started", p.name()));
            s.program = Some(p);
            s.runtime_state = RuntimeState::Playing;
            s.outputs.insert("output_int_register_0".into(), ur_rtde::Value::Int32(1));
        }
        Err(e) => s.log(format!("script rejected: line {}: {}", e.line, e.message)),
    }
}
