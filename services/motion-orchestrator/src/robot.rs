//! The arm as the orchestrator uses it: one motion client (connected on first use,
//! the control program uploaded when the controller runs another or none), a stop
//! that works while a move holds the client, and the fault latch: after a move
//! ends in any way but success or an operator's stop, nothing moves until
//! [`Robot::clear_fault`] finds the controller back to normal.

use std::sync::Mutex;
use std::time::Duration;
use ur_kinematics::{Joints, TcpPose};
use ur_link::{upload_control_program, MotionClient, MotionConfig, MotionError, StopHandle, Tolerance};
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};

/// Where the controller is and how the link runs.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotConfig {
    /// The controller's host (RTDE on 30004, the script port on 30002).
    pub host: String,
    /// Longest wait for a connection or a reply.
    pub timeout: Duration,
    /// RTDE state rate (Hz).
    pub frequency: f64,
    /// The control program's watchdog time (s).
    pub watchdog_s: f64,
    /// Tool acceleration of every linear move (m/s²).
    pub acceleration: f64,
    /// How long one move may take, at full speed (the slider stretches it).
    pub move_timeout: Duration,
}

impl RobotConfig {
    pub fn rtde_address(&self) -> String {
        format!("{}:30004", self.host)
    }

    pub fn script_address(&self) -> String {
        format!("{}:30002", self.host)
    }
}

/// Why the arm did not do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A fault is latched: nothing moves until ClearFault.
    #[error("a fault is latched ({0}): nothing moves until ClearFault")]
    Latched(String),
    /// The move was refused before it went out (nothing moved).
    #[error("the arm did not move: {0}")]
    Refused(Box<MotionError>),
    /// The move ended badly; the fault is now latched.
    #[error("{0}")]
    Fault(Box<MotionError>),
    /// An operator stopped it.
    #[error("stopped by an operator")]
    Stopped,
    /// ClearFault found the controller not back to normal; the fault stays latched.
    #[error("{0}")]
    NotNormal(String),
    /// The controller cannot be reached, or our program cannot be started there.
    #[error("the robot at {address} is unavailable: {reason}")]
    Unavailable { address: String, reason: String },
}

/// What GetRobotState shows.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotSnapshot {
    pub connected: bool,
    pub tcp_pose: TcpPose,
    pub joints: Joints,
    pub tcp_offset: TcpPose,
    pub robot_mode: String,
    pub safety_mode: String,
    pub runtime_state: String,
    pub freedrive: bool,
    pub speed_scaling: f64,
    pub fault: Option<String>,
}

pub struct Robot {
    config: RobotConfig,
    client: tokio::sync::Mutex<Option<MotionClient>>,
    stop: Mutex<Option<StopHandle>>,
    fault: Mutex<Option<String>>,
}

/// Errors that mean the move never went out: the arm did not move, so they are
/// refusals, not faults.
fn refused_before_motion(error: &MotionError) -> bool {
    matches!(
        error,
        MotionError::NotReady(_)
            | MotionError::Unsafe(_)
            | MotionError::ProgramNotRunning(_)
            | MotionError::NotOurProgram(_)
            | MotionError::Freedrive
            | MotionError::BadArgument { .. }
            | MotionError::BadTarget(_)
            | MotionError::OutOfRange { .. }
            | MotionError::Unreachable(_)
    )
}

/// Whether uploading our control program would cure the error.
fn program_missing(error: &MotionError) -> bool {
    matches!(error, MotionError::ProgramNotRunning(_) | MotionError::NotOurProgram(_))
}

impl Robot {
    pub fn new(config: RobotConfig) -> Self {
        Self { config, client: tokio::sync::Mutex::new(None), stop: Mutex::new(None), fault: Mutex::new(None) }
    }

    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    fn unavailable(&self, reason: impl std::fmt::Display) -> RobotError {
        RobotError::Unavailable { address: self.config.host.clone(), reason: reason.to_string() }
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<String> {
        self.fault.lock().expect("fault latch").clone()
    }

    fn latch(&self, why: &str) {
        let mut fault = self.fault.lock().expect("fault latch");
        if fault.is_none() {
            tracing::warn!(fault = why, "fault latched: nothing moves until ClearFault");
            *fault = Some(why.to_owned());
        }
    }

    /// Refuses when a fault is latched.
    pub fn ensure_no_fault(&self) -> Result<(), RobotError> {
        match self.fault() {
            Some(fault) => Err(RobotError::Latched(fault)),
            None => Ok(()),
        }
    }

    /// The client, connected, its state live (a session lost or gone stale, as
    /// after a fault, is opened again: a reading never comes from the past).
    async fn connected(&self) -> Result<tokio::sync::MutexGuard<'_, Option<MotionClient>>, RobotError> {
        let mut guard = self.client.lock().await;
        if let Some(client) = guard.as_mut().filter(|c| !c.is_live()) {
            client.reconnect().await.map_err(|e| self.unavailable(e))?;
        }
        if guard.is_none() {
            let config = MotionConfig {
                timeout: self.config.timeout,
                frequency: self.config.frequency,
                stale_after: ur_link::stale_after_for(self.config.frequency).max(Duration::from_millis(200)),
                ..MotionConfig::new(&self.config.rtde_address())
            };
            let client = MotionClient::connect_with(config).await.map_err(|e| self.unavailable(e))?;
            *self.stop.lock().expect("stop handle") = Some(client.stop_handle());
            *guard = Some(client);
        }
        Ok(guard)
    }

