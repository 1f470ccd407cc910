//! The motion API: move_l / move_j to a target through the project's control
//! program (`pr3_control.script`, register map `ur_rtde::control_program`), with a
//! timeout on every move and a specific error for every way a move can end badly.
//!
//! What holds, whatever the controller does:
//! - a command goes out only on state younger than the stale limit, with a live
//!   receive task, to a program that identifies itself as ours;
//! - a move runs only while its call is alive and sees the arm: a fault, a timeout,
//!   a stop, a dropped future or a blind client withdraws it, and the program ends a
//!   withdrawn move the first cycle it runs (also after a pause and play), so no move
//!   reported as failed ever runs on;
//! - "done" is the program's answer for this move's sequence number, never an older
//!   one's.

mod error;
mod limits;
mod link;

pub use error::{MotionError, Tolerance};
pub use limits::{JOINT_ACCELERATION_MAX, JOINT_SPEED_MAX, TOOL_ACCELERATION_MAX, TOOL_SPEED_MAX};

use crate::session::{stale_after_for, RtdeConfig, RtdeError, RtdeSession, StateSample};
use link::{Command, Received};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use ur_kinematics::{Joints, TcpPose};
use ur_rtde::control_program as reg;
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};
use ur_rtde::Value;

/// How a motion client connects and paces itself.
#[derive(Debug, Clone)]
pub struct MotionConfig {
    /// host:port of the controller's RTDE server (30004).
    pub address: String,
    /// Longest wait for a connection, a reply or a stop to finish.
    pub timeout: Duration,
    /// State packages per second (e-Series: up to 500).
    pub frequency: f64,
    /// State older than this is not acted on; a move whose state goes this stale is
    /// withdrawn. Default: [`stale_after_for`] the frequency, at least 200 ms.
    pub stale_after: Duration,
    /// The watchdog kick period: the command is written this often. It must stay well
    /// under the program's watchdog time ([`reg::DEFAULT_WATCHDOG_S`]); an uplink stall
    /// of up to the watchdog time less one period does not stop a move.
    pub kick_period: Duration,
    /// How long `connect` retries inputs still IN_USE (a controller holds a closed
    /// connection's inputs a moment).
    pub in_use_retry: Duration,
}

impl MotionConfig {
    pub fn new(address: &str) -> Self {
        Self {
            address: address.into(),
            timeout: Duration::from_secs(2),
            frequency: 500.0,
            stale_after: stale_after_for(500.0).max(Duration::from_millis(200)),
            kick_period: Duration::from_millis(10),
            in_use_retry: Duration::from_secs(2),
        }
    }
}

/// The answer of the controller's own check of a pose ([`MotionClient::check_pose`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseCheck {
    /// `get_inverse_kin` near the current joints, with the active TCP.
    pub joints: Option<Joints>,
    /// `is_within_safety_limits`: reachable, inside joint limits and safety planes.
    pub within_safety_limits: bool,
}

/// Which space the last move ran in (and so which stop fits it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Space {
    Tool,
    Joint,
}

/// What the client and its stop handles share.
struct Shared {
    commands: Arc<watch::Sender<Command>>,
    sequence: std::sync::atomic::AtomicI32,
}

impl Shared {
    fn next_sequence(&self) -> i32 {
        self.sequence.fetch_add(1, std::sync::atomic::Ordering::SeqCst).wrapping_add(1)
    }

    fn current_sequence(&self) -> i32 {
        self.sequence.load(std::sync::atomic::Ordering::SeqCst)
    }

    fn send(&self, command: i32, sequence: i32, target: [f64; 6], v: f64, a: f64) {
        self.commands.send_replace(Command { command, sequence, target, v, a, closing: false });
    }

    /// Withdraws `sequence` if it is still the command (a newer one stays).
    fn withdraw(&self, sequence: i32) {
        self.commands.send_if_modified(|c| {
            let ours = c.sequence == sequence && c.command != reg::CMD_NONE;
            if ours {
                c.command = reg::CMD_NONE;
            }
            ours
        });
    }
}

/// Stops whatever move the client runs, from another task (an operator's Stop, a
/// cell's light curtain): the move's call then ends with [`MotionError::Stopped`].
#[derive(Clone)]
pub struct StopHandle {
    shared: Arc<Shared>,
    joint: Arc<std::sync::atomic::AtomicBool>,
}

