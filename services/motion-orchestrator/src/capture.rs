//! CaptureAtMeasurementPose: the images a model of the recipe's object is trained
//! from are taken where inspections measure, at P0 (the empty platform for the
//! background, the object at placements across the view for the unlabeled
//! images). It needs no model, so it is how a new recipe gets its first one.

use crate::cell::Cell;
use crate::clients::Capture;
use crate::error::OrchestratorError;
use ur_kinematics::TcpPose;

/// Moves to the recipe's P0 (at its speed, else the cell's default) and captures.
pub async fn at_p0(cell: &Cell, recipe_name: &str) -> Result<(Capture, TcpPose), OrchestratorError> {
    let recipe = cell.clients.recipe(recipe_name, 0).await?;
    cell.robot.ensure_no_fault()?;
    let _activity = cell.begin(format!("capturing at P0 of {recipe_name}"))?;
    let (p0, _) = crate::teach::p0_of(cell, &recipe, false).await?;
    let speed = p0.speed.unwrap_or(cell.limits.default_speed);
    let (reached, _) = cell.robot.move_l(TcpPose(p0.tcp_pose), speed).await?;
    let capture = cell.clients.capture().await?;
    Ok((capture, reached))
}
