//! Recipes: what the cell knows about one object type, taught once. A recipe's
//! revisions are immutable: every change (a calibration, a new reference pose, a
//! re-taught viewpoint, a rollback) makes the next revision, and an inspection run
//! names the revision it used. An update carries the revision it was made on and
//! is refused when another change got in first.

use crate::registry::validate_name;
use crate::StoreError;
use serde::{Deserialize, Serialize};

/// A TCP pose as the UR controller writes it: x, y, z in metres, then the rotation
/// vector rx, ry, rz (axis times angle, radians), in the robot base frame.
pub type TcpPose = [f64; 6];

/// The affine camera model at P0 (eq. 9, `[u v]ᵀ = K·[x y]ᵀ + [u0 v0]ᵀ`, platform
/// x, y in the base frame in metres, u, v in pixels) with how well it was fitted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// K row by row (px/m): k11, k12, k21, k22.
    pub k: [f64; 4],
    pub u0: f64,
    pub v0: f64,
    /// Root-mean-square and largest residual of the fit (px).
    pub rms_residual_px: f64,
    pub max_residual_px: f64,
    /// The spread condition of the samples (1: ideal; large: badly spread).
    pub condition: f64,
    /// Samples the fit used.
    pub samples: u32,
    /// How it was obtained, in words (`arm moves around P0`, `from the pinhole
    /// intrinsics and heights`).
    pub method: String,
    /// Milliseconds since the Unix epoch.
    pub calibrated_at_ms: i64,
    /// The camera's pose in the flange frame (hand-eye), when known.
    pub camera_in_flange: Option<TcpPose>,
}

/// A taught arm pose: where the camera goes, with the joint configuration it was
/// taught in (the inverse kinematics of an adapted pose is chosen near it).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Viewpoint {
    /// Unique within the recipe; the run report and the images are named by it.
    pub name: String,
    pub tcp_pose: TcpPose,
    /// Joint angles (rad), base to wrist 3.
    pub joints: [f64; 6],
    /// Tool speed to move there (m/s); `None`: the orchestrator's default.
    pub speed: Option<f64>,
    /// The image captured there at teach time (hex SHA-256 of its bytes), the
    /// reference an inspection image is compared with.
    pub image_sha256: Option<String>,
}

/// The object's pose measured at P0 when the viewpoints were taught (u_T, v_T, θ_T).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferencePose {
    pub u: f64,
    pub v: f64,
    pub theta_deg: f64,
    /// The pose service's score for it, in [0, 1].
    pub score: f64,
    /// The image it was measured on (hex SHA-256 of its bytes).
    pub image_sha256: String,
    /// The model that measured it (`sha256:...`, with its name and version).
    pub model_id: String,
    pub measured_at_ms: i64,
}

/// How far a placement may be from the reference pose for the cell to act on it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlacementWindow {
    /// Largest distance of the object's position from the reference position, on
    /// the platform (m).
    pub max_offset_m: f64,
    /// Largest turn from the reference angle (degrees, in (0, 180]).
    pub max_angle_deg: f64,
}

/// One revision's content. Fields not yet taught are empty; [`Recipe::missing`]
/// says what an inspection still needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Recipe {
    /// The object type (the model's data set name).
    pub object: String,
    /// The model that measures poses: `NAME`, `NAME@VERSION` or `NAME@ALIAS`.
    pub model: String,
    /// Poses scored under this are not acted on.
    pub min_score: f64,
    pub window: Option<PlacementWindow>,
    pub calibration: Option<CameraCalibration>,
    /// P0, where the camera measures the object's pose.
    pub measurement: Option<Viewpoint>,
    pub reference: Option<ReferencePose>,
    /// P_T1..N, visited in this order.
    pub viewpoints: Vec<Viewpoint>,
}

/// Most viewpoints one recipe holds.
pub const MAX_VIEWPOINTS: usize = 200;

