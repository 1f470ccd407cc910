//! The geometry of active motion against brute force: projection round trips,
//! the angle conversion, D's algebra, eq. 12 against moving the object's frame, and
//! the calibrations recovering a known camera (and refusing bad data).

use active_motion::calibration::{self, ArmMove, FitError, FitLimits, Sample};
use active_motion::{AffineCamera, PlanarMotion, PlanarPose};
use nalgebra::{Isometry3, Matrix2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;
use ur_kinematics::TcpPose;

/// A camera half a metre above the platform, not square to the base axes and not
/// square pixels: image +u near base +x, image −v near base +y (det K < 0), 2°
/// rotated, 1 % anisotropic, a little shear.
fn camera() -> AffineCamera {
    let k = Matrix2::new(1800.0, 60.0, 55.0, -1790.0);
    // P0 looks at (0, -0.45): that point is at the image centre.
    AffineCamera::new(k, Vector2::new(448.0, 300.0) - k * Vector2::new(0.0, -0.45)).unwrap()
}

fn k_strategy() -> impl Strategy<Value = Matrix2<f64>> {
    (500.0..3000.0f64, -200.0..200.0f64, -200.0..200.0f64, 500.0..3000.0f64, any::<bool>())
        .prop_map(|(a, b, c, d, flip)| Matrix2::new(a, b, c, if flip { -d } else { d }))
}

proptest! {
    #[test]
    fn project_and_unproject_are_inverse(k in k_strategy(), x in -0.5..0.5f64, y in -0.8..0.0f64, u0 in 0.0..900.0f64) {
        let cam = AffineCamera::new(k, Vector2::new(u0, 300.0)).unwrap();
        let p = Vector2::new(x, y);
        prop_assert!((cam.unproject(cam.project(p)) - p).norm() < 1e-12);
    }

    #[test]
    fn image_and_platform_angles_are_inverse(k in k_strategy(), theta in 0.0..360.0f64) {
        let cam = AffineCamera::new(k, Vector2::zeros()).unwrap();
        let back = cam.image_angle(cam.platform_angle(theta));
        prop_assert!(pr3_types::angle_error_deg(back, theta, 1) < 1e-9, "{theta} -> {back}");
    }

    /// The angle conversion is what a displacement along the object's axis does in
    /// the image: brute force by projecting two points of the axis.
    #[test]
    fn the_image_angle_is_the_projected_axis(k in k_strategy(), alpha in -3.1..3.1f64) {
        let cam = AffineCamera::new(k, Vector2::new(400.0, 300.0)).unwrap();
        let (a, b) = (Vector2::new(0.1, -0.4), Vector2::new(0.1 + 1e-3 * alpha.cos(), -0.4 + 1e-3 * alpha.sin()));
        let d = cam.project(b) - cam.project(a);
        let theta = pr3_types::wrap_deg_360((-d.y).atan2(d.x).to_degrees());
        prop_assert!(pr3_types::angle_error_deg(cam.image_angle(alpha), theta, 1) < 1e-9);
    }

    #[test]
    fn d_takes_the_taught_placement_to_the_measured_one(
        (xt, yt, at) in (-0.2..0.2f64, -0.6..-0.3f64, -3.1..3.1f64),
        (xr, yr, ar) in (-0.2..0.2f64, -0.6..-0.3f64, -3.1..3.1f64),
    ) {
        let (t, r) = (PlanarPose { x: xt, y: yt, alpha: at }, PlanarPose { x: xr, y: yr, alpha: ar });
        let d = PlanarMotion::between(&t, &r);
        let moved = d.apply_placement(&t);
        prop_assert!((moved.x - r.x).abs() < 1e-12 && (moved.y - r.y).abs() < 1e-12);
        prop_assert!(pr3_types::angle_error_deg(moved.alpha.to_degrees(), r.alpha.to_degrees(), 1) < 1e-9);
        // Composition and inverse.
        let back = d.inverse().apply_placement(&moved);
        prop_assert!((back.x - t.x).abs() < 1e-12 && (back.y - t.y).abs() < 1e-12);
        let twice = d.after(&d);
        let p = Vector2::new(0.03, -0.41);
        prop_assert!((twice.apply_point(p) - d.apply_point(d.apply_point(p))).norm() < 1e-12);
    }

    /// Eq. 12 against brute force: the viewpoint is fixed in the object's frame,
    /// so the adapted viewpoint is O_R · O_T⁻¹ · P_T with O the object's frame at
    /// each placement (at any height: D leaves z alone).
    #[test]
    fn adapted_viewpoints_keep_their_pose_relative_to_the_object(
        (xt, yt, at) in (-0.2..0.2f64, -0.6..-0.3f64, -3.1..3.1f64),
        (xr, yr, ar) in (-0.2..0.2f64, -0.6..-0.3f64, -3.1..3.1f64),
        (px, py, pz, rx, ry, rz) in (-0.3..0.3f64, -0.7..-0.2f64, 0.1..0.5f64, -1.0..1.0f64, 2.5..3.1f64, -1.0..1.0f64),
        height in 0.0..0.1f64,
    ) {
        let frame = |x: f64, y: f64, a: f64| {
            Isometry3::from_parts(Translation3::new(x, y, height), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a))
        };
        let taught = TcpPose([px, py, pz, rx, ry, rz]);
        let brute = frame(xr, yr, ar) * frame(xt, yt, at).inverse() * taught.to_isometry();
        let d = PlanarMotion::between(&PlanarPose { x: xt, y: yt, alpha: at }, &PlanarPose { x: xr, y: yr, alpha: ar });
        let (dp, da) = d.adapt(&taught).error_to(&TcpPose::from_isometry(&brute));
        prop_assert!(dp < 1e-12 && da < 1e-9, "{dp} m, {da} rad");
    }
}

