//! The real `training-service` binary: driven by the real grpcurl 1.8.6 through
//! server reflection (list, describe, SubmitJob twice with one idempotency key,
//! WatchJob to the end), giving the weights the real `pr3 train` gives; then
//! killed mid-job (SIGKILL), restarted on the same state, the job found
//! INTERRUPTED, resumed, and trained to a registered model.

mod common;

use common::{quick_options, toy, upload, wait_for};
use pr3_proto::v1 as pb;
use pr3_proto::v1::training_service_client::TrainingServiceClient;
use pr3_testkit::process::{grpcurl, ServiceProcess};
use std::path::Path;
use std::process::Command;

fn start(state: &Path) -> ServiceProcess {
    let binary = Path::new(env!("CARGO_BIN_EXE_training-service"));
    ServiceProcess::start(binary, "training-service", &["--progress-interval", "200ms"], state)
}

async fn connect(service: &ServiceProcess) -> TrainingServiceClient<tonic::transport::Channel> {
    common::wait_until_serving(&service.url()).await;
    TrainingServiceClient::connect(service.url()).await.unwrap()
}

/// grpcurl prints a server stream as JSON objects one after another.
fn json_stream(text: &str) -> Vec<serde_json::Value> {
    serde_json::Deserializer::from_str(text).into_iter().map(|v| v.unwrap()).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpcurl_trains_what_pr3_train_trains_and_a_killed_job_resumes_after_a_restart() {
    let (tmp, data) = toy();
    let state = tmp.path().join("state");
    let service = start(&state);
    let addr = service.addr.clone();
    let mut client = connect(&service).await;

    let (ok, out, err) = grpcurl(&["-plaintext", &addr, "list"], None);
    assert!(ok, "{err}");
    for name in ["pr3.v1.TrainingService", "grpc.health.v1.Health", "grpc.reflection.v1alpha.ServerReflection"] {
        assert!(out.lines().any(|l| l == name), "{name} in {out}");
    }
    assert!(!out.contains("PoseService"), "only the services it serves: {out}");
    let (ok, out, _) = grpcurl(&["-plaintext", &addr, "describe", "pr3.v1.TrainingService"], None);
    assert!(ok && out.contains("rpc WatchJob ( .pr3.v1.WatchJobRequest ) returns ( stream .pr3.v1.Job )"), "{out}");

    upload(&mut client, "toy", &data).await;
    let submit = serde_json::json!({
        "dataset": "toy",
        "options": {"preset": "quick", "seed": 3, "epochs": 1, "samplesPerEpoch": 16, "noSsf": true, "headingSteps": 40},
        "idempotencyKey": "mes-order-4711",
    })
    .to_string();
    let mut ids = Vec::new();
    for _ in 0..2 {
        let (ok, out, err) =
            grpcurl(&["-plaintext", "-d", "@", &addr, "pr3.v1.TrainingService/SubmitJob"], Some(&submit));
        assert!(ok, "{err}");
        let job: serde_json::Value = serde_json::from_str(&out).unwrap();
        ids.push(job["id"].as_str().unwrap().to_owned());
    }
    assert_eq!(ids[0], ids[1], "the retried submit is the same job");
    let watch = serde_json::json!({ "jobId": ids[0] }).to_string();
    let (ok, out, err) = grpcurl(&["-plaintext", "-d", "@", &addr, "pr3.v1.TrainingService/WatchJob"], Some(&watch));
    assert!(ok, "{err}");
    let updates = json_stream(&out);
    let last = updates.last().unwrap();
    assert_eq!(last["state"], "JOB_STATE_SUCCEEDED", "{last}");
    assert_eq!(last["model"], "toy@1");
    for stage in ["train", "label", "heading"] {
        assert!(updates.iter().any(|u| u["progress"]["stage"] == stage), "no {stage} stage in {out}");
    }

    // The real `pr3 train` on the same folder, seed and options.
    let direct = tmp.path().join("direct");
    let trained = Command::new(pr3_testkit::process::pr3_binary(Path::new(env!("CARGO_BIN_EXE_training-service"))))
        .args(["train", "--dataset", data.to_str().unwrap(), "--out", direct.to_str().unwrap()])
        .args(["--seed", "3", "--epochs", "1", "--samples", "16", "--no-ssf", "--heading-steps", "40"])
        .output()
        .unwrap();
    assert!(trained.status.success(), "{}", String::from_utf8_lossy(&trained.stderr));
    let db = pr3_store::Database::connect(&format!("sqlite:{}", state.join("registry.db").display())).await.unwrap();
    let registered = pr3_store::ModelRegistry::get(&db, "toy", 1).await.unwrap();
    assert_eq!(registered.artifact_sha256, common::weights_sha256(&direct), "the weights `pr3 train` writes");

    // Killed in its second epoch, restarted on the same state.
    let options = pb::TrainingOptions { epochs: 3, samples_per_epoch: 160, ..quick_options(5) };
    let request = pb::SubmitJobRequest { dataset: "toy".into(), options: Some(options), ..Default::default() };
    let job = client.submit_job(request).await.unwrap().into_inner();
    wait_for(&mut client, &job.id, |p| p.epoch == 2 && p.step >= 2).await;
    drop(client);
    drop(service); // SIGKILL: no drain, no chance to write anything
    let service = start(&state);
    let mut client = connect(&service).await;
    let found = client.get_job(pb::GetJobRequest { job_id: job.id.clone() }).await.unwrap().into_inner();
    assert_eq!(found.state(), pb::JobState::Interrupted, "{found:?}");
    assert!(found.error.contains("ResumeJob"), "{}", found.error);
    assert!(found.progress.as_ref().is_some_and(|p| p.epoch == 2), "the last saved progress survives: {found:?}");
    let resumed = client.resume_job(pb::ResumeJobRequest { job_id: job.id.clone() }).await.unwrap().into_inner();
    assert_eq!(resumed.state(), pb::JobState::Queued);
    let updates = common::watch(&mut client, &job.id).await;
    let last = updates.last().unwrap();
    assert_eq!((last.state(), last.model.as_str(), last.attempts), (pb::JobState::Succeeded, "toy@2", 2), "{last:?}");
    // It went on from its checkpoint after epoch 1: epoch 1 was not trained again.
    let epochs: Vec<u32> = updates
        .iter()
        .filter_map(|u| u.progress.as_ref())
        .filter(|p| p.stage == "train" && p.step > 0)
        .map(|p| p.epoch)
        .collect();
    assert!(epochs.first().is_some_and(|&e| e >= 2), "first epoch trained after the restart: {epochs:?}");
    assert_eq!(last.progress.as_ref().unwrap().epoch_losses.len(), 3, "{last:?}");
    assert!(!state.join("jobs").join(&job.id).exists(), "an ended job's folder is removed");
}
