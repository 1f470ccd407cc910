//! Training jobs: submission, the local worker pool that runs them, and the live
//! view WatchJob streams.
//!
//! The database is the truth: a job is claimed from it (QUEUED to RUNNING), its
//! progress saved to it every few seconds, its end written to it. What lives only
//! in this process is each job's latest record (a `watch` channel: every step
//! reaches a watcher at once) and its cancel token. A process that dies leaves its
//! jobs RUNNING in the database; the next one marks them INTERRUPTED at start-up.

use crate::dataset_files::{blocking, DatasetFiles};
use crate::error::TrainingError;
use crate::progress::{JobProgress, ProgressSink, Validation};
use crate::request::JobRequest;
use pr3_store::{
    ArtifactStore, Database, JobRecord, JobState, JobStore, JobUpdate, Lineage, ModelRegistry, NewJob, NewModelVersion,
    StoreError,
};
use pr3_train::{CancelToken, Hooks, TrainConfig, TrainError};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{watch, Notify};

/// What a running job has in this process.
struct Live {
    record: watch::Sender<JobRecord>,
    cancel: CancelToken,
}

/// The job table, the workers and the live views.
pub struct Jobs {
    db: Database,
    artifacts: Arc<dyn ArtifactStore>,
    datasets: Arc<DatasetFiles>,
    device: tch::Device,
    progress_interval: Duration,
    /// Each job's folder: its training's epoch checkpoints and the model before
    /// it is stored. Kept while the job can resume, removed when it has ended.
    work_dir: PathBuf,
    live: Mutex<HashMap<String, Live>>,
    wake: Notify,
    stopping: watch::Sender<bool>,
}

impl Jobs {
    pub fn new(
        db: Database,
        artifacts: Arc<dyn ArtifactStore>,
        datasets: Arc<DatasetFiles>,
        device: tch::Device,
        progress_interval: Duration,
        work_dir: PathBuf,
    ) -> Self {
        Self {
            db,
            artifacts,
            datasets,
            device,
            progress_interval,
            work_dir,
            live: Mutex::new(HashMap::new()),
            wake: Notify::new(),
            stopping: watch::channel(false).0,
        }
    }

    /// Marks the jobs a dead process left RUNNING as INTERRUPTED.
    pub async fn recover(&self) -> Result<Vec<String>, TrainingError> {
        let reason = "the training service stopped while this job ran; ResumeJob trains it again";
        Ok(self.db.interrupt_running(reason).await?)
    }

    /// Queues a job, or returns the one its idempotency key made.
    pub async fn submit(&self, request: JobRequest, key: Option<String>) -> Result<JobRecord, TrainingError> {
        let revision = if request.revision == 0 { None } else { Some(request.revision) };
        let (record, _) = self.datasets.revision(&request.dataset, revision).await?;
        if let Some(key) = &key {
            if key.len() > 256 {
                return Err(TrainingError::invalid("idempotency_key", "is longer than 256 characters"));
            }
        }
        let missing = record.contents.missing();
        if !missing.is_empty() {
            return Err(TrainingError::Incomplete {
                dataset: record.dataset,
                revision: record.revision,
                missing: missing.into_iter().map(String::from).collect(),
            });
        }
        pr3_store::registry::validate_name("model_name", &request.model_name)?;
        request.options.train_config()?;
        let new = NewJob {
            idempotency_key: key,
            request_json: request.to_json(),
            dataset: record.dataset,
            revision: record.revision,
            model_name: request.model_name.clone(),
        };
        let submitted = self.db.submit(new).await?;
        if submitted.created {
            tracing::info!(job = %submitted.job.id, dataset = %submitted.job.dataset, revision = submitted.job.revision, "job queued");
            self.wake.notify_waiters();
        }
        Ok(submitted.job)
    }

    /// A job as it is now (the live record while it runs here).
    pub async fn get(&self, id: &str) -> Result<JobRecord, TrainingError> {
        if let Some(live) = self.live.lock().expect("live jobs").get(id) {
            return Ok(live.record.borrow().clone());
        }
        Ok(self.db.job(id).await?)
    }

    pub async fn list(&self, dataset: Option<&str>) -> Result<Vec<JobRecord>, TrainingError> {
        let mut jobs = self.db.list_jobs(dataset).await?;
        let live = self.live.lock().expect("live jobs");
        for job in &mut jobs {
            if let Some(l) = live.get(&job.id) {
                *job = l.record.borrow().clone();
            }
        }
        Ok(jobs)
    }

    /// The job now, then each change, until it ends or the service stops.
    pub async fn watch(&self, id: &str) -> Result<watch::Receiver<JobRecord>, TrainingError> {
        if let Some(l) = self.live.lock().expect("live jobs").get(id) {
            return Ok(l.record.subscribe());
        }
        let record = self.db.job(id).await?;
        if record.state.is_final() {
            return Ok(watch::channel(record).1);
        }
        // Queued or interrupted: a channel of its own, which a worker taking the job
        // goes on with.
        let receiver = {
            let mut live = self.live.lock().expect("live jobs");
            let entry = live
                .entry(id.to_owned())
                .or_insert_with(|| Live { record: watch::channel(record).0, cancel: CancelToken::new() });
            entry.record.subscribe()
        };
        // A worker may have run it to its end between the read and the insert.
        let now = self.db.job(id).await?;
        if now.state.is_final() {
            self.publish_final(&now);
        }
        Ok(receiver)
    }