impl Recipe {
    /// What an inspection still needs, in words (empty: ready).
    pub fn missing(&self) -> Vec<&'static str> {
        let mut missing = Vec::new();
        if self.calibration.is_none() {
            missing.push("the camera calibration (Calibrate)");
        }
        if self.measurement.is_none() {
            missing.push("the measurement viewpoint P0");
        }
        if self.model.is_empty() {
            missing.push("the model");
        }
        if self.window.is_none() {
            missing.push("the placement window");
        }
        if self.reference.is_none() {
            missing.push("the reference pose (BeginTeach)");
        }
        if self.viewpoints.is_empty() {
            missing.push("at least one taught viewpoint (RecordViewpoint)");
        }
        missing
    }

    /// Every image the revision refers to (hex SHA-256).
    pub fn images(&self) -> Vec<&str> {
        let reference = self.reference.iter().map(|r| r.image_sha256.as_str());
        let viewpoints = self.viewpoints.iter().chain(&self.measurement).filter_map(|v| v.image_sha256.as_deref());
        reference.chain(viewpoints).collect()
    }

    /// Checks every field; the error names the first wrong one by its path in the
    /// API (`viewpoints[2].speed`, `calibration.k`).
    pub fn validate(&self) -> Result<(), StoreError> {
        validate_name("object", &self.object)?;
        if !self.model.is_empty() {
            let (name, selector) = self.model.split_once('@').unwrap_or((&self.model, "latest"));
            validate_name("model", name)?;
            validate_name("model", selector)?;
        }
        check(self.min_score.is_finite() && (0.0..=1.0).contains(&self.min_score), "min_score", || {
            format!("{} is not in [0, 1]", self.min_score)
        })?;
        if let Some(window) = &self.window {
            positive("window.max_offset_m", window.max_offset_m)?;
            positive("window.max_angle_deg", window.max_angle_deg)?;
            check(window.max_angle_deg <= 180.0, "window.max_angle_deg", || {
                format!("{} is more than 180", window.max_angle_deg)
            })?;
        }
        if let Some(c) = &self.calibration {
            finite_all("calibration.k", &c.k)?;
            let det = c.k[0] * c.k[3] - c.k[1] * c.k[2];
            check(det.abs() > 1e-9, "calibration.k", || {
                format!("{:?} is singular (det {det:.3e}): it maps no image point to the platform", c.k)
            })?;
            finite_all("calibration.u0", &[c.u0, c.v0])?;
            for (field, value) in [
                ("calibration.rms_residual_px", c.rms_residual_px),
                ("calibration.max_residual_px", c.max_residual_px),
                ("calibration.condition", c.condition),
            ] {
                check(value.is_finite() && value >= 0.0, field, || format!("{value} is not a number ≥ 0"))?;
            }
            if let Some(pose) = &c.camera_in_flange {
                finite_all("calibration.camera_in_flange", pose)?;
            }
        }
        if let Some(p0) = &self.measurement {
            viewpoint("measurement", p0)?;
        }
        if let Some(r) = &self.reference {
            finite_all("reference", &[r.u, r.v, r.theta_deg])?;
            check(r.score.is_finite() && (0.0..=1.0).contains(&r.score), "reference.score", || {
                format!("{} is not in [0, 1]", r.score)
            })?;
            sha256("reference.image_sha256", &r.image_sha256)?;
            check(!r.model_id.is_empty(), "reference.model_id", || "is empty: which model measured it?".into())?;
        }
        check(self.viewpoints.len() <= MAX_VIEWPOINTS, "viewpoints", || {
            format!("{} viewpoints: at most {MAX_VIEWPOINTS}", self.viewpoints.len())
        })?;
        for (i, v) in self.viewpoints.iter().enumerate() {
            viewpoint(&format!("viewpoints[{i}]"), v)?;
            if let Some(first) = self.viewpoints[..i].iter().position(|w| w.name == v.name) {
                return Err(invalid(
                    format!("viewpoints[{i}].name"),
                    format!("{:?} is already viewpoint {first}'s name", v.name),
                ));
            }
        }
        Ok(())
    }
}

fn viewpoint(path: &str, v: &Viewpoint) -> Result<(), StoreError> {
    validate_name("name", &v.name).map_err(|e| match e {
        StoreError::Invalid { reason, .. } => invalid(format!("{path}.name"), reason),
        other => other,
    })?;
    finite_all(&format!("{path}.tcp_pose"), &v.tcp_pose)?;
    finite_all(&format!("{path}.joints"), &v.joints)?;
    if let Some(speed) = v.speed {
        positive(&format!("{path}.speed"), speed)?;
    }
    if let Some(sha) = &v.image_sha256 {
        sha256(&format!("{path}.image_sha256"), sha)?;
    }
    Ok(())
}

/// Whether `text` is a hex SHA-256 as the artifact store writes it.
pub fn is_sha256(text: &str) -> bool {
    text.len() == 64 && text.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

fn sha256(path: &str, text: &str) -> Result<(), StoreError> {
    check(is_sha256(text), path, || format!("{text:?} is not a lowercase hex SHA-256 (64 digits)"))
}

fn finite_all(path: &str, values: &[f64]) -> Result<(), StoreError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(invalid(path.into(), format!("element {i} is {}", values[i]))),
        None => Ok(()),
    }
}

fn positive(path: &str, value: f64) -> Result<(), StoreError> {
    check(value.is_finite() && value > 0.0, path, || format!("{value} is not a number > 0"))
}

fn check(ok: bool, path: &str, reason: impl FnOnce() -> String) -> Result<(), StoreError> {
    if ok {
        Ok(())
    } else {
        Err(invalid(path.into(), reason()))
    }
}

/// Field paths are built at run time (`viewpoints[3].speed`); the error keeps them.
fn invalid(path: String, reason: String) -> StoreError {
    StoreError::InvalidPath { path, reason }
}

/// One revision of a recipe.
#[derive(Clone, Debug, PartialEq)]
pub struct RecipeRevision {
    pub name: String,
    /// From 1, never reused.
    pub revision: u32,
    /// What it changed, in words.
    pub change: String,
    pub recipe: Recipe,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
}

/// The teach store's operations, on any backend. Every write validates the
/// recipe first ([`Recipe::validate`]).
#[async_trait::async_trait]
pub trait RecipeStore: Send + Sync {
    /// Creates a recipe: revision 1.
    async fn create_recipe(&self, name: &str, recipe: Recipe, change: &str) -> Result<RecipeRevision, StoreError>;
    /// One revision; `None`: the latest.
    async fn recipe(&self, name: &str, revision: Option<u32>) -> Result<RecipeRevision, StoreError>;
    /// Every recipe's latest revision, by name.
    async fn list_recipes(&self) -> Result<Vec<RecipeRevision>, StoreError>;
    /// Every revision of one recipe, oldest first.
    async fn history(&self, name: &str) -> Result<Vec<RecipeRevision>, StoreError>;
    /// Records `recipe` as the revision after `expected`; refused with
    /// [`StoreError::Conflict`] when the latest revision is no longer `expected`.
    async fn update_recipe(
        &self,
        name: &str,
        expected: u32,
        recipe: Recipe,
        change: &str,
    ) -> Result<RecipeRevision, StoreError>;

    /// A new revision equal to revision `to` (history is never rewritten).
    async fn rollback_recipe(&self, name: &str, to: u32, expected: u32) -> Result<RecipeRevision, StoreError> {
        let old = self.recipe(name, Some(to)).await?;
        self.update_recipe(name, expected, old.recipe, &format!("rolled back to revision {to}")).await
    }
}
