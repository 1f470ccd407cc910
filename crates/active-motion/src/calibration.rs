//! K, u0, v0 of eq. 9 by least squares, with the residuals reported and a fit whose
//! residual or conditioning is bad refused.
//!
//! Two sources: platform points whose positions are known ([`fit`]), or arm moves
//! around P0 with the object lying still ([`calibrate`]): each move is a planar
//! motion of the camera, and the still object is then seen as the camera at P0
//! would see the object moved the other way. Moves that only translate determine
//! K but not u0, v0 (the object's unknown position hides in them), so the moves
//! must include a turn about the vertical; the object's position comes out too.

use crate::{AffineCamera, CameraError, PlanarMotion};
use nalgebra::{DMatrix, DVector, Matrix2, Rotation2, Vector2};

/// A platform point (base frame, m) and where the image shows it (px).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub platform: Vector2<f64>,
    pub image: Vector2<f64>,
}

/// The camera moved by `camera_motion` (a planar motion of its pose from P0, base
/// frame) and saw the still object's reference point at `image`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmMove {
    pub camera_motion: PlanarMotion,
    pub image: Vector2<f64>,
}

/// What a fit must meet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitLimits {
    /// Root-mean-square residual, pixels.
    pub max_rms_px: f64,
    /// The spread of the sample positions: the ratio of its two principal axes. A
    /// large ratio is points nearly on a line, which leave K's cross terms to noise.
    pub max_condition: f64,
    /// At least this many samples (3 determine the six numbers exactly and leave no
    /// residual to judge the fit by).
    pub min_samples: usize,
}

impl Default for FitLimits {
    /// 1 px RMS (a PR3Net pose is good to about 1-2 px), condition 10, 4 samples.
    fn default() -> Self {
        Self { max_rms_px: 1.0, max_condition: 10.0, min_samples: 4 }
    }
}

/// A fitted camera and how well it explains its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    pub camera: AffineCamera,
    /// Per sample, pixels.
    pub residuals_px: Vec<f64>,
    pub rms_px: f64,
    pub max_px: f64,
    pub condition: f64,
}

/// A calibration from arm moves: the camera, and where the object lay.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub fit: Fit,
    pub object: Vector2<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{got} samples: a fit needs at least {need}")]
    TooFew { got: usize, need: usize },
    #[error("the sample positions are too close to a line (condition {condition:.1}, limit {max:.1}): spread the moves in both directions")]
    Degenerate { condition: f64, max: f64 },
    #[error("the fit leaves {rms:.2} px RMS (worst {worst:.2} px; limit {max:.2} px): a measurement is off, or the camera is not affine here")]
    Residual { rms: f64, worst: f64, max: f64 },
    #[error("no move turns the camera about the vertical: translations alone cannot separate u0, v0 from the object's position")]
    NoTurn,
    #[error(transparent)]
    Camera(#[from] CameraError),
}

/// K, u0, v0 from known platform points.
pub fn fit(samples: &[Sample], limits: &FitLimits) -> Result<Fit, FitError> {
    if samples.len() < limits.min_samples.max(3) {
        return Err(FitError::TooFew { got: samples.len(), need: limits.min_samples.max(3) });
    }
    let condition = spread_condition(samples.iter().map(|s| s.platform));
    if !(condition <= limits.max_condition) {
        return Err(FitError::Degenerate { condition, max: limits.max_condition });
    }
    // Centred least squares: K = Σ Δuv Δxyᵀ (Σ Δxy Δxyᵀ)⁻¹, offset = mean uv − K mean xy.
    let n = samples.len() as f64;
    let mean_xy = samples.iter().map(|s| s.platform).sum::<Vector2<f64>>() / n;
    let mean_uv = samples.iter().map(|s| s.image).sum::<Vector2<f64>>() / n;
    let (mut sxx, mut sux) = (Matrix2::zeros(), Matrix2::zeros());
    for s in samples {
        let (dx, du) = (s.platform - mean_xy, s.image - mean_uv);
        sxx += dx * dx.transpose();
        sux += du * dx.transpose();
    }
    let k =
        sux * sxx.try_inverse().ok_or(FitError::Degenerate { condition: f64::INFINITY, max: limits.max_condition })?;
    let camera = AffineCamera::new(k, mean_uv - k * mean_xy)?;
    judge(camera, samples, condition, limits)
}

