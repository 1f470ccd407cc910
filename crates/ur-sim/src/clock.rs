//! The control cycle: every 2 ms the controller clock advances, the running program
//! takes a step and the servers may send state.

use crate::state::SharedState;
use std::time::Duration;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// The e-Series control cycle.
pub const CYCLE: Duration = Duration::from_millis(2);

/// Starts the clock: `timestamp` = cycles × 2 ms; the receiver sees the cycle count.
pub fn start(state: SharedState) -> (JoinHandle<()>, watch::Receiver<u64>) {
    let (tx, rx) = watch::channel(0u64);
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(CYCLE);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
        let mut cycle = 0u64;
        loop {
            tick.tick().await;
            cycle += 1;
            {
                let mut s = state.lock().expect("state lock");
                s.timestamp = cycle as f64 * CYCLE.as_secs_f64();
                crate::program::step(&mut s, CYCLE.as_secs_f64());
                // The servos follow the planner whatever the program does.
                s.track(CYCLE.as_secs_f64());
            }
            if tx.send(cycle).is_err() {
                return;
            }
        }
    });
    (task, rx)
}
