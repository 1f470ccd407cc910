//! The arm's motion: a straight line in tool space (movel) or joint space (movej),
//! timed by a trapezoidal speed profile, braked along its path by stopl/stopj, held
//! while the program is paused and planned again from standstill when it resumes.

use nalgebra::Isometry3;
use ur_kinematics::{TcpPose, UR5E};

/// The controller's limits on commanded speed and acceleration (UR5e; ur_rtde
/// validates the same ranges).
pub const MAX_TOOL_SPEED: f64 = 3.0;
pub const MAX_TOOL_ACCEL: f64 = 150.0;
pub const MAX_JOINT_SPEED: f64 = std::f64::consts::PI;
pub const MAX_JOINT_ACCEL: f64 = 40.0;

/// How a motion is interpolated, and the unit of its speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// m, m/s, m/s²
    Tool,
    /// rad, rad/s, rad/s²
    Joint,
}

/// A motion in progress.
#[derive(Debug, Clone)]
pub struct Motion {
    /// Names the motion for the program thread waiting on it.
    pub id: u64,
    pub space: Space,
    from_pose: Isometry3<f64>,
    /// The TCP target (tool space) or the flange pose of the joint target.
    to_pose: Isometry3<f64>,
    from_q: [f64; 6],
    to_q: Option<[f64; 6]>,
    v: f64,
    a: f64,
    profile: Trapezoid,
    /// Seconds along the profile (the speed slider scales how fast it runs).
    elapsed: f64,
    /// Set by a stop: the arm decelerates along its path from then on.
    braking: Option<Braking>,
}

/// A stop in progress: from `covered` along the path at `speed`, decelerating at `a`
/// (path units).
#[derive(Debug, Clone, Copy)]
struct Braking {
    since: f64,
    covered: f64,
    speed: f64,
    a: f64,
}

/// Where the arm is after a step of a motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Moving,
    Done,
    /// The path left the workspace (no inverse kinematics solution).
    Unreachable,
}

impl Motion {
    /// A move from joints `from_q` (the TCP at `tcp`) to `target`: a TCP pose for
    /// `Space::Tool`, joint angles for `Space::Joint`.
    pub fn new(
        id: u64,
        space: Space,
        from_q: [f64; 6],
        tcp: &Isometry3<f64>,
        target: [f64; 6],
        v: f64,
        a: f64,
    ) -> Self {
        let from_pose = UR5E.forward(&from_q) * tcp;
        let (to_pose, to_q, distance, v_max, a_max) = match space {
            Space::Tool => {
                let to = TcpPose(target).to_isometry();
                // The path parameter covers the translation and the turn alike (metres
                // and radians, as the controller takes v and a for a move that mostly
                // turns), so a pure rotation takes time too instead of jumping.
                let d = (to.translation.vector - from_pose.translation.vector)
                    .norm()
                    .max(from_pose.rotation.angle_to(&to.rotation));
                (to, None, d, MAX_TOOL_SPEED, MAX_TOOL_ACCEL)
            }
            Space::Joint => {
                // The joint that moves farthest sets the pace; the others follow in step.
                let d = target.iter().zip(&from_q).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
                (UR5E.forward(&target) * tcp, Some(target), d, MAX_JOINT_SPEED, MAX_JOINT_ACCEL)
            }
        };
        let profile = Trapezoid::new(distance, v, a, v_max, a_max);
        Self { id, space, from_pose, to_pose, from_q, to_q, v, a, profile, elapsed: 0.0, braking: None }
    }

    /// The same move planned again from standstill at `q` (a resumed program
    /// continues the motion it was doing). A motion that was braking is over.
    pub fn resumed(&self, q: [f64; 6], tcp: &Isometry3<f64>) -> Option<Self> {
        if self.braking.is_some() {
            return None;
        }
        let target = match self.to_q {
            Some(q) => q,
            None => TcpPose::from_isometry(&self.to_pose).0,
        };
        Some(Self::new(self.id, self.space, q, tcp, target, self.v, self.a))
    }

