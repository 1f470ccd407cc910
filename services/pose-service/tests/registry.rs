//! The model registry over gRPC, and serving that follows it: `--model` folders
//! registered once, versions by number and alias, an alias moved while requests
//! run (none fails), a version that does not load leaving the old one serving.

mod common;

use common::{read, spawn, toy, toy_config, train_toy, wait_until_serving};
use pr3_proto::v1::model_registry_client::ModelRegistryClient;
use pr3_proto::v1::pose_service_client::PoseServiceClient;
use pr3_proto::v1::{
    DeleteModelRequest, EstimatePoseRequest, GetAliasRequest, GetModelRequest, Image, ListModelsRequest,
    RegisterModelRequest, SetAliasRequest,
};
use pr3_store::{ArtifactStore, Database, LocalArtifacts, ModelRegistry, NewModelVersion};
use tonic::Code;

fn request(model: &str, data: Vec<u8>) -> EstimatePoseRequest {
    EstimatePoseRequest { model: model.into(), image: Some(Image { data, ..Default::default() }), window: None }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn versions_and_aliases_are_served_and_an_alias_moves_without_failing_a_request() {
    let toy = toy(1);
    let state = toy.dir.path().join("state");
    let second = toy.dir.path().join("model-seed-2");
    train_toy(&toy.data, 2, &second);
    let server = spawn(toy_config(&toy)).await;
    wait_until_serving(&server.url()).await;
    let mut registry = ModelRegistryClient::connect(server.url()).await.unwrap();
    let mut poses = PoseServiceClient::connect(server.url()).await.unwrap();
    let image = read(&toy.test_images()[0]);

    let listed = registry.list_models(ListModelsRequest::default()).await.unwrap().into_inner().models;
    assert_eq!(listed.len(), 1, "--model registered itself");
    let first = &listed[0];
    assert_eq!((first.name.as_str(), first.version, first.served), ("toy", 1, true));
    let lineage = first.lineage.as_ref().unwrap();
    assert!(lineage.config_json.contains("\"format\"") && lineage.source.ends_with("model"), "{lineage:?}");

    let register =
        |folder: &std::path::Path| RegisterModelRequest { name: "toy".into(), folder: folder.display().to_string() };
    let registered = registry.register_model(register(&second)).await.unwrap().into_inner();
    assert!(registered.created);
    assert_eq!(registered.model.as_ref().unwrap().version, 2);
    assert!(
        !registry.register_model(register(&second)).await.unwrap().into_inner().created,
        "same weights, same version"
    );

    let answered_by = |answer: pr3_proto::v1::EstimatePoseResponse| answer.model.unwrap().version;
    assert_eq!(
        answered_by(poses.estimate_pose(request("toy", image.clone())).await.unwrap().into_inner()),
        1,
        "pinned by --model"
    );
    assert_eq!(answered_by(poses.estimate_pose(request("toy@2", image.clone())).await.unwrap().into_inner()), 2);

    registry.set_alias(SetAliasRequest { name: "toy".into(), alias: "production".into(), version: 1 }).await.unwrap();
    // Requests run while the alias moves to version 2: none fails.
    let url = server.url();
    let flood_image = image.clone();
    let flood = tokio::spawn(async move {
        let mut client = PoseServiceClient::connect(url).await.unwrap();
        let mut versions = Vec::new();
        for _ in 0..40 {
            let answer =
                client.estimate_pose(request("toy@production", flood_image.clone())).await.expect("no request fails");
            versions.push(answered_by(answer.into_inner()));
        }
        versions
    });
    tokio::time::sleep(std::time::Duration::from_millis(30)).await;
    registry.set_alias(SetAliasRequest { name: "toy".into(), alias: "production".into(), version: 2 }).await.unwrap();
    let versions = flood.await.unwrap();
    assert!(versions.windows(2).all(|w| w[0] <= w[1]), "one switch, never back: {versions:?}");
    assert_eq!(
        answered_by(poses.estimate_pose(request("toy@production", image.clone())).await.unwrap().into_inner()),
        2
    );

    // A registered version whose artifact does not load: the alias stays, serving goes on.
    let broken = toy.dir.path().join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::copy(toy.model.join("config.json"), broken.join("config.json")).unwrap();
    std::fs::write(broken.join("model.safetensors"), b"not weights").unwrap();
    let artifacts = LocalArtifacts::open(&state.join("artifacts")).unwrap();
    let sha = artifacts.put_model_folder(&broken).unwrap();
    let db = Database::connect(&format!("sqlite:{}", state.join("registry.db").display())).await.unwrap();
    let lineage = pr3_store::Lineage { object: "toy".into(), ..Default::default() };
    let third = db.register(NewModelVersion { name: "toy".into(), artifact_sha256: sha, lineage }).await.unwrap();
    assert_eq!(third.version.version, 3);
    let status = registry
        .set_alias(SetAliasRequest { name: "toy".into(), alias: "production".into(), version: 3 })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    assert!(
        status.message().contains("still points at version 2") && status.message().contains("does not load"),
        "{}",
        status.message()
    );
    let alias = registry.get_alias(GetAliasRequest { name: "toy".into(), alias: "production".into() }).await.unwrap();
    assert_eq!(alias.into_inner().alias.unwrap().version, 2);
    assert_eq!(
        answered_by(poses.estimate_pose(request("toy@production", image.clone())).await.unwrap().into_inner()),
        2
    );

    // A folder that does not load is refused with the field, and nothing registered.
    let status = registry.register_model(register(&broken)).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert!(status.message().starts_with("folder: "), "{}", status.message());
    assert_eq!(registry.list_models(ListModelsRequest::default()).await.unwrap().into_inner().models.len(), 3);

    let status = registry.delete_model(DeleteModelRequest { name: "toy".into(), version: 2 }).await.unwrap_err();
    assert_eq!(status.code(), Code::FailedPrecondition, "the alias pins it: {status:?}");
    registry.delete_model(DeleteModelRequest { name: "toy".into(), version: 3 }).await.unwrap();
    let status = registry.get_model(GetModelRequest { model: "toy@3".into() }).await.unwrap_err();
    assert_eq!(status.code(), Code::NotFound);
    let by_alias = registry.get_model(GetModelRequest { model: "toy@production".into() }).await.unwrap().into_inner();
    assert_eq!(by_alias.model.unwrap().version, 2);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_server_serves_what_the_registry_holds() {
    let toy = toy(1);
    let second = toy.dir.path().join("model-seed-2");
    train_toy(&toy.data, 2, &second);
    let server = spawn(toy_config(&toy)).await;
    wait_until_serving(&server.url()).await;
    let mut registry = ModelRegistryClient::connect(server.url()).await.unwrap();
    registry
        .register_model(RegisterModelRequest { name: "toy".into(), folder: second.display().to_string() })
        .await
        .unwrap();
    registry.set_alias(SetAliasRequest { name: "toy".into(), alias: "line-3".into(), version: 1 }).await.unwrap();
    server.stop().await.unwrap();

    // Started again with no --model: the registry's newest version and the alias.
    let config = pose_service::Config::new(Vec::new(), &toy.dir.path().join("state"));
    let server = spawn(config).await;
    wait_until_serving(&server.url()).await;
    let mut poses = PoseServiceClient::connect(server.url()).await.unwrap();
    let image = read(&toy.test_images()[0]);
    let newest = poses.estimate_pose(request("toy", image.clone())).await.unwrap().into_inner();
    assert_eq!(newest.model.unwrap().version, 2);
    let aliased = poses.estimate_pose(request("toy@line-3", image)).await.unwrap().into_inner();
    assert_eq!(aliased.model.unwrap().version, 1);
    server.stop().await.unwrap();
}
