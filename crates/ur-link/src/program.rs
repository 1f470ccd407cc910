//! The project's control program: its text, generated with its watchdog time, and
//! an upload that waits until the controller plays it.

use crate::script::{send_program, ScriptError};
use crate::session::{RtdeConfig, RtdeError, RtdeSession};
use std::sync::LazyLock;
use std::time::{Duration, Instant};
use ur_rtde::control_program as reg;
use ur_rtde::modes::RuntimeState;
use ur_rtde::Value;

const TEMPLATE: &str = include_str!("pr3_control.script");

/// The control program with the default watchdog time ([`reg::DEFAULT_WATCHDOG_S`])
/// and instance number 0.
pub static CONTROL_PROGRAM: LazyLock<String> = LazyLock::new(|| control_program(reg::DEFAULT_WATCHDOG_S, 0));

/// The control program with a watchdog time of `watchdog_s` seconds (a move stops
/// when the client's watchdog register stands still that long: the arm decelerates
/// as the move would have, the program keeps running and reports it) and an
/// instance number it shows once ready, so an upload can tell its own start from
/// the program it replaced.
pub fn control_program(watchdog_s: f64, instance: i32) -> String {
    assert!(watchdog_s.is_finite() && watchdog_s > 0.0, "watchdog time {watchdog_s}: must be above 0");
    TEMPLATE.replace("{{WATCHDOG_S}}", &format!("{watchdog_s:?}")).replace("{{INSTANCE}}", &instance.to_string())
}

/// Why the control program is not running.
#[derive(Debug, thiserror::Error)]
pub enum UploadError {
    #[error(transparent)]
    Script(#[from] ScriptError),
    #[error(transparent)]
    Rtde(#[from] RtdeError),
    #[error(
        "the control program was sent but did not start within {seconds:.1} s (runtime state {state:?}, \
         identity register {id}): a controller in local control drops scripts without a word (switch it to \
         remote control), and a program it cannot compile is only named in its log"
    )]
    NotStarted { seconds: f64, state: RuntimeState, id: i32 },
}

/// Sends the control program (watchdog time `watchdog_s`) to the script port
/// `script_address` and waits, watching RTDE at `rtde_address`, until this very
/// upload plays and shows its identity; returns its instance number. Use it after
/// any stop of the program, and before a first move.
pub async fn upload_control_program(
    script_address: &str,
    rtde_address: &str,
    watchdog_s: f64,
    timeout: Duration,
) -> Result<i32, UploadError> {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default().subsec_nanos();
    let instance = ((nanos ^ std::process::id().rotate_left(16)) & 0x3fff_ffff) as i32 | 1;
    let program = control_program(watchdog_s, instance);
    // Read-only session (no inputs), so a motion client may hold the registers.
    let outputs = vec!["runtime_state".to_string(), reg::OUT_PROGRAM.to_string(), reg::OUT_INSTANCE.to_string()];
    let cfg = RtdeConfig {
        address: rtde_address.into(),
        frequency: 125.0,
        outputs,
        inputs: vec![],
        timeout,
        stale_after: timeout,
    };
    let mut session = RtdeSession::connect(&cfg).await?;
    send_program(script_address, &program, timeout).await?;
    let deadline = Instant::now() + timeout;
    let (mut state, mut id) = (RuntimeState::Stopped, 0);
    while Instant::now() < deadline {
        let sample = session.next().await?;
        state = match sample.get("runtime_state") {
            Some(Value::Uint32(n)) => RuntimeState::from_number(i64::from(*n)).unwrap_or(RuntimeState::Stopped),
            _ => RuntimeState::Stopped,
        };
        id = match sample.get(reg::OUT_PROGRAM) {
            Some(Value::Int32(n)) => *n,
            _ => 0,
        };
        let shown = match sample.get(reg::OUT_INSTANCE) {
            Some(Value::Int32(n)) => *n,
            _ => 0,
        };
        if state == RuntimeState::Playing && id == reg::PROGRAM_ID && shown == instance {
            return Ok(instance);
        }
    }
    Err(UploadError::NotStarted { seconds: timeout.as_secs_f64(), state, id })
}