    /// The thread that commanded the motion is gone: the arm brakes as the
    /// motion's own profile would have.
    pub fn abandon(&mut self) {
        let (space, a) = (self.space, self.a);
        self.brake(space, a, 0.0);
    }

    pub fn braking(&self) -> bool {
        self.braking.is_some()
    }

    fn duration(&self) -> f64 {
        match self.braking {
            Some(b) => b.since + b.speed / b.a,
            None => self.profile.duration(),
        }
    }

    /// The fraction of the path covered at the motion's elapsed time.
    fn fraction(&self) -> f64 {
        let Some(b) = self.braking else { return self.profile.fraction(self.elapsed) };
        if self.profile.distance <= 0.0 {
            return 1.0;
        }
        let t = (self.elapsed - b.since).clamp(0.0, b.speed / b.a);
        ((b.covered + b.speed * t - 0.5 * b.a * t * t) / self.profile.distance).clamp(0.0, 1.0)
    }

    /// Decelerates to a standstill along the path at `a`, given in `space`'s unit:
    /// stopl (m/s²) after a movel, stopj (rad/s²) after a movej. A deceleration in
    /// the other space's unit is converted at the current ratio of path speed to
    /// the other space's speed (`other_speed`), as the controller decelerates in the
    /// space it was told. A second stop does not soften the first.
    pub fn brake(&mut self, space: Space, a: f64, other_speed: f64) {
        let speed = self.profile.speed(self.elapsed);
        let a_path = if space == self.space || other_speed <= 1e-9 { a } else { a * speed / other_speed };
        let a_max = match self.space {
            Space::Joint => MAX_JOINT_ACCEL,
            Space::Tool => MAX_TOOL_ACCEL,
        };
        let a_path = a_path.clamp(1e-3, a_max);
        if let Some(b) = self.braking {
            if b.a >= a_path {
                return;
            }
        }
        let covered = self.fraction() * self.profile.distance;
        let speed = match self.braking {
            Some(b) => (b.speed - b.a * (self.elapsed - b.since)).max(0.0),
            None => speed,
        };
        self.braking = Some(Braking { since: self.elapsed, covered, speed, a: a_path });
    }

    /// Advances by `dt` at speed fraction `scaling`; returns the new joints.
    pub fn advance(&mut self, dt: f64, scaling: f64, q: [f64; 6], tcp: &Isometry3<f64>) -> (Step, [f64; 6]) {
        let duration = self.duration();
        self.elapsed = (self.elapsed + dt * scaling).min(duration);
        let f = self.fraction();
        let q = match self.to_q {
            Some(to_q) => std::array::from_fn(|j| self.from_q[j] + f * (to_q[j] - self.from_q[j])),
            None => {
                let pose = self.from_pose.lerp_slerp(&self.to_pose, f);
                match UR5E.inverse_nearest(&(pose * tcp.inverse()), &q) {
                    Ok(q) => q,
                    Err(_) => return (Step::Unreachable, q),
                }
            }
        };
        (if self.elapsed >= duration { Step::Done } else { Step::Moving }, q)
    }
}
/// Accelerate at `a` to `v`, cruise, decelerate at `a`, over `distance` (a
/// triangle when the distance is too short to reach `v`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Trapezoid {
    distance: f64,
    v: f64,
    a: f64,
}

impl Trapezoid {
    fn new(distance: f64, v: f64, a: f64, v_max: f64, a_max: f64) -> Self {
        Self { distance, v: v.clamp(1e-6, v_max), a: a.clamp(1e-6, a_max) }
    }

    /// The peak speed actually reached.
    fn peak(&self) -> f64 {
        self.v.min((self.distance * self.a).sqrt())
    }

    fn duration(&self) -> f64 {
        if self.distance <= 0.0 {
            return 0.0;
        }
        let peak = self.peak();
        let ramp = peak / self.a;
        ramp * 2.0 + (self.distance - peak * ramp) / peak
    }

    /// The path speed after `t` seconds.
    fn speed(&self, t: f64) -> f64 {
        let total = self.duration();
        if t <= 0.0 || t >= total {
            return 0.0;
        }
        (self.a * t).min(self.peak()).min(self.a * (total - t))
    }

