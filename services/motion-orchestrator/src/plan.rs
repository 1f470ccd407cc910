//! The checks every adapted viewpoint passes before anything moves: an inverse
//! kinematics solution within the joint limits and in the taught configuration,
//! the TCP inside the cell's workspace, outside the keep-out volume over the
//! platform (and so the object), the straight path there outside it too, and a
//! speed within the cell's limit. One failed check of one viewpoint refuses the
//! whole inspection; the report names every check of every viewpoint, so a dry run
//! shows all that is wrong at once.

use active_motion::PlanarMotion;
use nalgebra::{Isometry3, Point3};
use pr3_store::recipes::Viewpoint;
use ur_kinematics::{DhParams, IkError, Joints, TcpPose};

/// An axis-aligned box in the robot base frame (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Aabb {
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| self.min[i] <= p[i] && p[i] <= self.max[i])
    }

    /// `x0,y0,z0,x1,y1,z1` (the command line's form), corners in any order.
    pub fn parse(text: &str) -> Result<Self, String> {
        let values: Vec<f64> = text
            .split(',')
            .map(|v| v.trim().parse::<f64>().map_err(|e| format!("{v:?}: {e}")))
            .collect::<Result<_, _>>()?;
        let [x0, y0, z0, x1, y1, z1] = values[..] else {
            return Err(format!("{text:?}: expected six numbers x0,y0,z0,x1,y1,z1 (metres)"));
        };
        if values.iter().any(|v| !v.is_finite()) {
            return Err(format!("{text:?}: every corner coordinate must be finite"));
        }
        Ok(Self { min: [x0.min(x1), y0.min(y1), z0.min(z1)], max: [x0.max(x1), y0.max(y1), z0.max(z1)] })
    }
}

impl std::fmt::Display for Aabb {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [a, b, c] = self.min;
        let [x, y, z] = self.max;
        write!(f, "[{a:.3}, {b:.3}, {c:.3}]..[{x:.3}, {y:.3}, {z:.3}] m")
    }
}

/// What the cell allows, from the orchestrator's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct CellLimits {
    /// The TCP stays inside.
    pub workspace: Aabb,
    /// The volume over the platform and the object: no TCP and no straight path
    /// enters it.
    pub keep_out: Aabb,
    /// Fastest tool speed a viewpoint may ask for (m/s).
    pub max_speed: f64,
    /// The speed of a viewpoint that names none (m/s).
    pub default_speed: f64,
    /// Largest change of the shoulder, elbow and wrist 1-2 joints from the taught
    /// configuration (rad): beyond it the arm would reach the pose another way than
    /// it was taught (base and wrist 3 follow the object's turn and are free).
    pub max_configuration_change_rad: f64,
}

/// Which check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CheckKind {
    Reachable,
    JointLimits,
    NearTaughtConfiguration,
    Workspace,
    KeepOut,
    PathKeepOut,
    Speed,
}

impl CheckKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Reachable => "reachable",
            Self::JointLimits => "joint_limits",
            Self::NearTaughtConfiguration => "near_taught_configuration",
            Self::Workspace => "workspace",
            Self::KeepOut => "keep_out",
            Self::PathKeepOut => "path_keep_out",
            Self::Speed => "speed",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    pub kind: CheckKind,
    pub passed: bool,
    /// The figures behind the verdict.
    pub detail: String,
}

/// One adapted viewpoint and its checks.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedViewpoint {
    pub name: String,
    pub taught: TcpPose,
    pub adapted: TcpPose,
    /// The solution chosen, nearest the taught joints; `None` when there is none.
    pub joints: Option<Joints>,
    pub speed: f64,
    pub checks: Vec<Check>,
}

impl PlannedViewpoint {
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
    }
}

/// Every viewpoint of an inspection, adapted and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub viewpoints: Vec<PlannedViewpoint>,
}

impl Plan {
    pub fn passed(&self) -> bool {
        self.viewpoints.iter().all(PlannedViewpoint::passed)
    }

    /// Why the inspection may not move: the first failed check of each failing
    /// viewpoint, in visiting order; `None` when every check passed.
    pub fn refusal(&self) -> Option<String> {
        let failures: Vec<String> = self
            .viewpoints
            .iter()
            .filter_map(|v| {
                let check = v.checks.iter().find(|c| !c.passed)?;
                Some(format!("viewpoint {:?}: {} failed: {}", v.name, check.kind.as_str(), check.detail))
            })
            .collect();
        (!failures.is_empty()).then(|| failures.join("; "))
    }
}

