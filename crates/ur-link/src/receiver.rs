//! The receive loop: the latest robot state in a watch channel, a stale stream
//! noticed, the connection re-established with backoff.

use crate::session::{RtdeConfig, RtdeSession, StateSample};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// What the loop knows now.
#[derive(Debug, Clone, Default)]
pub struct LinkState {
    /// The newest data package (kept when the link drops, with `connected` false).
    pub sample: Option<Arc<StateSample>>,
    pub connected: bool,
    /// The last session ended because the stream went silent.
    pub stale: bool,
    /// Sessions started so far.
    pub sessions: u64,
    /// The last error, for display.
    pub last_error: Option<String>,
}

const BACKOFF_MIN: Duration = Duration::from_millis(50);
const BACKOFF_MAX: Duration = Duration::from_secs(2);

/// Starts the loop; it runs until the returned handle is aborted or every
/// receiver is dropped.
pub fn spawn_receiver(cfg: RtdeConfig) -> (watch::Receiver<LinkState>, JoinHandle<()>) {
    let (tx, rx) = watch::channel(LinkState::default());
    let task = tokio::spawn(async move {
        let mut backoff = BACKOFF_MIN;
        loop {
            match RtdeSession::connect(&cfg).await {
                Ok(mut session) => {
                    backoff = BACKOFF_MIN;
                    tx.send_modify(|s| {
                        s.connected = true;
                        s.stale = false;
                        s.sessions += 1;
                    });
                    loop {
                        match session.next().await {
                            Ok(sample) => {
                                let sample = Arc::new(sample);
                                tx.send_modify(|s| s.sample = Some(sample));
                            }
                            Err(e) => {
                                let stale = matches!(e, crate::RtdeError::Stale { .. });
                                tracing::warn!("RTDE session ended: {e}");
                                tx.send_modify(|s| {
                                    s.connected = false;
                                    s.stale = stale;
                                    s.last_error = Some(e.to_string());
                                });
                                break;
                            }
                        }
                    }
                }
                Err(e) => {
                    tx.send_modify(|s| {
                        s.connected = false;
                        s.last_error = Some(e.to_string());
                    });
                }
            }
            if tx.is_closed() {
                return;
            }
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(BACKOFF_MAX);
        }
    });
    (rx, task)
}
