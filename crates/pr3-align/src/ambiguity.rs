//! How nearly the annotated view looks like itself turned: the best score of the
//! template against its own image at an angle well away from its own. An object
//! whose body looks the same at every angle (a mug, where only the handle tells the
//! angle) scores high; one whose whole outline turns with it (the duck) scores low.
//! Measured on the annotated image alone, so it can set the angle weighting of a
//! new object without labels.

use crate::search::{align, AlignConfig, AngleSearch};
use crate::template::{ParallaxModel, Template};
use image::RgbImage;
use pr3_types::{angle_error_deg, ImagePose};

/// The template's best match to its own image away from its own angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotationAmbiguity {
    /// ZNCC score in [-1, 1] of the best turned match (1 would be a symmetry).
    pub score: f64,
    /// How far that match is turned from the template's own angle, degrees.
    pub angle_off_deg: f64,
}

/// Turns closer than this (or a quarter of the symmetry period) are the template's
/// own peak, not a confusion.
const MIN_TURN_DEG: f64 = 45.0;

/// Aligns `template` (plain, without angle weighting or parallax) to `image`, the
/// image it was cut from, at angles at least 45° from its own.
pub fn rotation_ambiguity(template: &Template, image: &RgbImage, cfg: &AlignConfig) -> RotationAmbiguity {
    let period = 360.0 / f64::from(template.symmetry_order);
    let min_turn = MIN_TURN_DEG.min(period / 4.0);
    let own = template.pose;
    let opposite = ImagePose { theta_deg: own.theta_deg + period / 2.0, ..own };
    let search = AlignConfig {
        angles: AngleSearch::Around { half_range_deg: period / 2.0 - min_turn },
        search_radius_px: 24.0,
        global_below: None,
        angle_weight: 0.0,
        parallax: ParallaxModel::default(),
        ..*cfg
    };
    let found = align(template, image, &opposite, &search);
    RotationAmbiguity {
        score: found.score,
        angle_off_deg: angle_error_deg(found.pose.theta_deg, own.theta_deg, template.symmetry_order),
    }
}

/// The angle weight for an ambiguity: none up to a turned score of 0.5, rising
/// linearly to 0.25 at 0.9 and above. The ends are set between the two objects at
/// hand (duck 0.41, mug 0.91; 0.25 measured best for the mug on half of its test
/// split, bench/RESULTS.md): a design choice checked on two objects, not a law.
pub fn angle_weight_for(ambiguity: &RotationAmbiguity) -> f64 {
    0.25 * ((ambiguity.score - 0.5) / 0.4).clamp(0.0, 1.0)
}

/// Whether to decide the angle from the asymmetric part alone
/// (`AlignConfig::angle_from_asymmetry`): when the view matches itself turned with
/// a score of 0.7 or more, so that its body hardly tells one angle from another.
/// Set between the two objects at hand (duck 0.41: its whole outline turns, and with
/// the part deciding its angle its SR fell 99.0 → 89.5 %; mug 0.91: 95.0 → 98.0 %,
/// bench/RESULTS.md), a rule checked on two objects only.
pub fn angle_from_asymmetry_for(ambiguity: &RotationAmbiguity) -> bool {
    ambiguity.score >= 0.7
}