/// Straight paths are checked at this spacing (m).
const PATH_STEP_M: f64 = 0.002;

/// Adapts every taught viewpoint with `motion` (P_A = D·P_T) and checks it. The
/// arm starts at `start` (P0) and visits the viewpoints in order by straight
/// (moveL) paths, then returns to `start`; `tcp_offset` is the controller's TCP in
/// the flange frame.
pub fn plan(
    taught: &[Viewpoint],
    motion: &PlanarMotion,
    start: &TcpPose,
    tcp_offset: &Isometry3<f64>,
    limits: &CellLimits,
    arm: &DhParams,
) -> Plan {
    let mut previous = *start;
    let viewpoints = taught
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let adapted = motion.adapt(&TcpPose(v.tcp_pose));
            let mut path = vec![(previous, adapted)];
            if i + 1 == taught.len() {
                path.push((adapted, *start));
            }
            previous = adapted;
            check_viewpoint(v, adapted, &path, tcp_offset, limits, arm)
        })
        .collect();
    Plan { viewpoints }
}

fn check_viewpoint(
    taught: &Viewpoint,
    adapted: TcpPose,
    paths: &[(TcpPose, TcpPose)],
    tcp_offset: &Isometry3<f64>,
    limits: &CellLimits,
    arm: &DhParams,
) -> PlannedViewpoint {
    let check = |kind, passed, detail: String| Check { kind, passed, detail };
    let mut checks = Vec::new();
    let flange = adapted.to_isometry() * tcp_offset.inverse();
    let solution = arm.inverse_in_configuration(&flange, &taught.joints);
    checks.push(match &solution {
        Err(IkError::Unreachable { why, .. }) => {
            check(CheckKind::Reachable, false, format!("no joint solution: {why}"))
        }
        _ => check(CheckKind::Reachable, true, "the arm reaches it".into()),
    });
    checks.push(match &solution {
        Err(IkError::OutsideLimits { count, limit_deg, .. }) => check(
            CheckKind::JointLimits,
            false,
            format!("all {count} joint solutions leave the joint limits (±{limit_deg:.0}°)"),
        ),
        Err(IkError::Unreachable { .. }) => check(CheckKind::JointLimits, false, "no joint solution".into()),
        Ok(q) => check(CheckKind::JointLimits, true, format!("joints {}", degrees(q))),
    });
    checks.push(match &solution {
        Ok(q) => configuration_check(q, &taught.joints, limits.max_configuration_change_rad),
        Err(_) => check(CheckKind::NearTaughtConfiguration, false, "no joint solution".into()),
    });
    let position = Point3::new(adapted.0[0], adapted.0[1], adapted.0[2]);
    let at = format!("TCP at [{:.3}, {:.3}, {:.3}] m", position.x, position.y, position.z);
    let inside = limits.workspace.contains(&position);
    checks.push(check(
        CheckKind::Workspace,
        inside,
        format!("{at} {} the workspace {}", if inside { "inside" } else { "outside" }, limits.workspace),
    ));
    let entered = limits.keep_out.contains(&position);
    checks.push(check(
        CheckKind::KeepOut,
        !entered,
        format!("{at} {} the keep-out volume {}", if entered { "inside" } else { "outside" }, limits.keep_out),
    ));
    checks.push(match paths.iter().find_map(|(from, to)| first_entry(from, to, &limits.keep_out)) {
        Some(p) => check(
            CheckKind::PathKeepOut,
            false,
            format!(
                "the straight path enters the keep-out volume {} at [{:.3}, {:.3}, {:.3}] m",
                limits.keep_out, p.x, p.y, p.z
            ),
        ),
        None => check(
            CheckKind::PathKeepOut,
            true,
            "the straight paths there (and back to P0 after the last) stay outside the keep-out volume".into(),
        ),
    });
    let speed = taught.speed.unwrap_or(limits.default_speed);
    let speed_ok = speed > 0.0 && speed <= limits.max_speed;
    checks.push(check(
        CheckKind::Speed,
        speed_ok,
        format!("{speed:.3} m/s (the cell allows up to {:.3} m/s)", limits.max_speed),
    ));
    PlannedViewpoint {
        name: taught.name.clone(),
        taught: TcpPose(taught.tcp_pose),
        adapted,
        joints: solution.ok(),
        speed,
        checks,
    }
}