#[test]
fn a_camera_looking_straight_down_is_exactly_affine() {
    // Flange down (x along base +x), camera 0.45 m above a plane at z = 0.0.
    let camera = Isometry3::from_parts(
        Translation3::new(0.02, -0.51, 0.45),
        UnitQuaternion::from_scaled_axis(Vector3::new(std::f64::consts::PI, 0.0, 0.0)),
    );
    let intrinsics = (1790.0, 1800.0, 448.0, 300.0);
    let affine = AffineCamera::from_pinhole(intrinsics, &camera, 0.0).unwrap();
    let to_camera = camera.inverse();
    for (x, y) in [(0.0, -0.5), (0.1, -0.4), (-0.05, -0.6)] {
        let p = to_camera * Point3::new(x, y, 0.0);
        let exact = Vector2::new(1790.0 * p.x / p.z + 448.0, 1800.0 * p.y / p.z + 300.0);
        assert!((affine.project(Vector2::new(x, y)) - exact).norm() < 1e-9);
    }
    // Image +u is base +x, image −v is base +y: tan θ = (fy / fx) tan α.
    let expected = (1800.0 * 0.3f64.sin()).atan2(1790.0 * 0.3f64.cos()).to_degrees();
    assert!((affine.image_angle(0.3) - expected).abs() < 1e-9);
    // A camera that looks up does not see the platform.
    let up = Isometry3::translation(0.0, 0.0, 0.45);
    assert!(AffineCamera::from_pinhole(intrinsics, &up, 0.0).is_err());
}

#[test]
fn a_fit_recovers_the_camera_and_refuses_bad_data() {
    let truth = camera();
    let points = [(0.0, -0.45), (0.05, -0.45), (0.0, -0.40), (0.05, -0.40), (-0.05, -0.5), (0.02, -0.48)];
    let samples: Vec<Sample> = points
        .iter()
        .map(|&(x, y)| Sample { platform: Vector2::new(x, y), image: truth.project(Vector2::new(x, y)) })
        .collect();
    let fit = calibration::fit(&samples, &FitLimits::default()).unwrap();
    assert!((fit.camera.k - truth.k).norm() < 1e-6 && (fit.camera.offset - truth.offset).norm() < 1e-6);
    assert!(fit.rms_px < 1e-9);
    // Noise of ±0.5 px: reported, accepted.
    let noisy: Vec<Sample> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| Sample { image: s.image + Vector2::new(0.5 * (i as f64).sin(), 0.5 * (i as f64).cos()), ..*s })
        .collect();
    let fit = calibration::fit(&noisy, &FitLimits::default()).unwrap();
    assert!(fit.rms_px > 0.1 && fit.rms_px < 0.6, "{}", fit.rms_px);
    // One sample 20 px off: refused by its residual.
    let mut bad = samples.clone();
    bad[2].image.x += 20.0;
    assert!(matches!(calibration::fit(&bad, &FitLimits::default()), Err(FitError::Residual { .. })));
    // Points on a line: refused by conditioning.
    let line: Vec<Sample> = (0..5)
        .map(|i| {
            let p = Vector2::new(0.01 * i as f64, -0.45 + 0.01 * i as f64);
            Sample { platform: p, image: truth.project(p) }
        })
        .collect();
    assert!(matches!(calibration::fit(&line, &FitLimits::default()), Err(FitError::Degenerate { .. })));
    assert!(matches!(
        calibration::fit(&samples[..3], &FitLimits::default()),
        Err(FitError::TooFew { got: 3, need: 4 })
    ));
}

#[test]
fn arm_moves_around_p0_calibrate_the_camera_and_find_the_object() {
    let truth = camera();
    let object = Vector2::new(0.013, -0.462);
    // The TCP at P0 is above (0, -0.45); turns are about that vertical.
    let about_tcp = |angle: f64, dx: f64, dy: f64| {
        let turn = PlanarMotion { angle, translation: Vector2::zeros() };
        let to_origin = PlanarMotion { angle: 0.0, translation: Vector2::new(0.0, 0.45) };
        let back = PlanarMotion { angle: 0.0, translation: Vector2::new(dx, -0.45 + dy) };
        back.after(&turn.after(&to_origin))
    };
    let plan = [
        (0.0, 0.0, 0.0),
        (0.0, 0.02, 0.0),
        (0.0, 0.0, 0.02),
        (0.0, -0.02, -0.01),
        (0.15, 0.0, 0.0),
        (-0.15, 0.01, 0.0),
    ];
    let moves: Vec<ArmMove> = plan
        .iter()
        .map(|&(a, dx, dy)| {
            let camera_motion = about_tcp(a, dx, dy);
            ArmMove { camera_motion, image: truth.project(camera_motion.inverse().apply_point(object)) }
        })
        .collect();
    let cal = calibration::calibrate(&moves, &FitLimits::default()).unwrap();
    assert!((cal.object - object).norm() < 1e-9, "{:?}", cal.object);
    assert!((cal.fit.camera.k - truth.k).norm() < 1e-5);
    assert!((cal.fit.camera.offset - truth.offset).norm() < 1e-5);
    // Translations only: the offset is not determined, and that is said.
    let shifts: Vec<ArmMove> = moves.iter().copied().filter(|m| m.camera_motion.angle == 0.0).collect();
    assert!(matches!(calibration::calibrate(&shifts, &FitLimits::default()), Err(FitError::NoTurn)));
}
