//! From the pose measured at P0 to the planar motion D the taught viewpoints are
//! adapted by, or the reason not to move: a pose the pose service did not call
//! FOUND, a score under the recipe's minimum, or a placement outside the recipe's
//! window (both measured on the platform, in metres and degrees, through the
//! recipe's calibration).

use active_motion::{AffineCamera, PlanarMotion, PlanarPose};
use nalgebra::{Matrix2, Vector2};
use pr3_proto::v1::Outcome;
use pr3_store::recipes::CameraCalibration;
use pr3_store::Recipe;
use pr3_types::ImagePose;
use std::f64::consts::TAU;

/// What the pose service answered at P0.
#[derive(Clone, Debug, PartialEq)]
pub struct Measured {
    pub pose: ImagePose,
    pub score: f64,
    pub outcome: Outcome,
    /// The service's reason for an outcome other than FOUND.
    pub reason: String,
}

/// Where the object is and how it moved since teaching.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub current: PlanarPose,
    pub reference: PlanarPose,
    /// From the reference placement to the current one (eq. 11).
    pub motion: PlanarMotion,
    /// Distance between the two positions (m) and the turn (degrees, (−180, 180]).
    pub offset_m: f64,
    pub turn_deg: f64,
}

/// Why an inspection does not move past P0.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error("the recipe is not ready for inspections: it lacks {}", .0.join("; "))]
    RecipeIncomplete(Vec<&'static str>),
    #[error("the recipe's calibration is unusable: {0}")]
    Calibration(String),
    #[error("the pose is {outcome}, not FOUND: {reason}")]
    Doubtful { outcome: &'static str, reason: String },
    #[error("the pose's score {score:.3} is under the recipe's minimum {min:.3}")]
    LowScore { score: f64, min: f64 },
    #[error("the object lies {offset_mm:.1} mm from its taught position; the recipe allows {max_mm:.1} mm")]
    TooFar { offset_mm: f64, max_mm: f64 },
    #[error("the object is turned {turn_deg:.1}° from its taught angle; the recipe allows {max_deg:.1}°")]
    TurnedTooFar { turn_deg: f64, max_deg: f64 },
}

/// The recipe's affine camera model at P0.
pub fn camera(calibration: &CameraCalibration) -> Result<AffineCamera, Refusal> {
    let [a, b, c, d] = calibration.k;
    AffineCamera::new(Matrix2::new(a, b, c, d), Vector2::new(calibration.u0, calibration.v0))
        .map_err(|e| Refusal::Calibration(e.to_string()))
}

/// Judges `measured` against `recipe` (whose object has rotational symmetry of
/// `symmetry_order`: its equivalent angle nearest the taught one is taken, so a
/// symmetric object is never turned further than it needs).
pub fn judge(recipe: &Recipe, measured: &Measured, symmetry_order: u32) -> Result<Placement, Refusal> {
    let missing = recipe.missing();
    if !missing.is_empty() {
        return Err(Refusal::RecipeIncomplete(missing));
    }
    let (Some(calibration), Some(reference), Some(window)) = (&recipe.calibration, &recipe.reference, &recipe.window)
    else {
        unreachable!("missing() checked these");
    };
    if measured.outcome != Outcome::Found {
        let outcome = measured.outcome.as_str_name().trim_start_matches("OUTCOME_");
        return Err(Refusal::Doubtful { outcome, reason: measured.reason.clone() });
    }
    if !(measured.score >= recipe.min_score) {
        return Err(Refusal::LowScore { score: measured.score, min: recipe.min_score });
    }
    let camera = camera(calibration)?;
    let reference = camera.placement(&ImagePose::new(reference.u, reference.v, reference.theta_deg));
    let mut current = camera.placement(&measured.pose);
    current.alpha = nearest_equivalent(current.alpha, reference.alpha, symmetry_order.max(1));
    let motion = PlanarMotion::between(&reference, &current);
    let offset_m = Vector2::new(current.x - reference.x, current.y - reference.y).norm();
    let turn_deg = motion.angle.to_degrees();
    if offset_m > window.max_offset_m {
        return Err(Refusal::TooFar { offset_mm: offset_m * 1e3, max_mm: window.max_offset_m * 1e3 });
    }
    if turn_deg.abs() > window.max_angle_deg {
        return Err(Refusal::TurnedTooFar { turn_deg, max_deg: window.max_angle_deg });
    }
    Ok(Placement { current, reference, motion, offset_m, turn_deg })
}

/// Of the angles `alpha + k·2π/order`, the one nearest `target`.
fn nearest_equivalent(alpha: f64, target: f64, order: u32) -> f64 {
    let step = TAU / f64::from(order);
    (0..order)
        .map(|k| alpha + f64::from(k) * step)
        .min_by(|a, b| circular_distance(*a, target).total_cmp(&circular_distance(*b, target)))
        .expect("order ≥ 1")
}

fn circular_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pr3_store::recipes::{PlacementWindow, ReferencePose, Viewpoint};

    /// 4000 px/m, image +u along base +x, image −v along base +y, (u0, v0) where the
    /// base origin would be seen.
    fn recipe() -> Recipe {
        let viewpoint = |name: &str| Viewpoint { name: name.into(), ..Viewpoint::default() };
        Recipe {
            object: "duck".into(),
            model: "duck@1".into(),
            min_score: 0.5,
            window: Some(PlacementWindow { max_offset_m: 0.03, max_angle_deg: 90.0 }),
            calibration: Some(CameraCalibration {
                k: [4000.0, 0.0, 0.0, -4000.0],
                u0: 448.0,
                v0: 300.0 - 4000.0 * 0.45,
                ..CameraCalibration::default()
            }),
            measurement: Some(viewpoint("P0")),
            reference: Some(ReferencePose {
                u: 448.0,
                v: 300.0,
                theta_deg: 0.0,
                score: 0.9,
                ..ReferencePose::default()
            }),
            viewpoints: vec![viewpoint("top")],
        }
    }

    fn found(u: f64, v: f64, theta_deg: f64) -> Measured {
        Measured { pose: ImagePose::new(u, v, theta_deg), score: 0.8, outcome: Outcome::Found, reason: String::new() }
    }

    #[test]
    fn a_found_pose_inside_the_window_gives_the_platform_motion() {
        // 40 px right and 20 px up in the image: 10 mm along +x, 5 mm along +y; 30° turn.
        let placement = judge(&recipe(), &found(488.0, 280.0, 30.0), 1).unwrap();
        assert!((placement.reference.y + 0.45).abs() < 1e-12, "{placement:?}");
        assert!((placement.current.x - 0.010).abs() < 1e-12 && (placement.current.y + 0.445).abs() < 1e-12);
        assert!((placement.turn_deg - 30.0).abs() < 1e-9 && (placement.offset_m - 0.010f64.hypot(0.005)).abs() < 1e-12);
        // D takes the reference placement onto the current one.
        let moved = placement.motion.apply_placement(&placement.reference);
        assert!((moved.x - placement.current.x).abs() < 1e-12 && (moved.y - placement.current.y).abs() < 1e-12);
    }

    #[test]
    fn doubt_a_low_score_and_a_placement_outside_the_window_refuse() {
        let mut doubtful = found(448.0, 300.0, 0.0);
        doubtful.outcome = Outcome::Ambiguous;
        doubtful.reason = "head and tail score alike".into();
        let refusal = judge(&recipe(), &doubtful, 1).unwrap_err().to_string();
        assert_eq!(refusal, "the pose is AMBIGUOUS, not FOUND: head and tail score alike");
        let mut low = found(448.0, 300.0, 0.0);
        low.score = 0.3;
        assert!(matches!(judge(&recipe(), &low, 1), Err(Refusal::LowScore { .. })));
        let far = judge(&recipe(), &found(448.0 + 160.0, 300.0, 0.0), 1).unwrap_err().to_string();
        assert_eq!(far, "the object lies 40.0 mm from its taught position; the recipe allows 30.0 mm");
        let turned = judge(&recipe(), &found(448.0, 300.0, 120.0), 1).unwrap_err().to_string();
        assert!(turned.starts_with("the object is turned 120.0°"), "{turned}");
        let mut incomplete = recipe();
        incomplete.viewpoints.clear();
        assert!(matches!(judge(&incomplete, &found(448.0, 300.0, 0.0), 1), Err(Refusal::RecipeIncomplete(_))));
    }

    #[test]
    fn a_symmetric_object_is_turned_the_short_way() {
        // Order 2: 170° and −10° are the same placement; the short turn is taken.
        let placement = judge(&recipe(), &found(448.0, 300.0, 170.0), 2).unwrap();
        assert!((placement.turn_deg + 10.0).abs() < 1e-9, "{}", placement.turn_deg);
        assert!(judge(&recipe(), &found(448.0, 300.0, 170.0), 1).is_err(), "an asymmetric one turned 170° is outside");
    }
}
