//! The simulator's scene (its own pinhole projection, written without this crate)
//! as ground truth: the affine camera of the recipe's heights reads placements
//! off P0's image exactly (the simulated camera looks straight down at P0), and an
//! adapted viewpoint sees the moved object exactly as the taught one saw it.

use active_motion::{AffineCamera, PlanarMotion};
use std::f64::consts::PI;
use std::path::Path;
use ur_kinematics::TcpPose;
use ur_sim::scene::{ObjectPose, Scene, SceneGeometry};

fn scene() -> Scene {
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck");
    Scene::from_dataset(&pr3_synth::Dataset::load(&folder).unwrap(), SceneGeometry::default()).unwrap()
}

fn affine_at_p0(scene: &Scene) -> AffineCamera {
    let p0 = scene.geometry().nominal_tcp;
    let c = scene.camera();
    let plane_z = scene.ground_truth(&p0).reference_point.z;
    AffineCamera::from_pinhole((c.fx, c.fy, c.cx, c.cy), &scene.camera_pose(&p0), plane_z).unwrap()
}

#[test]
fn placements_read_off_the_p0_image_are_the_scenes() {
    let mut scene = scene();
    let affine = affine_at_p0(&scene);
    let p0 = scene.geometry().nominal_tcp;
    let start = scene.annotated_pose();
    for (dx, dy, da) in [(0.0, 0.0, 0.0), (0.03, -0.02, 0.4), (-0.04, 0.03, -2.0), (0.01, 0.05, 3.0)] {
        scene.object = ObjectPose { x: start.x + dx, y: start.y + dy, alpha: start.alpha + da };
        let truth = scene.ground_truth(&p0);
        let placement = affine.placement(&truth.image.unwrap());
        let o = scene.object;
        assert!((placement.x - o.x).abs() < 1e-9 && (placement.y - o.y).abs() < 1e-9, "{placement:?} vs {o:?}");
        let angle_error = pr3_types::angle_error_deg(placement.alpha.to_degrees(), o.alpha.to_degrees(), 1);
        assert!(angle_error < 1e-6, "{angle_error}°");
    }
}

#[test]
fn an_adapted_viewpoint_sees_the_moved_object_as_the_taught_one_saw_it() {
    let mut scene = scene();
    let affine = affine_at_p0(&scene);
    let p0 = scene.geometry().nominal_tcp;
    // Teach: the object where it was annotated, a viewpoint 6 cm aside and tilted.
    let taught_at = scene.annotated_pose();
    scene.object = taught_at;
    let reference = affine.placement(&scene.ground_truth(&p0).image.unwrap());
    let [x, y, z, ..] = p0.0;
    let tilt = nalgebra::UnitQuaternion::from_euler_angles(0.2, -0.15, 0.3)
        * nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(PI, 0.0, 0.0));
    let taught = TcpPose::from_isometry(&nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(x + 0.06, y - 0.02, z - 0.05),
        tilt,
    ));
    let seen_taught = scene.ground_truth(&taught).image.unwrap();
    // Inspect: the object moved and turned; measured at P0; the viewpoint adapted.
    scene.object = ObjectPose { x: taught_at.x + 0.04, y: taught_at.y - 0.03, alpha: taught_at.alpha + 0.7 };
    let measured = affine.placement(&scene.ground_truth(&p0).image.unwrap());
    let adapted = PlanarMotion::between(&reference, &measured).adapt(&taught);
    let seen_adapted = scene.ground_truth(&adapted).image.unwrap();
    assert!((seen_adapted.u - seen_taught.u).abs() < 1e-6 && (seen_adapted.v - seen_taught.v).abs() < 1e-6);
    assert!(pr3_types::angle_error_deg(seen_adapted.theta_deg, seen_taught.theta_deg, 1) < 1e-6);
    // Without the adaptation the view is off by centimetres' worth of pixels.
    let unadapted = scene.ground_truth(&taught).image.unwrap();
    assert!((unadapted.u - seen_taught.u).hypot(unadapted.v - seen_taught.v) > 50.0);
}
