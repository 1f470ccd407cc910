//! The verdict on a pose: may a cell act on it? The alignment's doubt first (its
//! words are `pr3 predict`'s), then the request's placement window.

use pr3_align::{Acceptance, Doubt};
use pr3_net::Estimate;
use pr3_types::{angle_error_deg, ImagePose};

/// Whether a pose may be acted on (proto `pr3.v1.Outcome`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Found,
    NotFound,
    Ambiguous,
    OutOfRange,
    Unjudged,
}

/// Where the object may lie: around `reference`, at most `max_offset_px` native
/// pixels away and `max_angle_deg` turned (modulo the symmetry); a bound of 0 is
/// none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacementWindow {
    pub reference: ImagePose,
    pub max_offset_px: f64,
    pub max_angle_deg: f64,
}

/// The outcome of `estimate` and, unless it is [`Outcome::Found`], why.
pub fn judge(
    estimate: &Estimate,
    accept: Option<&Acceptance>,
    window: Option<&PlacementWindow>,
    symmetry_order: u32,
) -> (Outcome, String) {
    let (Some(found), Some(accept)) = (estimate.alignment, accept) else {
        return (Outcome::Unjudged, "the model does not judge its poses (trained without template alignment)".into());
    };
    if let Some(doubt) = estimate.doubt {
        let outcome = match doubt {
            Doubt::LowScore => Outcome::NotFound,
            Doubt::AnglePartUnseen
            | Doubt::AmbiguousAngle
            | Doubt::HalfTurnTwin
            | Doubt::AmbiguousPosition
            | Doubt::BarePlatform => Outcome::Ambiguous,
        };
        return (outcome, doubt.explain(&found, accept));
    }
    if let Some(window) = window {
        let pose = estimate.pose;
        let offset = (pose.u - window.reference.u).hypot(pose.v - window.reference.v);
        if window.max_offset_px > 0.0 && offset > window.max_offset_px {
            return (
                Outcome::OutOfRange,
                format!(
                    "the object lies {offset:.1} px from the window's reference ({:.1}, {:.1}), at most {:.1} px allowed",
                    window.reference.u, window.reference.v, window.max_offset_px
                ),
            );
        }
        let turned = angle_error_deg(pose.theta_deg, window.reference.theta_deg, symmetry_order);
        if window.max_angle_deg > 0.0 && turned > window.max_angle_deg {
            return (
                Outcome::OutOfRange,
                format!(
                    "the object is turned {turned:.1}° from the window's reference angle {:.1}°, at most {:.1}° allowed",
                    window.reference.theta_deg, window.max_angle_deg
                ),
            );
        }
    }
    (Outcome::Found, String::new())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pr3_align::Alignment;

    fn aligned(score: f64, margin: f64) -> Estimate {
        let pose = ImagePose::new(100.0, 80.0, 350.0);
        let alignment = Alignment {
            pose,
            score,
            angle_margin: Some(margin),
            part_score: None,
            twin_margin: None,
            position_margin: None,
            scale: None,
            bare_share: None,
        };
        Estimate { pose, network: pose, alignment: Some(alignment), doubt: alignment.doubt(&Acceptance::default()) }
    }

    #[test]
    fn the_doubt_decides_before_the_window() {
        let accept = Acceptance::default();
        let window =
            PlacementWindow { reference: ImagePose::new(0.0, 0.0, 0.0), max_offset_px: 1.0, max_angle_deg: 1.0 };
        let (outcome, reason) = judge(&aligned(0.2, 0.3), Some(&accept), Some(&window), 1);
        assert_eq!(outcome, Outcome::NotFound);
        assert!(reason.contains("alignment score 0.200"), "{reason}");
        let (outcome, reason) = judge(&aligned(0.9, 0.001), Some(&accept), None, 1);
        assert_eq!(outcome, Outcome::Ambiguous);
        assert!(reason.contains("hardly tells this angle"), "{reason}");
    }

    #[test]
    fn the_window_bounds_position_and_angle_modulo_the_symmetry() {
        let accept = Acceptance::default();
        let estimate = aligned(0.9, 0.3);
        let near =
            PlacementWindow { reference: ImagePose::new(103.0, 84.0, 5.0), max_offset_px: 6.0, max_angle_deg: 20.0 };
        assert_eq!(judge(&estimate, Some(&accept), Some(&near), 1).0, Outcome::Found);
        let tight = PlacementWindow { max_offset_px: 4.0, ..near };
        let (outcome, reason) = judge(&estimate, Some(&accept), Some(&tight), 1);
        assert_eq!(outcome, Outcome::OutOfRange);
        assert!(reason.contains("5.0 px"), "{reason}");
        // 350° against 170°: 180° apart, the same pose for a two-fold symmetric object.
        let flipped =
            PlacementWindow { reference: ImagePose::new(100.0, 80.0, 170.0), max_offset_px: 0.0, max_angle_deg: 5.0 };
        assert_eq!(judge(&estimate, Some(&accept), Some(&flipped), 1).0, Outcome::OutOfRange);
        assert_eq!(judge(&estimate, Some(&accept), Some(&flipped), 2).0, Outcome::Found);
    }

    #[test]
    fn a_model_without_alignment_is_unjudged() {
        let pose = ImagePose::new(1.0, 2.0, 3.0);
        assert_eq!(judge(&Estimate::unaligned(pose), None, None, 1).0, Outcome::Unjudged);
    }
}
