//! The speed slider over RTDE (`speed_slider_mask`, `speed_slider_fraction`): the
//! fraction of programmed speed every motion runs at, as the pendant's slider sets
//! it. Read it back as `speed_scaling` / `target_speed_fraction`.

use crate::session::{RtdeConfig, RtdeError, RtdeSession};
use std::time::Duration;
use ur_rtde::Value;

/// Why the slider was not set.
#[derive(Debug, thiserror::Error)]
pub enum SliderError {
    #[error("speed slider {0}: must be 0-1")]
    OutOfRange(f64),
    #[error(transparent)]
    Rtde(#[from] RtdeError),
}

/// Sets the speed slider of the controller at `address` (RTDE, 30004) to
/// `fraction`, through a short session of its own (the slider inputs are not the
/// motion client's, so this works beside it).
pub async fn set_speed_slider(address: &str, fraction: f64, timeout: Duration) -> Result<(), SliderError> {
    if !(fraction.is_finite() && (0.0..=1.0).contains(&fraction)) {
        return Err(SliderError::OutOfRange(fraction));
    }
    let mut cfg = RtdeConfig::orchestrator(address, 125.0);
    cfg.outputs = vec!["target_speed_fraction".into()];
    cfg.inputs = vec![vec!["speed_slider_mask".into(), "speed_slider_fraction".into()]];
    cfg.timeout = timeout;
    let mut session = RtdeSession::connect(&cfg).await?;
    session.send_inputs(0, &[Value::Uint32(1), Value::Double(fraction)]).await?;
    // Wait until the controller shows it, so the caller's next move runs at it.
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        if let Some(Value::Double(f)) = session.next().await?.get("target_speed_fraction") {
            if (f - fraction).abs() < 1e-9 {
                return Ok(());
            }
        }
        if tokio::time::Instant::now() > deadline {
            return Err(SliderError::Rtde(RtdeError::Timeout {
                address: address.into(),
                what: "the speed slider to take the new value".into(),
                seconds: timeout.as_secs_f64(),
            }));
        }
    }
}