    /// A receiver that says when the service stops.
    pub fn stopping(&self) -> watch::Receiver<bool> {
        self.stopping.subscribe()
    }

    /// Stops a queued, running or interrupted job. A running one ends at its next
    /// training step; the call waits for that (at most `wait`).
    pub async fn cancel(&self, id: &str, wait: Duration) -> Result<JobRecord, TrainingError> {
        let record = self.db.job(id).await?;
        let from = match record.state {
            JobState::Queued => JobState::Queued,
            JobState::Interrupted => JobState::Interrupted,
            JobState::Running => {
                let receiver = {
                    let live = self.live.lock().expect("live jobs");
                    live.get(id).map(|l| {
                        l.cancel.cancel();
                        l.record.subscribe()
                    })
                };
                let Some(mut receiver) = receiver else {
                    return Err(StoreError::FailedPrecondition(format!(
                        "{id} is RUNNING in another process of this database; cancel it there"
                    ))
                    .into());
                };
                let ended = async { receiver.wait_for(|r| r.state != JobState::Running).await.map(|r| r.clone()) };
                return match tokio::time::timeout(wait, ended).await {
                    Ok(Ok(record)) => Ok(record),
                    _ => Ok(self.get(id).await?),
                };
            }
            _ => {
                return Err(StoreError::FailedPrecondition(format!(
                    "{id} has ended {}: there is nothing to cancel",
                    record.state.as_str()
                ))
                .into())
            }
        };
        let update = JobUpdate { error: Some("cancelled by CancelJob".into()), ..JobUpdate::default() };
        let record = self.db.transition(id, &[from], JobState::Cancelled, update).await?;
        self.publish_final(&record);
        Ok(record)
    }

    /// Queues an INTERRUPTED job again.
    pub async fn resume(&self, id: &str) -> Result<JobRecord, TrainingError> {
        let update = JobUpdate { error: Some(String::new()), ..JobUpdate::default() };
        let record = self.db.transition(id, &[JobState::Interrupted], JobState::Queued, update).await?;
        if let Some(l) = self.live.lock().expect("live jobs").get(id) {
            l.record.send_replace(record.clone());
        }
        self.wake.notify_waiters();
        Ok(record)
    }

    fn publish_final(&self, record: &JobRecord) {
        if let Some(live) = self.live.lock().expect("live jobs").remove(&record.id) {
            live.record.send_replace(record.clone());
        }
    }

    /// Runs `workers` workers until [`Self::stop`]; each takes the oldest queued job.
    pub async fn run_workers(self: &Arc<Self>, workers: usize) {
        let mut all = tokio::task::JoinSet::new();
        for _ in 0..workers {
            let jobs = Arc::clone(self);
            all.spawn(async move { jobs.worker().await });
        }
        while all.join_next().await.is_some() {}
    }

    /// Asks the workers to stop: running trainings end at their next step as
    /// INTERRUPTED (they can be resumed), queued ones wait for the next start.
    pub fn stop(&self) {
        self.stopping.send_replace(true);
        for live in self.live.lock().expect("live jobs").values() {
            live.cancel.cancel();
        }
        self.wake.notify_waiters();
    }

    async fn worker(&self) {
        let mut stopping = self.stopping.subscribe();
        while !*stopping.borrow() {
            let woken = self.wake.notified();
            match self.db.claim_next().await {
                Ok(Some(job)) => self.run(job).await,
                Ok(None) => {
                    tokio::select! {
                        () = woken => {}
                        _ = stopping.changed() => {}
                        () = tokio::time::sleep(Duration::from_secs(5)) => {}
                    }
                }
                Err(error) => {
                    tracing::warn!(%error, "cannot read the job queue; trying again in 5 s");
                    tokio::time::sleep(Duration::from_secs(5)).await;
                }
            }
        }
    }

