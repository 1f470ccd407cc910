//! Jobs over real gRPC: a job trains the uploaded revision into the model
//! `pr3_train::train` makes from the same folder (same weights hash) and registers
//! it; a retried submit is the same job; a running job cancels; a data set that
//! lacks a part is refused with what it lacks.

mod common;

use common::{quick_options, spawn, toy, upload, watch, weights_sha256};
use pr3_proto::v1 as pb;
use pr3_store::{Database, ModelRegistry};
use tonic::Code;

fn submit(dataset: &str, key: &str, options: pb::TrainingOptions) -> pb::SubmitJobRequest {
    pb::SubmitJobRequest {
        dataset: dataset.into(),
        options: Some(options),
        idempotency_key: key.into(),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_trains_the_model_pr3_train_trains_and_registers_it_once_per_key() {
    let (_tmp, data) = toy();
    let state = tempfile::tempdir().unwrap();
    let server = spawn(training_service::Config::new(state.path())).await;
    let mut client = server.client().await;
    let revision = upload(&mut client, "toy", &data).await;
    assert!(revision.missing.is_empty(), "{:?}", revision.missing);
    assert_eq!((revision.revision, revision.unlabeled_images, revision.width), (5, 4, 192));

    let job = client.submit_job(submit("toy", "line-1-toy-0001", quick_options(3))).await.unwrap().into_inner();
    let retried = client.submit_job(submit("toy", "line-1-toy-0001", quick_options(3))).await.unwrap().into_inner();
    assert_eq!(retried.id, job.id, "a retry with the key is the same job");
    let other = client.submit_job(submit("toy", "line-1-toy-0001", quick_options(4))).await.unwrap_err();
    assert_eq!(other.code(), Code::AlreadyExists, "{other:?}");

    let updates = watch(&mut client, &job.id).await;
    let last = updates.last().unwrap();
    assert_eq!(last.state(), pb::JobState::Succeeded, "{last:?}");
    assert_eq!(last.model, "toy@1");
    assert!(updates.iter().any(|u| u.progress.as_ref().is_some_and(|p| p.stage == "train" && p.step == 2)));
    let validation = last.validation.unwrap();
    assert!(validation.ape_px.is_finite() && (0.0..=100.0).contains(&validation.sr_percent), "{validation:?}");
    let progress = last.progress.as_ref().unwrap();
    assert_eq!(progress.epoch_losses.len(), 1);

    // The same inputs, seed and machine through the library `pr3 train` calls.
    let dataset = pr3_synth::Dataset::load(&data).unwrap();
    let cfg = training_service::request::Options {
        seed: 3,
        epochs: 1,
        samples_per_epoch: 16,
        val_samples: 8,
        parallax_images: 4,
        no_ssf: true,
        no_heading: true,
        preset: "quick".into(),
        ..Default::default()
    }
    .train_config()
    .unwrap();
    let direct = state.path().join("direct");
    pr3_train::train(&dataset, &cfg, tch::Device::Cpu, &direct, pr3_train::silent()).unwrap();

    let db = Database::connect(&format!("sqlite:{}", state.path().join("registry.db").display())).await.unwrap();
    let registered = db.get("toy", 1).await.unwrap();
    assert_eq!(registered.artifact_sha256, weights_sha256(&direct), "the same weights as pr3 train");
    assert_eq!(registered.lineage.dataset_revision, "toy@5");
    assert_eq!(registered.lineage.source, job.id);
    let stored = state.path().join("artifacts/models").join(&registered.artifact_sha256);
    assert!(stored.join("config.json").is_file() && stored.join("template/image.png").is_file());
    assert_eq!(client.list_jobs(pb::ListJobsRequest::default()).await.unwrap().into_inner().jobs.len(), 1);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_job_cancels_and_registers_nothing() {
    let (_tmp, data) = toy();
    let state = tempfile::tempdir().unwrap();
    let server = spawn(training_service::Config::new(state.path())).await;
    let mut client = server.client().await;
    upload(&mut client, "toy", &data).await;
    let job = client.submit_job(submit("toy", "", common::long_options())).await.unwrap().into_inner();
    common::wait_for(&mut client, &job.id, |p| p.step >= 1).await;
    let cancelled = client.cancel_job(pb::CancelJobRequest { job_id: job.id.clone() }).await.unwrap().into_inner();
    assert_eq!(cancelled.state(), pb::JobState::Cancelled, "{cancelled:?}");
    assert!(cancelled.finished_at.is_some());
    let again = client.cancel_job(pb::CancelJobRequest { job_id: job.id.clone() }).await.unwrap_err();
    assert_eq!(again.code(), Code::FailedPrecondition, "{again:?}");
    let db = Database::connect(&format!("sqlite:{}", state.path().join("registry.db").display())).await.unwrap();
    assert!(db.list(None).await.unwrap().is_empty(), "a cancelled job registers nothing");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_incomplete_data_set_or_bad_options_are_refused_with_the_reason() {
    let state = tempfile::tempdir().unwrap();
    let server = spawn(training_service::Config::new(state.path())).await;
    let mut client = server.client().await;
    client.create_dataset(pb::CreateDatasetRequest { name: "mug".into() }).await.unwrap();
    let refused = client.submit_job(submit("mug", "", quick_options(1))).await.unwrap_err();
    assert_eq!(refused.code(), Code::FailedPrecondition);
    assert!(
        refused.message().contains("mug@1 cannot be trained on yet") && refused.message().contains("background"),
        "{}",
        refused.message()
    );
    let unknown = client.submit_job(submit("teapot", "", quick_options(1))).await.unwrap_err();
    assert_eq!(unknown.code(), Code::NotFound, "{unknown:?}");
    let missing = client.get_job(pb::GetJobRequest { job_id: "job-0123456789abcdef".into() }).await.unwrap_err();
    assert_eq!(missing.code(), Code::NotFound, "{missing:?}");
    let (_tmp, data) = toy();
    upload(&mut client, "toy", &data).await;
    let bad = pb::TrainingOptions { preset: "fast".into(), ..quick_options(1) };
    let refused = client.submit_job(submit("toy", "", bad)).await.unwrap_err();
    assert_eq!(refused.code(), Code::InvalidArgument);
    assert!(refused.message().starts_with("options.preset:"), "{}", refused.message());
    server.stop().await.unwrap();
}
