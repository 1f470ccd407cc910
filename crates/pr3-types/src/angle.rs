//! Angles on the circle, in degrees.

/// Wraps an angle into [0, 360).
pub fn wrap_deg_360(deg: f64) -> f64 {
    let w = deg.rem_euclid(360.0);
    // rem_euclid can return 360.0 for tiny negative inputs through rounding.
    if w >= 360.0 {
        0.0
    } else {
        w
    }
}

/// Wraps an angle into [-180, 180).
pub fn wrap_deg_signed(deg: f64) -> f64 {
    (deg + 180.0).rem_euclid(360.0) - 180.0
}

/// The absolute angle error between a prediction and the truth for an object of
/// rotational symmetry order `symmetry` (1 = none): a prediction that differs by a
/// multiple of 360/k is exact. The result lies in [0, 180/k].
pub fn angle_error_deg(predicted: f64, truth: f64, symmetry: u32) -> f64 {
    let period = 360.0 / symmetry.max(1) as f64;
    let d = (predicted - truth).rem_euclid(period);
    d.min(period - d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_across_zero() {
        assert_eq!(angle_error_deg(359.0, 1.0, 1), 2.0);
        assert_eq!(angle_error_deg(1.0, 359.0, 1), 2.0);
        assert_eq!(angle_error_deg(-90.0, 270.0, 1), 0.0);
        assert_eq!(angle_error_deg(0.0, 180.0, 1), 180.0);
    }

    #[test]
    fn symmetric_answers_are_not_punished() {
        assert!(angle_error_deg(10.0, 190.0, 2) < 1e-12);
        assert!((angle_error_deg(10.0, 195.0, 2) - 5.0).abs() < 1e-12);
        assert!((angle_error_deg(0.0, 125.0, 4) - 35.0).abs() < 1e-12);
    }

    #[test]
    fn wrap_ranges() {
        assert_eq!(wrap_deg_360(-30.0), 330.0);
        assert_eq!(wrap_deg_360(720.0), 0.0);
        assert_eq!(wrap_deg_signed(190.0), -170.0);
        assert_eq!(wrap_deg_signed(-180.0), -180.0);
    }
}
