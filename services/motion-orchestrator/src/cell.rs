//! One robot cell as the orchestrator drives it: the arm, the services it calls,
//! the run database, the image store, the cell's limits, and the rule that one
//! activity (an inspection, a teach step, a calibration) holds the arm at a time.

use crate::clients::{Capture, Clients, Estimate};
use crate::error::OrchestratorError;
use crate::plan::CellLimits;
use crate::robot::Robot;
use pr3_store::{ArtifactStore, Database};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use ur_kinematics::DhParams;

pub struct Cell {
    /// This orchestrator's cell name (its runs carry it).
    pub name: String,
    pub robot: Robot,
    pub clients: Clients,
    pub db: Database,
    pub images: Arc<dyn ArtifactStore>,
    pub limits: CellLimits,
    pub arm: DhParams,
    busy: Arc<tokio::sync::Mutex<()>>,
    activity: Mutex<Option<String>>,
    stop_requested: AtomicBool,
    /// The inspection run in progress.
    pub(crate) current_run: Mutex<Option<String>>,
    pub(crate) teach: Mutex<Option<crate::teach::Session>>,
}

/// Held while an activity has the arm; dropping it frees the cell.
pub struct Activity<'a> {
    cell: &'a Cell,
    _guard: tokio::sync::OwnedMutexGuard<()>,
}

impl Drop for Activity<'_> {
    fn drop(&mut self) {
        *self.cell.activity.lock().expect("activity") = None;
    }
}

/// One capture at the current pose, stored, with the pose measured on it.
pub struct Measurement {
    pub capture: Capture,
    pub image_sha256: String,
    pub estimate: Estimate,
    /// Capture, storage and pose time.
    pub elapsed: Duration,
}

impl Cell {
    pub fn new(
        name: String,
        robot: Robot,
        clients: Clients,
        db: Database,
        images: Arc<dyn ArtifactStore>,
        limits: CellLimits,
        arm: DhParams,
    ) -> Self {
        Self {
            name,
            robot,
            clients,
            db,
            images,
            limits,
            arm,
            busy: Arc::new(tokio::sync::Mutex::new(())),
            activity: Mutex::new(None),
            stop_requested: AtomicBool::new(false),
            current_run: Mutex::new(None),
            teach: Mutex::new(None),
        }
    }

    /// Takes the arm for `what`, or says who has it.
    pub fn begin(&self, what: String) -> Result<Activity<'_>, OrchestratorError> {
        let guard = Arc::clone(&self.busy)
            .try_lock_owned()
            .map_err(|_| OrchestratorError::Busy(self.activity().unwrap_or_else(|| "another activity".into())))?;
        *self.activity.lock().expect("activity") = Some(what);
        self.stop_requested.store(false, Ordering::SeqCst);
        Ok(Activity { cell: self, _guard: guard })
    }

    /// What holds the arm now.
    pub fn activity(&self) -> Option<String> {
        self.activity.lock().expect("activity").clone()
    }

    /// An operator's stop: the arm decelerates now and the activity ends; returns
    /// the inspection run it stopped, if one ran.
    pub fn stop(&self) -> Option<String> {
        self.stop_requested.store(true, Ordering::SeqCst);
        self.robot.stop_now(self.robot.config().acceleration.max(1.0));
        self.current_run.lock().expect("current run").clone()
    }

    pub fn stop_requested(&self) -> bool {
        self.stop_requested.load(Ordering::SeqCst)
    }

    /// Stores `bytes` in the image store.
    pub async fn store_image(&self, bytes: Vec<u8>) -> Result<String, OrchestratorError> {
        let images = Arc::clone(&self.images);
        tokio::task::spawn_blocking(move || images.put_blob(&bytes))
            .await
            .map_err(|e| OrchestratorError::Worker { stage: "storing an image", message: e.to_string() })?
            .map_err(OrchestratorError::Store)
    }

    /// Captures where the arm is, stores the image and measures the pose on it.
    pub async fn measure(&self, model: &str) -> Result<Measurement, OrchestratorError> {
        let started = Instant::now();
        let capture = self.clients.capture().await?;
        let image_sha256 = self.store_image(capture.png.clone()).await?;
        let estimate = self.clients.estimate(model, &capture.png).await?;
        Ok(Measurement { capture, image_sha256, estimate, elapsed: started.elapsed() })
    }
}
