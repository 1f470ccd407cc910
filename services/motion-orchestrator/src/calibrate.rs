//! Calibrate: the affine camera model at P0 fitted from arm moves around P0 with
//! the object lying still (`active_motion::calibration::calibrate`): four
//! translations and two turns about the vertical through the TCP, plus P0 itself.
//! A fit the limits refuse is reported with its figures and nothing is written.

use crate::cell::Cell;
use crate::error::OrchestratorError;
use active_motion::calibration::{calibrate as fit_moves, ArmMove, FitLimits};
use active_motion::PlanarMotion;
use nalgebra::{Rotation2, Vector2};
use pr3_proto::v1::Outcome;
use pr3_store::recipes::CameraCalibration;
use pr3_store::RecipeRevision;
use pr3_types::ImagePose;
use ur_kinematics::TcpPose;

/// One calibration pose and what was seen there.
#[derive(Clone, Debug)]
pub struct Sample {
    pub tcp_pose: TcpPose,
    pub seen: ImagePose,
    pub score: f64,
    pub residual_px: f64,
}

pub struct Calibrated {
    pub calibration: CameraCalibration,
    pub samples: Vec<Sample>,
    pub revision: RecipeRevision,
}

/// The camera motions of a calibration: P0, ±`step` along x and y, ±`turn` about
/// the vertical through P0's TCP.
fn moves(p0: &TcpPose, step_m: f64, turn_deg: f64) -> Vec<PlanarMotion> {
    let shift = |x: f64, y: f64| PlanarMotion { angle: 0.0, translation: Vector2::new(x, y) };
    let centre = Vector2::new(p0.0[0], p0.0[1]);
    let turn = |deg: f64| {
        let angle = deg.to_radians();
        PlanarMotion { angle, translation: centre - Rotation2::new(angle) * centre }
    };
    vec![
        PlanarMotion::IDENTITY,
        shift(step_m, 0.0),
        shift(-step_m, 0.0),
        shift(0.0, step_m),
        shift(0.0, -step_m),
        turn(turn_deg),
        turn(-turn_deg),
    ]
}

pub async fn calibrate(
    cell: &Cell,
    recipe_name: &str,
    step_m: f64,
    turn_deg: f64,
    p0_from_arm: bool,
) -> Result<Calibrated, OrchestratorError> {
    if !(step_m.is_finite() && step_m > 0.0 && step_m <= 0.1) {
        return Err(OrchestratorError::invalid("step_m", format!("{step_m} m: expected (0, 0.1]")));
    }
    if !(turn_deg.is_finite() && turn_deg > 0.0 && turn_deg <= 30.0) {
        return Err(OrchestratorError::invalid("turn_deg", format!("{turn_deg}°: expected (0, 30]")));
    }
    let recipe = cell.clients.recipe(recipe_name, 0).await?;
    if recipe.recipe.model.is_empty() {
        return Err(OrchestratorError::NotSafeToMove(format!("recipe {recipe_name} names no model to measure with")));
    }
    cell.robot.ensure_no_fault()?;
    let _activity = cell.begin(format!("calibrating {recipe_name}"))?;
    let (p0, p0_taught) = crate::teach::p0_of(cell, &recipe, p0_from_arm).await?;
    let p0_pose = TcpPose(p0.tcp_pose);
    let speed = p0.speed.unwrap_or(cell.limits.default_speed);
    let mut samples = Vec::new();
    let mut arm_moves = Vec::new();
    for (i, motion) in moves(&p0_pose, step_m, turn_deg).into_iter().enumerate() {
        let target = motion.adapt(&p0_pose);
        cell.robot.move_l(target, speed).await?;
        let measurement = cell.measure(&recipe.recipe.model).await?;
        let measured = &measurement.estimate.measured;
        if measured.outcome != Outcome::Found {
            cell.robot.move_l(p0_pose, speed).await?;
            return Err(OrchestratorError::NotSafeToMove(format!(
                "calibration pose {i} ({:?}): the pose is {} ({}); the object must be seen whole from every \
                 calibration pose (a smaller step_m keeps it in view)",
                target.0,
                measured.outcome.as_str_name(),
                measured.reason
            )));
        }
        arm_moves.push(ArmMove { camera_motion: motion, image: Vector2::new(measured.pose.u, measured.pose.v) });
        samples.push(Sample { tcp_pose: target, seen: measured.pose, score: measured.score, residual_px: 0.0 });
    }
    cell.robot.move_l(p0_pose, speed).await?;
    let fit = fit_moves(&arm_moves, &FitLimits::default())
        .map_err(|e| OrchestratorError::NotSafeToMove(format!("calibration refused: {e}")))?;
    for (sample, residual) in samples.iter_mut().zip(&fit.fit.residuals_px) {
        sample.residual_px = *residual;
    }
    let k = fit.fit.camera.k;
    let calibration = CameraCalibration {
        k: [k[(0, 0)], k[(0, 1)], k[(1, 0)], k[(1, 1)]],
        u0: fit.fit.camera.offset.x,
        v0: fit.fit.camera.offset.y,
        rms_residual_px: fit.fit.rms_px,
        max_residual_px: fit.fit.max_px,
        condition: fit.fit.condition,
        samples: samples.len() as u32,
        method: format!(
            "{} arm moves around P0 (±{step_m} m along x and y, ±{turn_deg}° about the vertical)",
            samples.len()
        ),
        calibrated_at_ms: crate::inspect::now_ms(),
        camera_in_flange: None,
    };
    let update = pr3_store::Recipe {
        calibration: Some(calibration.clone()),
        measurement: Some(p0),
        ..pr3_store::Recipe::default()
    };
    let mut fields = vec!["calibration"];
    if p0_taught {
        fields.push("measurement");
    }
    let change = format!("calibrated: {:.3} px RMS over {} poses", calibration.rms_residual_px, samples.len());
    let revision = cell.clients.update_recipe(recipe_name, recipe.revision, &update, &fields, &change).await?;
    tracing::info!(
        recipe = recipe_name,
        revision = revision.revision,
        rms_px = calibration.rms_residual_px,
        "calibrated"
    );
    Ok(Calibrated { calibration, samples, revision })
}
