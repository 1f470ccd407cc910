//! The learning-rate schedule: a pure function of the step.

/// Cosine decay from `base` to `base·floor` over `total` steps, after a linear
/// warm-up of `warmup` steps. Used within each stage (supervised, fine-tuning).
pub fn learning_rate(base: f64, step: usize, total: usize, warmup: usize, floor: f64) -> f64 {
    if step < warmup {
        return base * (step + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1);
    let progress = ((step - warmup) as f64 / span as f64).min(1.0);
    base * (floor + (1.0 - floor) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_up_then_decays_to_the_floor() {
        assert!((learning_rate(1.0, 0, 100, 10, 0.1) - 0.1).abs() < 1e-12);
        assert!((learning_rate(1.0, 9, 100, 10, 0.1) - 1.0).abs() < 1e-12);
        assert!((learning_rate(1.0, 10, 100, 10, 0.1) - 1.0).abs() < 1e-12);
        assert!((learning_rate(1.0, 100, 100, 10, 0.1) - 0.1).abs() < 1e-12);
        assert!(learning_rate(1.0, 55, 100, 10, 0.1) < 0.6);
    }
}