    /// The fraction of the distance covered after `t` seconds.
    fn fraction(&self, t: f64) -> f64 {
        let total = self.duration();
        if total <= 0.0 || t >= total {
            return 1.0;
        }
        let peak = self.peak();
        let ramp = peak / self.a;
        let covered = if t < ramp {
            0.5 * self.a * t * t
        } else if t < total - ramp {
            0.5 * peak * ramp + peak * (t - ramp)
        } else {
            let left = total - t;
            self.distance - 0.5 * self.a * left * left
        };
        (covered / self.distance).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::{Motion, Space, Step, Trapezoid};
    use nalgebra::Isometry3;
    use std::f64::consts::FRAC_PI_2;
    use ur_kinematics::{TcpPose, UR5E};

    #[test]
    fn a_pure_rotation_takes_the_time_of_its_angle() {
        let q = [-FRAC_PI_2, -1.6, 1.6, -1.6, -FRAC_PI_2, 0.0];
        let start = TcpPose::from_isometry(&UR5E.forward(&q));
        let turned = {
            let mut t = start.to_isometry();
            t.rotation = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.2) * t.rotation;
            TcpPose::from_isometry(&t)
        };
        let tcp = Isometry3::identity();
        let mut motion = Motion::new(1, Space::Tool, q, &tcp, turned.0, 0.25, 1.2);
        // 0.2 rad at 0.25 "m/s" as rad/s with 1.2 /s² ramps: not an instant jump.
        let expected = Trapezoid::new(0.2, 0.25, 1.2, 3.0, 150.0).duration();
        let (step, _) = motion.advance(0.002, 1.0, q, &tcp);
        assert_eq!(step, Step::Moving, "one cycle does not finish a turn of 0.2 rad");
        let (mut step, mut at) = (Step::Moving, q);
        let mut t = 0.002;
        while step == Step::Moving {
            (step, at) = motion.advance(0.002, 1.0, at, &tcp);
            t += 0.002;
        }
        assert!((t - expected).abs() < 0.005, "{t} s vs {expected} s");
        let (d, angle) = TcpPose::from_isometry(&UR5E.forward(&at)).error_to(&turned);
        assert!(d < 1e-9 && angle < 1e-9, "ends at the target: {d} m, {angle} rad");
    }

    #[test]
    fn trapezoid_and_triangle_profiles() {
        // 0.1 m at 0.25 m/s, 1.2 m/s²: ramps of 0.208 s cover 0.052 m, cruise 0.192 s.
        let p = Trapezoid::new(0.1, 0.25, 1.2, 3.0, 150.0);
        let ramp = 0.25 / 1.2;
        assert!((p.duration() - (2.0 * ramp + (0.1 - 0.25 * ramp) / 0.25)).abs() < 1e-12);
        assert!((p.fraction(ramp) * 0.1 - 0.5 * 1.2 * ramp * ramp).abs() < 1e-12);
        assert_eq!(p.fraction(p.duration()), 1.0);
        assert!(p.fraction(0.5 * p.duration()) > 0.49 && p.fraction(0.5 * p.duration()) < 0.51);
        // Too short to reach the speed: a triangle of 2·sqrt(d/a).
        let t = Trapezoid::new(0.01, 1.0, 1.0, 3.0, 150.0);
        assert!((t.duration() - 2.0 * (0.01f64 / 1.0).sqrt()).abs() < 1e-12);
        // Speeds beyond the controller's limit are clamped to it.
        let fast = Trapezoid::new(1.0, 10.0, 150.0, 3.0, 150.0);
        assert!((fast.peak() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn speed_follows_the_profile() {
        let p = Trapezoid::new(0.1, 0.25, 1.2, 3.0, 150.0);
        assert!((p.speed(0.1) - 0.12).abs() < 1e-12);
        assert!((p.speed(0.5 * p.duration()) - 0.25).abs() < 1e-12);
        assert!((p.speed(p.duration() - 0.1) - 0.12).abs() < 1e-9);
        assert_eq!((p.speed(0.0), p.speed(p.duration())), (0.0, 0.0));
    }
}
