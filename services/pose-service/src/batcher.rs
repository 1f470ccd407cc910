//! One model's inference thread with dynamic batching.
//!
//! The thread owns the [`Network`] (libtorch tensors are `Send`, not `Sync`: one
//! owner, no lock). Requests wait in a bounded queue; the thread takes the first,
//! then whatever else arrives within `max_delay`, up to `max_batch`, and runs them
//! as one batch. A full queue refuses at once (the caller gets RESOURCE_EXHAUSTED
//! and may go to another replica); a request whose deadline passed while it waited,
//! or whose caller has gone, is dropped without running.

use crate::error::PoseError;
use crossbeam_channel::{RecvTimeoutError, TrySendError};
use pr3_grpc::Deadline;
use pr3_net::Network;
use pr3_types::{GrayFrame, ImagePose};
use std::panic::AssertUnwindSafe;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// How a model's requests are batched.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchConfig {
    /// Most requests in one network run (1: no batching).
    pub max_batch: usize,
    /// How long to wait for more after the first request of a batch.
    pub max_delay: Duration,
    /// Requests that may wait; one more is refused.
    pub queue_capacity: usize,
}

impl Default for BatchConfig {
    fn default() -> Self {
        Self { max_batch: 8, max_delay: Duration::ZERO, queue_capacity: 64 }
    }
}

/// What the network said about one request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetworkAnswer {
    /// The network's pose, in network-input pixels.
    pub pose: ImagePose,
    /// How many requests ran in the same batch.
    pub batch_size: usize,
}

struct Job {
    frame: GrayFrame,
    /// The image at the heading stage's source size, where the stage is to look
    /// again at the network's pose.
    heading: Option<GrayFrame>,
    deadline: Option<Deadline>,
    reply: oneshot::Sender<Result<NetworkAnswer, PoseError>>,
}

/// The handle to one model's inference thread; the thread ends when the last
/// handle is dropped (after the batch it is running).
pub struct Batcher {
    model: String,
    queue: crossbeam_channel::Sender<Job>,
    config: BatchConfig,
}

impl Batcher {
    /// Starts the inference thread for `network`, named after `model` (a model
    /// reference, for errors and the thread's name).
    pub fn start(model: String, network: Network, config: BatchConfig) -> Result<Self, PoseError> {
        let (queue, jobs) = crossbeam_channel::bounded(config.queue_capacity);
        let thread_model = model.clone();
        std::thread::Builder::new()
            .name(format!("pr3-infer-{model}"))
            .spawn(move || run(&thread_model, network, jobs, config))
            .map_err(|source| PoseError::Thread { model: model.clone(), source })?;
        Ok(Self { model, queue, config })
    }

    /// The batching settings.
    pub fn config(&self) -> BatchConfig {
        self.config
    }

    /// Queues `frame` for the network and waits for its pose; with `heading`
    /// (the image at the heading stage's source size) the stage's look at it.
    pub async fn infer(
        &self,
        frame: GrayFrame,
        heading: Option<GrayFrame>,
        deadline: Option<Deadline>,
    ) -> Result<NetworkAnswer, PoseError> {
        let (reply, answer) = oneshot::channel();
        match self.queue.try_send(Job { frame, heading, deadline, reply }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                return Err(PoseError::QueueFull { model: self.model.clone(), capacity: self.config.queue_capacity })
            }
            Err(TrySendError::Disconnected(_)) => {
                return Err(PoseError::InferenceStopped { model: self.model.clone() })
            }
        }
        answer.await.map_err(|_| PoseError::InferenceStopped { model: self.model.clone() })?
    }
}

fn run(model: &str, network: Network, jobs: crossbeam_channel::Receiver<Job>, config: BatchConfig) {
    while let Ok(first) = jobs.recv() {
        let mut batch = vec![first];
        let until = Instant::now() + config.max_delay;
        while batch.len() < config.max_batch {
            // Whatever is queued already joins at once; then wait until `until`.
            match jobs.try_recv() {
                Ok(job) => batch.push(job),
                Err(_) if config.max_delay.is_zero() => break,
                Err(_) => match jobs.recv_deadline(until) {
                    Ok(job) => batch.push(job),
                    Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => break,
                },
            }
        }
        let live: Vec<Job> = batch
            .into_iter()
            .filter_map(|job| {
                if job.reply.is_closed() {
                    return None; // the caller has gone (cancelled, or its deadline fired)
                }
                if job.deadline.is_some_and(|d| d.passed()) {
                    let _ = job.reply.send(Err(PoseError::DeadlineInQueue { model: model.to_owned() }));
                    return None;
                }
                Some(job)
            })
            .collect();
        if live.is_empty() {
            continue;
        }
        let frames: Vec<&GrayFrame> = live.iter().map(|job| &job.frame).collect();
        // A libtorch failure panics inside tch; it must fail this batch, not the
        // thread that every later request of this model depends on.
        let run = || {
            let poses = network.poses(&frames)?;
            // The heading stage looks at one window per image (batch 1): it is a
            // small share of a network pass.
            live.iter()
                .zip(poses)
                .map(|(job, pose)| match &job.heading {
                    Some(source) => network.heading_refined(source, &pose),
                    None => Ok(pose),
                })
                .collect::<Result<Vec<_>, _>>()
        };
        let poses = match std::panic::catch_unwind(AssertUnwindSafe(run)) {
            Ok(result) => result.map_err(|error| error.to_string()),
            Err(panic) => Err(panic_message(&panic)),
        };
        let batch_size = live.len();
        match poses {
            Ok(poses) => {
                for (job, pose) in live.into_iter().zip(poses) {
                    let _ = job.reply.send(Ok(NetworkAnswer { pose, batch_size }));
                }
            }
            Err(message) => {
                tracing::error!(model, batch_size, error = %message, "the network failed on a batch");
                for job in live {
                    let _ =
                        job.reply.send(Err(PoseError::Inference { model: model.to_owned(), message: message.clone() }));
                }
            }
        }
    }
}

fn panic_message(panic: &Box<dyn std::any::Any + Send>) -> String {
    let text = panic.downcast_ref::<String>().cloned().or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).into()));
    format!("libtorch panicked: {}", text.unwrap_or_else(|| "(no message)".into()))
}