/// Same elbow and wrist configuration as taught, and the arm joints that shape it
/// (shoulder, elbow, wrist 1, wrist 2) changed by at most `max_change`.
fn configuration_check(q: &Joints, taught: &Joints, max_change: f64) -> Check {
    let (worst_joint, worst) =
        (1..5).map(|j| (j, (q[j] - taught[j]).abs())).max_by(|a, b| a.1.total_cmp(&b.1)).expect("four joints");
    let elbow_flip = q[2].signum() != taught[2].signum();
    let wrist_flip = q[4].sin().signum() != taught[4].sin().signum();
    let passed = !elbow_flip && !wrist_flip && worst <= max_change;
    let detail = if elbow_flip {
        "the elbow would flip (elbow up ↔ down) from the taught configuration".to_owned()
    } else if wrist_flip {
        "the wrist would flip from the taught configuration".to_owned()
    } else {
        format!(
            "largest change of joints 2-5 from the taught ones: {:.1}° (joint {}; at most {:.1}°)",
            worst.to_degrees(),
            worst_joint + 1,
            max_change.to_degrees()
        )
    };
    Check { kind: CheckKind::NearTaughtConfiguration, passed, detail }
}

/// The first point of the straight path `from` → `to` inside `volume`.
fn first_entry(from: &TcpPose, to: &TcpPose, volume: &Aabb) -> Option<Point3<f64>> {
    let a = Point3::new(from.0[0], from.0[1], from.0[2]);
    let b = Point3::new(to.0[0], to.0[1], to.0[2]);
    let steps = ((b - a).norm() / PATH_STEP_M).ceil().max(1.0) as usize;
    (0..=steps).map(|k| a + (b - a) * (k as f64 / steps as f64)).find(|p| volume.contains(p))
}