impl StopHandle {
    /// Asks the program to decelerate at `deceleration` (m/s² after a move_l,
    /// rad/s² after a move_j).
    pub fn stop(&self, deceleration: f64) {
        let command =
            if self.joint.load(std::sync::atomic::Ordering::SeqCst) { reg::CMD_STOPJ } else { reg::CMD_STOPL };
        let sequence = self.shared.next_sequence();
        self.shared.send(command, sequence, [0.0; 6], 0.0, deceleration);
    }
}

/// A connection that moves the arm.
pub struct MotionClient {
    config: MotionConfig,
    shared: Arc<Shared>,
    state: watch::Receiver<Arc<Received>>,
    reader: Option<JoinHandle<RtdeError>>,
    writer: JoinHandle<RtdeError>,
    /// Why the stream ended, once it has.
    ended: Option<String>,
    last_joint: Arc<std::sync::atomic::AtomicBool>,
    reconnects: u64,
}

impl Drop for MotionClient {
    fn drop(&mut self) {
        // Withdraw any command; the write task sends it and ends.
        self.shared.commands.send_modify(|c| {
            c.command = reg::CMD_NONE;
            c.closing = true;
        });
        if let Some(reader) = &self.reader {
            reader.abort();
        }
    }
}

/// The outputs the motion client reads.
fn outputs() -> Vec<String> {
    [
        "timestamp",
        "actual_q",
        "actual_TCP_pose",
        "tcp_offset",
        "robot_mode",
        "safety_mode",
        "safety_status_bits",
        "runtime_state",
        "robot_status_bits",
        "speed_scaling",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(
        [reg::OUT_STATE, reg::OUT_SEQUENCE, reg::OUT_PROGRAM, reg::OUT_CHECK, reg::OUT_HEARTBEAT, reg::OUT_WATCHDOG_S]
            .map(String::from),
    )
    .chain((reg::OUT_JOINTS_FIRST..reg::OUT_JOINTS_FIRST + 6).map(|i| format!("output_double_register_{i}")))
    .collect()
}

fn int(sample: &StateSample, name: &str) -> i64 {
    match sample.get(name) {
        Some(Value::Int32(v)) => i64::from(*v),
        Some(Value::Uint32(v)) => i64::from(*v),
        _ => 0,
    }
}

fn double(sample: &StateSample, name: &str) -> f64 {
    match sample.get(name) {
        Some(Value::Double(v)) => *v,
        _ => f64::NAN,
    }
}

fn six(sample: &StateSample, name: &str) -> [f64; 6] {
    match sample.get(name) {
        Some(Value::Vector6d(v)) => *v,
        _ => [f64::NAN; 6],
    }
}

fn robot_mode(sample: &StateSample) -> RobotMode {
    RobotMode::from_number(int(sample, "robot_mode")).unwrap_or(RobotMode::Disconnected)
}

fn safety_mode(sample: &StateSample) -> SafetyMode {
    SafetyMode::from_number(int(sample, "safety_mode")).unwrap_or(SafetyMode::UndefinedSafetyMode)
}

fn runtime_state(sample: &StateSample) -> RuntimeState {
    RuntimeState::from_number(int(sample, "runtime_state")).unwrap_or(RuntimeState::Stopped)
}

/// Whatever in a state package ends a move: safety bits (guide §6.5), robot mode,
/// program state, the most specific first.
fn fault(sample: &StateSample) -> Option<MotionError> {
    let bits = int(sample, "safety_status_bits");
    let at = six(sample, "actual_TCP_pose");
    let bit = |n: u32| bits & (1 << n) != 0;
    if bit(5) || bit(6) || bit(7) {
        return Some(MotionError::EmergencyStop { at });
    }
    if bit(2) {
        return Some(MotionError::ProtectiveStop { at });
    }
    if bit(4) {
        return Some(MotionError::SafeguardStop { at });
    }
    if bit(8) {
        return Some(MotionError::Violation { at });
    }
    if bit(9) {
        return Some(MotionError::Fault { at });
    }
    let safety = safety_mode(sample);
    if bit(10) || !safety.allows_motion() {
        return Some(MotionError::SafetyStop { mode: safety, at });
    }
    let mode = robot_mode(sample);
    if mode != RobotMode::Running {
        return Some(MotionError::RobotModeChanged(mode));
    }
    let runtime = runtime_state(sample);
    if runtime != RuntimeState::Playing {
        return Some(MotionError::ProgramStopped(runtime));
    }
    None
}

impl MotionClient {
    /// Opens an RTDE session that owns the control program's input registers, with
    /// the default [`MotionConfig`].
    pub async fn connect(address: &str, timeout: Duration) -> Result<Self, MotionError> {
        Self::connect_with(MotionConfig { timeout, ..MotionConfig::new(address) }).await
    }

    /// Opens an RTDE session as `config` says; inputs IN_USE are retried for
    /// `config.in_use_retry`.
    pub async fn connect_with(config: MotionConfig) -> Result<Self, MotionError> {
        let (session, first) = Self::open(&config).await?;
        // Continue the program's sequence numbers rather than repeat one.
        let sequence = int(&first, reg::OUT_SEQUENCE) as i32;
        let (commands, _) = watch::channel(Command::none(sequence));
        let shared =
            Arc::new(Shared { commands: Arc::new(commands), sequence: std::sync::atomic::AtomicI32::new(sequence) });
        let (state, reader, writer) = Self::start_tasks(&config, &shared, session, first);
        Ok(Self {
            config,
            shared,
            state,
            reader: Some(reader),
            writer,
            ended: None,
            last_joint: Arc::new(std::sync::atomic::AtomicBool::new(false)),
            reconnects: 0,
        })
    }

    async fn open(config: &MotionConfig) -> Result<(RtdeSession, StateSample), MotionError> {
        let inputs = [reg::IN_COMMAND, reg::IN_SEQUENCE, reg::IN_WATCHDOG]
            .iter()
            .map(|s| s.to_string())
            .chain(reg::target_registers())
            .collect();
        let cfg = RtdeConfig {
            address: config.address.clone(),
            frequency: config.frequency,
            outputs: outputs(),
            inputs: vec![inputs],
            timeout: config.timeout,
            stale_after: config.stale_after,
        };
        let retry_until = Instant::now() + config.in_use_retry;
        let mut session = loop {
            match RtdeSession::connect(&cfg).await {
                Err(RtdeError::InUse { .. }) if Instant::now() < retry_until => {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
                other => break other?,
            }
        };
        let first = session.next().await?;
        Ok((session, first))
    }

    fn start_tasks(
        config: &MotionConfig,
        shared: &Arc<Shared>,
        session: RtdeSession,
        first: StateSample,
    ) -> (watch::Receiver<Arc<Received>>, JoinHandle<RtdeError>, JoinHandle<RtdeError>) {
        let (reader, writer) = session.into_split();
        let (tx, state) = watch::channel(Arc::new(Received { sample: first, at: Instant::now() }));
        let reader = link::spawn_reader(reader, tx);
        let writer = link::spawn_writer(
            writer,
            Arc::clone(&shared.commands),
            state.clone(),
            config.kick_period,
            config.stale_after,
        );
        (state, reader, writer)
    }

    /// Opens a new session after the last one ended (a dropped connection, a stale
    /// stream). Nothing resumes: the new session starts with no command, and the
    /// program ended whatever move it held when the old one went quiet. The next
    /// command reconnects by itself; this is for a caller that wants to now.
    pub async fn reconnect(&mut self) -> Result<(), MotionError> {
        if let Some(reader) = self.reader.take() {
            reader.abort();
        }
        self.writer.abort();
        let (session, first) = Self::open(&self.config).await?;
        let program_sequence = int(&first, reg::OUT_SEQUENCE) as i32;
        let sequence = self.shared.current_sequence().max(program_sequence);
        self.shared.sequence.store(sequence, std::sync::atomic::Ordering::SeqCst);
        self.shared.commands.send_replace(Command::none(sequence));
        let (state, reader, writer) = Self::start_tasks(&self.config, &self.shared, session, first);
        self.state = state;
        self.reader = Some(reader);
        self.writer = writer;
        self.ended = None;
        self.reconnects += 1;
        Ok(())
    }

    /// Sessions opened after the first ([`MotionClient::reconnect`]).
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    /// Whether the link runs and its state is younger than the stale limit: what
    /// the getters ([`Self::tcp_pose`], [`Self::safety_mode`], ...) read is the
    /// controller now. After a lost session it is false until a command (or
    /// [`Self::reconnect`]) connects again.
    pub fn is_live(&self) -> bool {
        !self.link_down() && self.state.borrow().at.elapsed() <= self.config.stale_after
    }

    /// Waits for the next state package (reconnecting a lost session first), so
    /// that what the getters read next was sampled after this call: a check right
    /// after an operator acted (an unlock, a reset) sees the result, not the state
    /// one period before it.
    pub async fn refresh(&mut self) -> Result<(), MotionError> {
        self.fresh().await.map(drop)
    }

    fn link_down(&self) -> bool {
        self.writer.is_finished() || self.reader.as_ref().is_none_or(|r| r.is_finished())
    }

    /// A handle that stops this client's moves from another task.
    pub fn stop_handle(&self) -> StopHandle {
        StopHandle { shared: Arc::clone(&self.shared), joint: Arc::clone(&self.last_joint) }
    }

    /// The newest state.
    fn latest(&self) -> Arc<Received> {
        Arc::clone(&self.state.borrow())
    }

    /// The TCP pose of the newest state.
    pub fn tcp_pose(&self) -> TcpPose {
        TcpPose(six(&self.latest().sample, "actual_TCP_pose"))
    }

    /// The joint angles of the newest state.
    pub fn joints(&self) -> Joints {
        six(&self.latest().sample, "actual_q")
    }

    /// The active TCP offset (flange frame) the controller reports.
    pub fn tcp_offset(&self) -> TcpPose {
        TcpPose(six(&self.latest().sample, "tcp_offset"))
    }

    pub fn robot_mode(&self) -> RobotMode {
        robot_mode(&self.latest().sample)
    }

    pub fn safety_mode(&self) -> SafetyMode {
        safety_mode(&self.latest().sample)
    }

    /// The runtime state of the controller's program.
    pub fn runtime_state(&self) -> RuntimeState {
        runtime_state(&self.latest().sample)
    }

    /// The speed slider's effect: the fraction of commanded speed the arm runs at.
    pub fn speed_scaling(&self) -> f64 {
        double(&self.latest().sample, "speed_scaling")
    }

    /// The watchdog time of the program that runs, seconds (NaN before it reports).
    pub fn program_watchdog_s(&self) -> f64 {
        double(&self.latest().sample, reg::OUT_WATCHDOG_S)
    }

    /// The next package, within the stale limit; an ended stream is its error.
    async fn next(&mut self) -> Result<Arc<Received>, MotionError> {
        let limit = self.config.stale_after;
        match tokio::time::timeout(limit, self.state.changed()).await {
            Ok(Ok(())) => return Ok(Arc::clone(&self.state.borrow_and_update())),
            Err(_) => {
                // A stale stream ends the session: the receive task goes (the write
                // task then withdraws any move), and the next command reconnects.
                if let Some(reader) = self.reader.take() {
                    reader.abort();
                }
                let age_ms = self.state.borrow().at.elapsed().as_millis();
                self.ended = Some(format!("no state for {age_ms} ms"));
                return Err(MotionError::StaleState { age_ms, limit_ms: limit.as_millis() });
            }
            Ok(Err(_)) => {}
        }
        // The reader ended: its error the first time, a reminder after that.
        if let Some(reader) = self.reader.take() {
            let error = reader.await.unwrap_or_else(|e| RtdeError::Protocol {
                address: self.config.address.clone(),
                what: format!("the receive task failed: {e}"),
            });
            self.ended = Some(error.to_string());
            return Err(MotionError::Rtde(error));
        }
        Err(MotionError::Rtde(RtdeError::Protocol {
            address: self.config.address.clone(),
            what: format!("the session ended earlier ({}); connect again", self.ended.as_deref().unwrap_or("?")),
        }))
    }

    /// A package that arrived after this call, from a live link: what a command
    /// may be decided on.
    /// A session that ended is reopened first ([`MotionClient::reconnect`]).
    async fn fresh(&mut self) -> Result<Arc<Received>, MotionError> {
        if self.link_down() {
            self.reconnect().await?;
        }
        self.state.borrow_and_update();
        self.next().await
    }

    /// Moves the TCP in a straight line to `target` (m/s, m/s²).
    pub async fn move_l(
        &mut self,
        target: TcpPose,
        v: f64,
        a: f64,
        tol: Tolerance,
        timeout: Duration,
    ) -> Result<(), MotionError> {
        limits::finite(&target.0)?;
        limits::tool(v, a)?;
        let now = self.fresh().await?;
        let (q, tcp) = (six(&now.sample, "actual_q"), TcpPose(six(&now.sample, "tcp_offset")).to_isometry());
        limits::linear_path(&q, &tcp, &target)?;
        self.run(reg::CMD_MOVEL, Space::Tool, target.0, v, a, timeout).await?;
        let (position_m, angle) = self.tcp_pose().error_to(&target);
        if position_m <= tol.position_m && angle <= tol.angle_rad {
            Ok(())
        } else {
            Err(MotionError::NotReached { position_m, angle_deg: angle.to_degrees(), tolerance: tol })
        }
    }

    /// Moves the joints to `target` (rad/s, rad/s²); reached means every joint within
    /// the tolerance (joints, not a TCP pose: the TCP and the arm's calibration are
    /// the controller's).
    pub async fn move_j(
        &mut self,
        target: Joints,
        v: f64,
        a: f64,
        tol: Tolerance,
        timeout: Duration,
    ) -> Result<(), MotionError> {
        limits::finite(&target)?;
        limits::joint(v, a)?;
        limits::joints(&target)?;
        self.run(reg::CMD_MOVEJ, Space::Joint, target, v, a, timeout).await?;
        let q = self.joints();
        let (joint, off) =
            (0..6).map(|j| (j, (q[j] - target[j]).abs())).fold((0, 0.0), |m, x| if x.1 > m.1 { x } else { m });
        if off <= tol.joint_rad {
            Ok(())
        } else {
            Err(MotionError::JointsNotReached { joint, joint_rad: off, tolerance: tol })
        }
    }

    /// Stops the arm: it decelerates at `deceleration` (m/s² after a move_l, rad/s²
    /// after a move_j: stopl or stopj, as the last move was) to a standstill; returns
    /// where it stopped. A move ends early by dropping its future, which itself
    /// stops the arm at the move's own acceleration; `stop` then returns at once.
    ///
    /// With the program paused (a protective or safeguard stop), the stop is latched:
    /// the program ends whatever move it held the first cycle it runs again, and
    /// `stop` returns the pose without waiting. With the program stopped or the arm
    /// unpowered nothing moves under this client's control and `stop` returns the
    /// pose at once.
    pub async fn stop(&mut self, deceleration: f64) -> Result<TcpPose, MotionError> {
        let joint = self.last_joint.load(std::sync::atomic::Ordering::SeqCst);
        let (command, space) = if joint { (reg::CMD_STOPJ, Space::Joint) } else { (reg::CMD_STOPL, Space::Tool) };
        self.stop_with(command, space, deceleration).await
    }

    /// stopl: decelerates in tool space at `deceleration` m/s².
    pub async fn stop_l(&mut self, deceleration: f64) -> Result<TcpPose, MotionError> {
        self.stop_with(reg::CMD_STOPL, Space::Tool, deceleration).await
    }

    /// stopj: decelerates in joint space at `deceleration` rad/s².
    pub async fn stop_j(&mut self, deceleration: f64) -> Result<TcpPose, MotionError> {
        self.stop_with(reg::CMD_STOPJ, Space::Joint, deceleration).await
    }

    async fn stop_with(&mut self, command: i32, space: Space, deceleration: f64) -> Result<TcpPose, MotionError> {
        match space {
            Space::Tool => limits::tool(limits::TOOL_SPEED_MAX, deceleration)?,
            Space::Joint => limits::joint(limits::JOINT_SPEED_MAX, deceleration)?,
        }
        let now = self.fresh().await?;
        if runtime_state(&now.sample) != RuntimeState::Playing {
            // Latched: the next cycle the program runs, it ends any move it held.
            let sequence = self.shared.next_sequence();
            self.shared.send(command, sequence, [0.0; 6], 0.0, deceleration);
            return Ok(self.tcp_pose());
        }
        if fault(&now.sample).is_some() {
            return Ok(self.tcp_pose());
        }
        let timeout = self.config.timeout;
        self.run(command, space, [0.0; 6], 0.0, deceleration, timeout).await?;
        Ok(self.tcp_pose())
    }

    /// The controller's own check of `pose` (`get_inverse_kin` near the current
    /// joints with the active TCP, `is_within_safety_limits`): the calibrated
    /// kinematics and the safety configuration that a local check does not know.
    pub async fn check_pose(&mut self, pose: TcpPose) -> Result<PoseCheck, MotionError> {
        limits::finite(&pose.0)?;
        let timeout = self.config.timeout;
        self.run(reg::CMD_CHECK_POSE, Space::Tool, pose.0, 0.0, 0.0, timeout).await?;
        let sample = &self.latest().sample;
        let check = int(sample, reg::OUT_CHECK);
        let joints =
            std::array::from_fn(|j| double(sample, &format!("output_double_register_{}", reg::OUT_JOINTS_FIRST + j)));
        Ok(PoseCheck { joints: (check & 1 != 0).then_some(joints), within_safety_limits: check & 2 != 0 })
    }

    /// Freedrive (teach mode) on or off: with it on the arm gives way to a hand
    /// (a person guides it to a viewpoint) and moves are refused.
    pub async fn set_freedrive(&mut self, on: bool) -> Result<(), MotionError> {
        let command = if on { reg::CMD_FREEDRIVE } else { reg::CMD_END_FREEDRIVE };
        let timeout = self.config.timeout;
        self.run(command, Space::Tool, [0.0; 6], 0.0, 0.0, timeout).await
    }

    /// Whether the controller reports freedrive (robot_status_bits bit 2).
    pub fn freedrive(&self) -> bool {
        int(&self.latest().sample, "robot_status_bits") & (1 << 2) != 0
    }

    /// Sets the active TCP (the camera's optical centre, say) in the flange frame;
    /// `actual_TCP_pose` and move_l targets refer to it from then on.
    pub async fn set_tcp(&mut self, tcp: TcpPose) -> Result<(), MotionError> {
        limits::finite(&tcp.0)?;
        if tcp.0[..3].iter().map(|x| x * x).sum::<f64>().sqrt() > 1.0 {
            return Err(MotionError::BadArgument {
                what: "TCP offset",
                value: tcp.0.to_vec(),
                why: "more than 1 m from the flange",
            });
        }
        let timeout = self.config.timeout;
        self.run(reg::CMD_SET_TCP, Space::Tool, tcp.0, 0.0, 0.0, timeout).await
    }

    /// Sets the payload: mass (kg, the UR5e carries up to 5) and centre of gravity
    /// (m, flange frame).
    pub async fn set_payload(&mut self, mass_kg: f64, cog_m: [f64; 3]) -> Result<(), MotionError> {
        if !(mass_kg.is_finite() && (0.0..=5.0).contains(&mass_kg)) || cog_m.iter().any(|x| !x.is_finite()) {
            let value = [mass_kg].into_iter().chain(cog_m).collect();
            return Err(MotionError::BadArgument {
                what: "payload",
                value,
                why: "mass 0-5 kg and a finite centre of gravity",
            });
        }
        let timeout = self.config.timeout;
        let target = [mass_kg, cog_m[0], cog_m[1], cog_m[2], 0.0, 0.0];
        self.run(reg::CMD_SET_PAYLOAD, Space::Tool, target, 0.0, 0.0, timeout).await
    }

    /// Refuses to command unless the arm is powered and free and our program plays:
    /// its identity register shows [`reg::PROGRAM_ID`] and its heartbeat moved
    /// between the two packages (`before`, `now`), which no other program keeps up,
    /// even one that inherited our last register values.
    fn ready(before: &StateSample, now: &StateSample) -> Result<(), MotionError> {
        let mode = robot_mode(now);
        if mode != RobotMode::Running {
            return Err(MotionError::NotReady(mode));
        }
        let safety = safety_mode(now);
        if !safety.allows_motion() {
            return Err(MotionError::Unsafe(safety));
        }
        if let Some(e) = fault(now) {
            return Err(match e {
                MotionError::ProgramStopped(r) => MotionError::ProgramNotRunning(r),
                other => other,
            });
        }
        let id = int(now, reg::OUT_PROGRAM) as i32;
        if id != reg::PROGRAM_ID {
            return Err(MotionError::NotOurProgram(format!("identity register {id}, expected {}", reg::PROGRAM_ID)));
        }
        if int(now, reg::OUT_HEARTBEAT) == int(before, reg::OUT_HEARTBEAT) {
            return Err(MotionError::NotOurProgram(format!(
                "its heartbeat register stands at {}",
                int(now, reg::OUT_HEARTBEAT)
            )));
        }
        Ok(())
    }

    /// Sends one command and follows it to its end. Any fault, a stale stream, a
    /// stop from a handle or the timeout ends it with its error; on every way out
    /// (the future dropped included) the command is withdrawn, so it never runs on.
    async fn run(
        &mut self,
        command: i32,
        space: Space,
        target: [f64; 6],
        v: f64,
        a: f64,
        timeout: Duration,
    ) -> Result<(), MotionError> {
        let before = self.latest();
        let now = self.fresh().await?;
        Self::ready(&before.sample, &now.sample)?;
        let sequence = self.shared.next_sequence();
        let moving = command == reg::CMD_MOVEL || command == reg::CMD_MOVEJ;
        if moving {
            self.last_joint.store(space == Space::Joint, std::sync::atomic::Ordering::SeqCst);
        }
        self.shared.send(command, sequence, target, v, a);
        let _withdraw = Withdraw { shared: Arc::clone(&self.shared), sequence };
        // Time at full speed: controller time scaled by the speed slider (at least
        // a tenth), so a slow slider stretches the timeout instead of failing moves.
        let mut progressed = 0.0;
        let mut last = double(&now.sample, "timestamp");
        loop {
            let received = self.next().await?;
            let sample = &received.sample;
            if let Some(e) = fault(sample) {
                return Err(e);
            }
            let t = double(sample, "timestamp");
            progressed += (t - last).max(0.0) * double(sample, "speed_scaling").clamp(0.1, 1.0);
            last = t;
            if self.shared.current_sequence() != sequence {
                // A stop handle sent a stop: follow it to its end, then report.
                return self.follow_stop(timeout).await;
            }
            if int(sample, reg::OUT_SEQUENCE) as i32 == sequence {
                match int(sample, reg::OUT_STATE) as i32 {
                    reg::STATE_DONE => return Ok(()),
                    reg::STATE_WATCHDOG => {
                        return Err(MotionError::Watchdog { timeout_s: double(sample, reg::OUT_WATCHDOG_S) })
                    }
                    reg::STATE_ABORTED => return Err(MotionError::Aborted),
                    reg::STATE_UNKNOWN_COMMAND => return Err(MotionError::UnknownCommand(command)),
                    reg::STATE_REFUSED_FREEDRIVE => return Err(MotionError::Freedrive),
                    _ => {}
                }
            }
            if progressed > timeout.as_secs_f64() {
                if moving {
                    // Stop the arm, at the move's own acceleration, before reporting.
                    let stop = if space == Space::Joint { reg::CMD_STOPJ } else { reg::CMD_STOPL };
                    let stop_sequence = self.shared.next_sequence();
                    self.shared.send(stop, stop_sequence, [0.0; 6], 0.0, a);
                    let _ = self.follow_stop(self.config.timeout).await;
                }
                return Err(MotionError::Timeout { seconds: timeout.as_secs_f64() });
            }
        }
    }

    /// Follows the stop command now in the registers until the program reports it
    /// done; the move it ended is reported [`MotionError::Stopped`].
    async fn follow_stop(&mut self, timeout: Duration) -> Result<(), MotionError> {
        let deadline = Instant::now() + timeout;
        loop {
            let sequence = self.shared.current_sequence();
            let received = self.next().await?;
            let sample = &received.sample;
            if let Some(e) = fault(sample) {
                return Err(e);
            }
            if int(sample, reg::OUT_SEQUENCE) as i32 == sequence
                && int(sample, reg::OUT_STATE) as i32 == reg::STATE_DONE
            {
                return Err(MotionError::Stopped);
            }
            if Instant::now() > deadline {
                return Err(MotionError::Timeout { seconds: timeout.as_secs_f64() });
            }
        }
    }
}

/// Withdraws a command when its call ends, however it ends.
struct Withdraw {
    shared: Arc<Shared>,
    sequence: i32,
}

impl Drop for Withdraw {
    fn drop(&mut self) {
        self.shared.withdraw(self.sequence);
    }
}