    async fn upload_program(&self) -> Result<(), RobotError> {
        let instance = upload_control_program(
            &self.config.script_address(),
            &self.config.rtde_address(),
            self.config.watchdog_s,
            self.config.timeout.max(Duration::from_secs(5)),
        )
        .await
        .map_err(|e| self.unavailable(e))?;
        tracing::info!(instance, "control program uploaded");
        Ok(())
    }

    /// Runs one motion command through the client, uploading the control program
    /// once when it is not running, and sorts the outcome into refusal, fault or stop.
    async fn command<T>(
        &self,
        what: &str,
        run: impl for<'c> Fn(
            &'c mut MotionClient,
        )
            -> std::pin::Pin<Box<dyn std::future::Future<Output = Result<T, MotionError>> + Send + 'c>>,
    ) -> Result<T, RobotError> {
        self.ensure_no_fault()?;
        let mut guard = self.connected().await?;
        let client = guard.as_mut().expect("connected");
        let mut outcome = run(client).await;
        if outcome.as_ref().err().is_some_and(program_missing) {
            drop(guard);
            self.upload_program().await?;
            let mut guard = self.connected().await?;
            outcome = run(guard.as_mut().expect("connected")).await;
        }
        match outcome {
            Ok(value) => Ok(value),
            Err(MotionError::Stopped) => Err(RobotError::Stopped),
            Err(e) if refused_before_motion(&e) => Err(RobotError::Refused(Box::new(e))),
            Err(e) => {
                self.latch(&format!("{what}: {e}"));
                Err(RobotError::Fault(Box::new(e)))
            }
        }
    }

    /// A straight-line move of the TCP to `target` at `speed` (m/s); returns the TCP
    /// pose and joints reached.
    pub async fn move_l(&self, target: TcpPose, speed: f64) -> Result<(TcpPose, Joints), RobotError> {
        let (a, timeout) = (self.config.acceleration, self.config.move_timeout);
        self.command("move_l", move |client| {
            Box::pin(async move {
                client.move_l(target, speed, a, Tolerance::default(), timeout).await?;
                Ok((client.tcp_pose(), client.joints()))
            })
        })
        .await
    }

    /// Freedrive on or off.
    pub async fn set_freedrive(&self, on: bool) -> Result<(), RobotError> {
        self.command(if on { "freedrive on" } else { "freedrive off" }, move |client| {
            Box::pin(async move { client.set_freedrive(on).await })
        })
        .await
    }

    /// Stops the arm now, also while another task's move holds the client.
    pub fn stop_now(&self, deceleration: f64) -> bool {
        match self.stop.lock().expect("stop handle").as_ref() {
            Some(handle) => {
                handle.stop(deceleration);
                true
            }
            None => false,
        }
    }

    /// The arm now (connecting if need be; a controller that cannot be reached is
    /// reported as not connected, with the latch).
    pub async fn snapshot(&self) -> RobotSnapshot {
        let fault = self.fault();
        let Ok(guard) = self.connected().await else {
            return RobotSnapshot {
                connected: false,
                tcp_pose: TcpPose([0.0; 6]),
                joints: [0.0; 6],
                tcp_offset: TcpPose([0.0; 6]),
                robot_mode: String::new(),
                safety_mode: String::new(),
                runtime_state: String::new(),
                freedrive: false,
                speed_scaling: 0.0,
                fault,
            };
        };
        let client = guard.as_ref().expect("connected");
        RobotSnapshot {
            connected: true,
            tcp_pose: client.tcp_pose(),
            joints: client.joints(),
            tcp_offset: client.tcp_offset(),
            robot_mode: format!("{:?}", client.robot_mode()),
            safety_mode: format!("{:?}", client.safety_mode()),
            runtime_state: format!("{:?}", client.runtime_state()),
            freedrive: client.freedrive(),
            speed_scaling: client.speed_scaling(),
            fault,
        }
    }

    /// Clears the latched fault when the controller is back to normal (powered,
    /// brakes released, safety NORMAL, not in freedrive); returns the fault cleared.
    pub async fn clear_fault(&self) -> Result<Option<String>, RobotError> {
        let mut guard = self.connected().await?;
        let client = guard.as_mut().expect("connected");
        // Judged on a package sampled after this call: the operator may have
        // unlocked a moment ago.
        client.refresh().await.map_err(|e| self.unavailable(e))?;
        let (robot, safety) = (client.robot_mode(), client.safety_mode());
        if safety != SafetyMode::Normal && safety != SafetyMode::Reduced {
            return Err(RobotError::NotNormal(format!(
                "the controller is still in safety mode {safety:?}: unlock the protective stop (pendant or \
                 dashboard `unlock protective stop`) or reset the safety system first"
            )));
        }
        if robot != RobotMode::Running {
            return Err(RobotError::NotNormal(format!(
                "the arm is in robot mode {robot:?}: power it on and release the brakes first"
            )));
        }
        if client.runtime_state() == RuntimeState::Playing && client.freedrive() {
            return Err(RobotError::NotNormal("freedrive is on: end it first".into()));
        }
        drop(guard);
        let cleared = self.fault.lock().expect("fault latch").take();
        if let Some(fault) = &cleared {
            tracing::info!(fault, "fault cleared");
        }
        Ok(cleared)
    }
}