    /// Runs one claimed job to its end and writes the end.
    async fn run(&self, job: JobRecord) {
        let id = job.id.clone();
        let (record, cancel) = {
            let mut live = self.live.lock().expect("live jobs");
            let entry = live
                .entry(id.clone())
                .or_insert_with(|| Live { record: watch::channel(job.clone()).0, cancel: CancelToken::new() });
            entry.record.send_replace(job.clone());
            // A stop asked before the claim still applies.
            if *self.stopping.borrow() {
                entry.cancel.cancel();
            }
            (entry.record.clone(), entry.cancel.clone())
        };
        tracing::info!(job = %id, attempt = job.attempts, "job started");
        let outcome = self.train_and_register(&job, &record, &cancel).await;
        let (state, update) = match outcome {
            Ok((model, validation, progress)) => (
                JobState::Succeeded,
                JobUpdate {
                    model: Some(model),
                    validation_json: Some(serde_json::to_string(&validation).expect("json")),
                    progress_json: Some(serde_json::to_string(&progress).expect("json")),
                    ..JobUpdate::default()
                },
            ),
            Err(TrainingError::Cancelled) if *self.stopping.borrow() => (
                JobState::Interrupted,
                JobUpdate {
                    error: Some("the training service stopped while this job ran; ResumeJob trains it again".into()),
                    ..JobUpdate::default()
                },
            ),
            Err(TrainingError::Cancelled) => (
                JobState::Cancelled,
                JobUpdate { error: Some("cancelled by CancelJob".into()), ..JobUpdate::default() },
            ),
            Err(error) => (JobState::Failed, JobUpdate { error: Some(error.to_string()), ..JobUpdate::default() }),
        };
        let progress = record.borrow().progress_json.clone();
        let update = JobUpdate { progress_json: update.progress_json.or(Some(progress)), ..update };
        if state.is_final() {
            let work = self.work_dir.join(&id);
            if let Err(error) = std::fs::remove_dir_all(&work) {
                if error.kind() != std::io::ErrorKind::NotFound {
                    tracing::warn!(job = %id, %error, folder = %work.display(), "cannot remove the job's folder");
                }
            }
        }
        match self.db.transition(&id, &[JobState::Running], state, update).await {
            Ok(ended) => {
                tracing::info!(job = %id, state = ended.state.as_str(), error = %ended.error, model = %ended.model, "job ended");
                self.publish_final(&ended);
            }
            Err(error) => {
                tracing::error!(job = %id, %error, "cannot record the job's end; it stays RUNNING until the next start");
                self.live.lock().expect("live jobs").remove(&id);
            }
        }
    }

    async fn train_and_register(
        &self,
        job: &JobRecord,
        record: &watch::Sender<JobRecord>,
        cancel: &CancelToken,
    ) -> Result<(String, Validation, JobProgress), TrainingError> {
        let request = JobRequest::from_json(&job.request_json)?;
        let cfg = request.options.train_config()?;
        let (_, folder) = self.datasets.revision(&job.dataset, Some(job.revision)).await?;
        let publish = {
            let record = record.clone();
            move |progress: &JobProgress| {
                let json = serde_json::to_string(progress).expect("json");
                record.send_modify(|r| r.progress_json = json);
            }
        };
        let sink = Arc::new(ProgressSink::new(total_steps(&cfg), publish));
        let work = self.work_dir.join(&job.id);
        let (model_dir, checkpoints) = (work.join("model"), work.join("checkpoints"));
        let training = {
            let (sink, cancel, device, model_dir) = (Arc::clone(&sink), cancel.clone(), self.device, model_dir.clone());
            blocking("training", move || {
                let dataset = pr3_synth::Dataset::load(&folder)
                    .map_err(|e| TrainingError::invalid("dataset", format!("the revision does not load: {e}")))?;
                let hooks = Hooks { progress: &*sink, cancel: &cancel };
                pr3_train::train_resumable(&dataset, &cfg, device, &model_dir, hooks, &checkpoints).map_err(|e| match e
                {
                    TrainError::Cancelled => TrainingError::Cancelled,
                    other => TrainingError::Training(other.to_string()),
                })
            })
        };
        let saving = async {
            let mut every = tokio::time::interval(self.progress_interval);
            let mut saved = String::new();
            loop {
                every.tick().await;
                let now = record.borrow().progress_json.clone();
                if now != saved {
                    if let Err(error) = self.db.save_progress(&job.id, &now).await {
                        tracing::warn!(job = %job.id, %error, "cannot save the job's progress");
                    }
                    saved = now;
                }
            }
        };
        let report = tokio::select! {
            trained = training => trained?,
            () = saving => unreachable!("the saving loop never ends"),
        };
        sink.stage("register");
        let artifacts = Arc::clone(&self.artifacts);
        let (id, version) = (job.id.clone(), env!("CARGO_PKG_VERSION"));
        let (sha256, lineage) = blocking("storing the model", move || {
            let sha256 = artifacts.put_model_folder(&model_dir)?;
            Ok((sha256, Lineage::of_model_folder(&model_dir, &id, version)?))
        })
        .await?;
        let lineage = Lineage { dataset_revision: format!("{}@{}", job.dataset, job.revision), ..lineage };
        let registered = self
            .db
            .register(NewModelVersion { name: job.model_name.clone(), artifact_sha256: sha256, lineage })
            .await?;
        let v = &report.validation;
        let validation = Validation { ape_px: v.ape, aae_deg: v.aae, sr_percent: v.sr };
        // Every epoch's loss, those before a resume included.
        let progress = JobProgress { epoch_losses: report.epoch_losses.clone(), ..sink.current() };
        Ok((format!("{}@{}", registered.version.name, registered.version.version), validation, progress))
    }
}

/// Training steps of both stages, for the ETA.
fn total_steps(cfg: &TrainConfig) -> u64 {
    let batch = cfg.batch_size.max(1) as u64;
    let supervised = cfg.train_samples / batch * cfg.epochs as u64;
    let finetune = if cfg.ssf { (cfg.finetune_samples / batch).max(1) * cfg.finetune_epochs as u64 } else { 0 };
    supervised + finetune
}
