//! Forward kinematics against the reference's check values, and FK(IK(pose)) = pose.

use proptest::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};
use ur_kinematics::{IkError, TcpPose, UR5E};

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
}

#[test]
fn forward_kinematics_matches_the_reference_values() {
    for (q, flange) in [
        ([0.0; 6], [-0.8172, -0.2329, 0.0628]),
        ([0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0], [0.0, -0.2329, 1.0794]),
        ([0.3, -1.2, 1.4, -1.8, -1.57, 0.5], [-0.57291, -0.31684, 0.38405]),
    ] {
        let t = UR5E.forward(&q).translation.vector;
        assert!(close([t.x, t.y, t.z], flange, 5e-5), "q {q:?}: {t:?} vs {flange:?}");
    }
    let all = UR5E.inverse_all(&UR5E.forward(&[0.3, -1.2, 1.4, -1.8, -1.57, 0.5]), 0.0).unwrap();
    assert_eq!(all.len(), 8, "the reference pose has 8 solutions");
}

#[test]
fn unreachable_poses_are_reported() {
    let far = TcpPose([1.5, 0.0, 0.3, 0.0, PI, 0.0]).to_isometry();
    assert!(matches!(UR5E.inverse_all(&far, 0.0), Err(IkError::Unreachable { .. })));
    let axis = TcpPose([0.0, 0.0, 0.5, 0.0, PI, 0.0]).to_isometry();
    let err = UR5E.inverse_all(&axis, 0.0).unwrap_err().to_string();
    assert!(err.contains("out of reach"), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn every_solution_reproduces_the_pose(q in prop::array::uniform6(-3.1f64..3.1)) {
        // Away from the wrist singularity, where θ6 is free.
        prop_assume!(q[4].sin().abs() > 1e-3);
        let target = UR5E.forward(&q);
        let all = UR5E.inverse_all(&target, q[5]).unwrap();
        prop_assert!(!all.is_empty());
        let want = TcpPose::from_isometry(&target);
        for s in &all {
            let (dp, da) = TcpPose::from_isometry(&UR5E.forward(s)).error_to(&want);
            prop_assert!(dp < 1e-9 && da < 1e-9, "solution {:?} of {:?}: {} m, {} rad", s, q, dp, da);
        }
        // The nearest solution to the generating joints is those joints.
        let near = UR5E.inverse_nearest(&target, &q).unwrap();
        for j in 0..6 {
            prop_assert!((near[j] - q[j]).abs() < 1e-6, "nearest {:?} vs {:?}", near, q);
        }
    }
}

#[test]
fn a_half_turn_of_the_tool_keeps_the_taught_configuration() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    // Elbow up, the tool pointing straight down (θ2 + θ3 + θ4 = −90°) in front of
    // the base; it then turns about the vertical through itself, as a straight-line
    // move would take it: only wrist 3 follows.
    let taught = [-FRAC_PI_2, -1.6, 1.6, -FRAC_PI_2, -FRAC_PI_2, 0.0];
    let pose = UR5E.forward(&taught);
    let about_tool = |angle: f64| {
        let c = pose.translation.vector;
        Isometry3::from_parts(Translation3::from(c), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle))
            * Isometry3::from_parts(Translation3::from(-c), UnitQuaternion::identity())
            * pose
    };
    for degrees in [-170.0f64, -90.0, 45.0, 170.0] {
        let turned = about_tool(degrees.to_radians());
        let q = UR5E.inverse_in_configuration(&turned, &taught).unwrap();
        let shape = (1..5).map(|j| (q[j] - taught[j]).abs()).fold(0.0, f64::max);
        assert!(shape < 1e-6, "{degrees}°: joints 2-5 change {shape} rad: {q:?}");
        // The flange's z axis points down: a turn about the base's +z is one about
        // the flange's −z.
        assert!(((q[5] - taught[5]) + degrees.to_radians()).abs() < 1e-6, "wrist 3 takes the turn: {q:?}");
        let reached = TcpPose::from_isometry(&UR5E.forward(&q));
        let (d, a) = reached.error_to(&TcpPose::from_isometry(&turned));
        assert!(d < 1e-9 && a < 1e-9);
    }
}
