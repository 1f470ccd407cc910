//! The two tasks under a motion client: one receives every state package and keeps
//! the newest with the instant it arrived; one owns the socket's write half and
//! writes the current command every kick period and whenever it changes. So a
//! caller never writes to the socket itself: dropping a move's future cannot leave a
//! half-written frame, and the watchdog is kicked on time whether state packages
//! arrive or not.

use crate::session::{RtdeError, SessionReader, SessionWriter, StateSample};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use ur_rtde::control_program as reg;
use ur_rtde::Value;

/// What the client asks the control program for: the input registers' values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub command: i32,
    pub sequence: i32,
    pub target: [f64; 6],
    pub v: f64,
    pub a: f64,
    /// The client is gone: write this once more, then end.
    pub closing: bool,
}

impl Command {
    pub fn none(sequence: i32) -> Self {
        Self { command: reg::CMD_NONE, sequence, target: [0.0; 6], v: 0.0, a: 0.0, closing: false }
    }
}

/// A state package and when it arrived.
#[derive(Debug, Clone)]
pub struct Received {
    pub sample: StateSample,
    pub at: Instant,
}

/// Starts the receive task; it ends with the error that ended the stream.
pub fn spawn_reader(mut reader: SessionReader, tx: watch::Sender<Arc<Received>>) -> JoinHandle<RtdeError> {
    tokio::spawn(async move {
        loop {
            match reader.next().await {
                Ok(sample) => {
                    if tx.send(Arc::new(Received { sample, at: Instant::now() })).is_err() {
                        return RtdeError::Protocol { address: String::new(), what: "client dropped".into() };
                    }
                }
                Err(e) => return e,
            }
        }
    })
}

/// Starts the write task: every `kick` period (and at once on a change) it writes
/// the current command with a new watchdog value. When the newest state is older
/// than `stale_after`, or the receive task has ended, the client can no longer see
/// the arm: the task withdraws any move (writes no command, which makes the program
/// stop the arm at once) and keeps it withdrawn.
pub fn spawn_writer(
    mut writer: SessionWriter,
    commands: Arc<watch::Sender<Command>>,
    state: watch::Receiver<Arc<Received>>,
    kick: Duration,
    stale_after: Duration,
) -> JoinHandle<RtdeError> {
    let mut rx = commands.subscribe();
    tokio::spawn(async move {
        let mut watchdog = 0i32;
        loop {
            let closed = tokio::select! {
                changed = rx.changed() => changed.is_err(),
                _ = tokio::time::sleep(kick) => false,
            };
            let blind = state.borrow().at.elapsed() > stale_after || state.has_changed().is_err();
            if blind && commands.borrow().command != reg::CMD_NONE {
                commands.send_modify(|c| c.command = reg::CMD_NONE);
            }
            let c = *rx.borrow_and_update();
            watchdog = watchdog.wrapping_add(1);
            let mut values = vec![Value::Int32(c.command), Value::Int32(c.sequence), Value::Int32(watchdog)];
            values.extend(c.target.iter().chain([&c.v, &c.a]).map(|x| Value::Double(*x)));
            if let Err(e) = writer.send_inputs(0, &values).await {
                return e;
            }
            if closed || c.closing {
                return RtdeError::Protocol { address: String::new(), what: "client closed".into() };
            }
        }
    })
}