fn degrees(q: &Joints) -> String {
    let list: Vec<String> = q.iter().map(|a| format!("{:.1}", a.to_degrees())).collect();
    format!("[{}]°", list.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;
    use std::f64::consts::PI;
    use ur_kinematics::UR5E;

    /// A cell like the simulator's: P0 0.45 m in front of the base, 0.35 m up, the
    /// platform below it.
    fn limits() -> CellLimits {
        CellLimits {
            workspace: Aabb::parse("-0.8,-0.9,0.05,0.8,0.3,0.9").unwrap(),
            keep_out: Aabb::parse("-0.15,-0.6,-0.1,0.15,-0.3,0.12").unwrap(),
            max_speed: 0.5,
            default_speed: 0.25,
            max_configuration_change_rad: 1.0,
        }
    }

    /// A viewpoint taught at `pose`, with the joints the arm had there (the IK
    /// solution nearest a typical elbow-up, wrist-down configuration).
    fn taught(name: &str, pose: [f64; 6]) -> Viewpoint {
        let seed = [-PI / 2.0, -1.6, 1.6, -1.6, -PI / 2.0, 0.0];
        let joints = UR5E.inverse_nearest(&TcpPose(pose).to_isometry(), &seed).unwrap();
        Viewpoint { name: name.into(), tcp_pose: pose, joints, speed: None, image_sha256: None }
    }

    fn p0() -> TcpPose {
        TcpPose([0.0, -0.45, 0.35, PI, 0.0, 0.0])
    }

    fn views() -> Vec<Viewpoint> {
        vec![
            taught("left", [-0.08, -0.45, 0.25, PI, 0.3, 0.0]),
            taught("right", [0.08, -0.45, 0.25, PI, -0.3, 0.0]),
            taught("front", [0.0, -0.53, 0.25, PI - 0.3, 0.0, 0.0]),
        ]
    }

    fn turn(angle_deg: f64, tx: f64, ty: f64) -> PlanarMotion {
        PlanarMotion { angle: angle_deg.to_radians(), translation: Vector2::new(tx, ty) }
    }

    #[test]
    fn taught_viewpoints_under_a_small_motion_pass_every_check() {
        let plan = plan(&views(), &turn(12.0, 0.01, -0.02), &p0(), &Isometry3::identity(), &limits(), &UR5E);
        assert!(plan.passed(), "{:?}", plan.refusal());
        assert_eq!(plan.viewpoints.len(), 3);
        for v in &plan.viewpoints {
            assert_eq!(v.checks.len(), 7, "every check is reported");
            let q = v.joints.unwrap();
            let reached = TcpPose::from_isometry(&UR5E.forward(&q));
            let (dp, da) = reached.error_to(&v.adapted);
            assert!(dp < 1e-9 && da < 1e-9, "the chosen joints reach the adapted pose: {dp} m, {da} rad");
            assert_eq!(v.speed, 0.25, "the default speed");
        }
    }

    #[test]
    fn an_unreachable_viewpoint_is_named_with_its_check() {
        let mut far = views();
        far.push(taught("far", [0.0, -0.7, 0.25, PI, 0.0, 0.0]));
        // Moving the object 0.3 m further out takes "far" beyond the arm's reach
        // (and stretches the others out of their taught configuration).
        let plan = plan(&far, &turn(0.0, 0.0, -0.3), &p0(), &Isometry3::identity(), &limits(), &UR5E);
        assert!(!plan.passed());
        let refusal = plan.refusal().unwrap();
        assert!(refusal.contains("viewpoint \"far\": reachable failed: no joint solution"), "{refusal}");
        let far = plan.viewpoints.iter().find(|v| v.name == "far").unwrap();
        assert!(far.joints.is_none());
    }

    #[test]
    fn the_keep_out_volume_refuses_a_pose_in_it_and_a_path_through_it() {
        let plan_for =
            |vs: &[Viewpoint]| plan(vs, &turn(0.0, 0.0, 0.0), &p0(), &Isometry3::identity(), &limits(), &UR5E);
        let low = [taught("low", [0.0, -0.45, 0.10, PI, 0.0, 0.0])];
        let refused = plan_for(&low);
        let failed: Vec<&str> =
            refused.viewpoints[0].checks.iter().filter(|c| !c.passed).map(|c| c.kind.as_str()).collect();
        assert_eq!(failed, ["keep_out", "path_keep_out"]);
        // Both ends outside, the straight line between them dips through the volume.
        let through = [taught("a", [-0.3, -0.45, 0.2, PI, 0.0, 0.0]), taught("b", [0.3, -0.45, 0.06, PI, 0.0, 0.0])];
        let plan = plan_for(&through);
        let b = &plan.viewpoints[1];
        let path = b.checks.iter().find(|c| c.kind == CheckKind::PathKeepOut).unwrap();
        assert!(!path.passed && path.detail.contains("enters the keep-out volume"), "{path:?}");
        assert!(
            b.checks.iter().find(|c| c.kind == CheckKind::KeepOut).unwrap().passed,
            "the end pose itself is outside"
        );
    }

    #[test]
    fn a_half_turn_of_the_object_is_taken_by_the_base_and_wrist_3_alone() {
        // The object turned 170° about its own centre (P0's point on the platform).
        let centre = Vector2::new(0.0, -0.45);
        let angle = 170f64.to_radians();
        let motion = PlanarMotion { angle, translation: centre - nalgebra::Rotation2::new(angle) * centre };
        let plan = plan(&views(), &motion, &p0(), &Isometry3::identity(), &limits(), &UR5E);
        assert!(plan.passed(), "{:?}", plan.refusal());
        for (v, taught) in plan.viewpoints.iter().zip(views()) {
            let q = v.joints.unwrap();
            let shape = (1..5).map(|j| (q[j] - taught.joints[j]).abs()).fold(0.0, f64::max);
            assert!(shape <= 1.0, "{}: joints 2-5 change {shape} rad", v.name);
        }
    }

    #[test]
    fn a_speed_over_the_cells_limit_is_refused() {
        let mut fast = views();
        fast[1].speed = Some(0.8);
        let plan = plan(&fast, &turn(0.0, 0.0, 0.0), &p0(), &Isometry3::identity(), &limits(), &UR5E);
        assert_eq!(
            plan.refusal().unwrap(),
            "viewpoint \"right\": speed failed: 0.800 m/s (the cell allows up to 0.500 m/s)"
        );
    }

    #[test]
    fn a_box_parses_from_its_corners_and_names_a_mistake() {
        let b = Aabb::parse("1,2,3,-1,-2,0").unwrap();
        assert_eq!((b.min, b.max), ([-1.0, -2.0, 0.0], [1.0, 2.0, 3.0]));
        assert!(b.contains(&Point3::new(0.0, 0.0, 1.0)) && !b.contains(&Point3::new(0.0, 0.0, 3.1)));
        assert!(Aabb::parse("1,2,3").unwrap_err().contains("six numbers"));
        assert!(Aabb::parse("1,2,3,4,5,x").unwrap_err().contains("\"x\""));
    }
}