/// K, u0, v0 and the object's position from arm moves around P0 (one of them may
/// be the identity: the view from P0 itself).
pub fn calibrate(moves: &[ArmMove], limits: &FitLimits) -> Result<Calibration, FitError> {
    if moves.len() < limits.min_samples.max(4) {
        return Err(FitError::TooFew { got: moves.len(), need: limits.min_samples.max(4) });
    }
    if moves.iter().all(|m| m.camera_motion.angle.abs() < 1e-3) {
        return Err(FitError::NoTurn);
    }
    // The still object p is seen as the P0 camera sees M⁻¹(p) = Rᵀ(p − t).
    let seen_from_p0 = |p: Vector2<f64>| -> Vec<Sample> {
        moves.iter().map(|m| Sample { platform: m.camera_motion.inverse().apply_point(p), image: m.image }).collect()
    };
    // Start from K of the moves that only translate (uv = −K·t + const), with p
    // and the offset then solved together; refine by alternating: given p the
    // camera is a linear fit, given the camera p is.
    let unbounded = FitLimits { max_rms_px: f64::INFINITY, max_condition: f64::INFINITY, min_samples: 3 };
    let shifts: Vec<Sample> = moves
        .iter()
        .filter(|m| m.camera_motion.angle.abs() < 1e-9)
        .map(|m| Sample { platform: -m.camera_motion.translation, image: m.image })
        .collect();
    let mut p = match fit(&shifts, &unbounded) {
        Ok(shifted) => solve_object_and_offset(&shifted.camera.k, moves),
        Err(_) => Vector2::zeros(),
    };
    let mut camera = fit(&seen_from_p0(p), &unbounded)?.camera;
    for _ in 0..200 {
        let next = solve_object(&camera, moves);
        let moved = (next - p).norm();
        p = next;
        camera = fit(&seen_from_p0(p), &unbounded)?.camera;
        if moved < 1e-12 {
            break;
        }
    }
    let samples = seen_from_p0(p);
    let condition = spread_condition(samples.iter().map(|s| s.platform));
    if !(condition <= limits.max_condition) {
        return Err(FitError::Degenerate { condition, max: limits.max_condition });
    }
    Ok(Calibration { fit: judge(camera, &samples, condition, limits)?, object: p })
}

/// The object position (and the offset, dropped) that best explain the moves given
/// K: uv = K·Rᵀ·p + c − K·Rᵀ·t, linear in (p, c).
fn solve_object_and_offset(k: &Matrix2<f64>, moves: &[ArmMove]) -> Vector2<f64> {
    let mut a = DMatrix::zeros(2 * moves.len(), 4);
    let mut b = DVector::zeros(2 * moves.len());
    for (i, m) in moves.iter().enumerate() {
        let krt = k * Rotation2::new(-m.camera_motion.angle).into_inner();
        a.view_mut((2 * i, 0), (2, 2)).copy_from(&krt);
        a.view_mut((2 * i, 2), (2, 2)).copy_from(&Matrix2::identity());
        b.view_mut((2 * i, 0), (2, 1)).copy_from(&(m.image + krt * m.camera_motion.translation));
    }
    let x = a.svd(true, true).solve(&b, 1e-15).unwrap_or_else(|_| DVector::zeros(4));
    Vector2::new(x[0], x[1])
}

/// The object position that best explains the moves under `camera`: for each,
/// K·Rᵀ·p = uv − c + K·Rᵀ·t, stacked and solved by least squares.
fn solve_object(camera: &AffineCamera, moves: &[ArmMove]) -> Vector2<f64> {
    let mut a = DMatrix::zeros(2 * moves.len(), 2);
    let mut b = DVector::zeros(2 * moves.len());
    for (i, m) in moves.iter().enumerate() {
        let rt = Rotation2::new(-m.camera_motion.angle).into_inner();
        let krt = camera.k * rt;
        let rhs = m.image - camera.offset + krt * m.camera_motion.translation;
        a.view_mut((2 * i, 0), (2, 2)).copy_from(&krt);
        b.view_mut((2 * i, 0), (2, 1)).copy_from(&rhs);
    }
    let x = a.svd(true, true).solve(&b, 1e-15).unwrap_or_else(|_| DVector::zeros(2));
    Vector2::new(x[0], x[1])
}

fn judge(camera: AffineCamera, samples: &[Sample], condition: f64, limits: &FitLimits) -> Result<Fit, FitError> {
    let residuals_px: Vec<f64> = samples.iter().map(|s| (camera.project(s.platform) - s.image).norm()).collect();
    let rms_px = (residuals_px.iter().map(|r| r * r).sum::<f64>() / residuals_px.len() as f64).sqrt();
    let max_px = residuals_px.iter().copied().fold(0.0, f64::max);
    if !(rms_px <= limits.max_rms_px) {
        return Err(FitError::Residual { rms: rms_px, worst: max_px, max: limits.max_rms_px });
    }
    Ok(Fit { camera, residuals_px, rms_px, max_px, condition })
}

/// sqrt(λ_max / λ_min) of the positions' scatter matrix: 1 for a round spread,
/// infinite for points on a line.
fn spread_condition(points: impl Iterator<Item = Vector2<f64>>) -> f64 {
    let points: Vec<Vector2<f64>> = points.collect();
    let mean = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
    let scatter = points.iter().fold(Matrix2::zeros(), |m, p| m + (p - mean) * (p - mean).transpose());
    let eig = scatter.symmetric_eigen().eigenvalues;
    let (hi, lo) = (eig.max(), eig.min());
    if lo <= hi * 1e-15 {
        f64::INFINITY
    } else {
        (hi / lo).sqrt()
    }
}
