//! The teach store through its gRPC API, in process, with a tonic client: a recipe
//! taught in revisions, stale updates refused with ABORTED, bad fields named in
//! the status details, images by content, rollback, and a restart on Postgres that
//! loses nothing.

use pr3_proto::v1 as pb;
use pr3_proto::v1::teach_store_client::TeachStoreClient;
use pr3_store::testing::TestDatabase;
use std::time::Duration;
use tonic::transport::Channel;
use tonic::Code;
use tonic_types::StatusExt;

struct Running {
    url: String,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), teach_store::TeachError>>,
}

impl Running {
    async fn client(&self) -> TeachStoreClient<Channel> {
        TeachStoreClient::connect(self.url.clone()).await.unwrap()
    }

    async fn stop(self) {
        let _ = self.stop.send(());
        tokio::time::timeout(Duration::from_secs(30), self.task).await.expect("drains").unwrap().unwrap();
    }
}

async fn spawn(database: &str, artifacts: &std::path::Path) -> Running {
    let mut config = teach_store::Config::new(artifacts);
    config.database = database.into();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(teach_store::serve(config, listener, async {
        let _ = stopped.await;
    }));
    Running { url, stop, task }
}

async fn connect(running: &Running) -> TeachStoreClient<Channel> {
    for _ in 0..200 {
        if let Ok(client) = TeachStoreClient::connect(running.url.clone()).await {
            return client;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    running.client().await
}

fn png(width: u32, height: u32, shade: u8) -> Vec<u8> {
    let image = image::RgbImage::from_pixel(width, height, image::Rgb([shade, 90, 30]));
    let mut bytes = Vec::new();
    image.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).unwrap();
    bytes
}

fn pose(x: f64, y: f64, z: f64) -> Option<pb::Pose> {
    Some(pb::Pose { x, y, z, rx: std::f64::consts::PI, ry: 0.0, rz: 0.0 })
}

fn viewpoint(name: &str, x: f64) -> pb::Viewpoint {
    pb::Viewpoint {
        name: name.into(),
        tcp_pose: pose(x, -0.2, 0.35),
        joints: vec![0.1, -1.4, 1.3, -1.4, -1.57, x],
        speed: None,
        image_sha256: String::new(),
    }
}

/// What BeginTeach and Calibrate would have written, before the reference.
fn calibrated() -> pb::Recipe {
    pb::Recipe {
        object: "duck".into(),
        model: "duck@production".into(),
        min_score: 0.6,
        window: Some(pb::PlatformWindow { max_offset_m: 0.05, max_angle_deg: 180.0 }),
        calibration: Some(pb::CameraCalibration {
            k: vec![4444.4, 0.0, 0.0, -4444.4],
            u0: 448.0,
            v0: 300.0,
            rms_residual_px: 0.02,
            samples: 6,
            method: "arm moves around P0".into(),
            ..Default::default()
        }),
        measurement: Some(viewpoint("P0", 0.4)),
        ..Default::default()
    }
}

fn mask(paths: &[&str]) -> Option<prost_types::FieldMask> {
    Some(prost_types::FieldMask { paths: paths.iter().map(|p| p.to_string()).collect() })
}

fn update(expected: u32, recipe: pb::Recipe, paths: &[&str], change: &str) -> pb::UpdateRecipeRequest {
    pb::UpdateRecipeRequest {
        name: "duck".into(),
        expected_revision: expected,
        recipe: Some(recipe),
        update_mask: mask(paths),
        change: change.into(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recipe_is_taught_in_revisions_and_a_stale_update_is_aborted() {
    let database = TestDatabase::sqlite();
    let state = tempfile::tempdir().unwrap();
    let running = spawn(&database.url, state.path()).await;
    let mut client = connect(&running).await;

    let created = client
        .create_recipe(pb::CreateRecipeRequest {
            name: "duck".into(),
            recipe: Some(pb::Recipe { object: "duck".into(), ..Default::default() }),
            change: String::new(),
        })
        .await
        .unwrap()
        .into_inner()
        .revision
        .unwrap();
    assert_eq!((created.revision, created.missing.len()), (1, 6), "{:?}", created.missing);

    let paths = ["model", "min_score", "window", "calibration", "measurement"];
    let second = client.update_recipe(update(1, calibrated(), &paths, "calibrated")).await.unwrap().into_inner();
    let second = second.revision.unwrap();
    assert_eq!(second.revision, 2);
    assert_eq!(second.missing, ["the reference pose (BeginTeach)", "at least one taught viewpoint (RecordViewpoint)"]);

    // The reference names an image that was never stored: refused, nothing written.
    let teach_image = png(64, 48, 200);
    let sha = format!("{:x}", <sha2::Sha256 as sha2::Digest>::digest(&teach_image));
    let reference = pb::ReferencePose {
        u: 400.25,
        v: 280.5,
        theta_deg: 30.0,
        score: 0.9,
        image_sha256: sha.clone(),
        model_id: "sha256:00 duck@1".into(),
        measured_at: None,
    };
    let with_reference = pb::Recipe { reference: Some(reference), ..Default::default() };
    let refused = client.update_recipe(update(2, with_reference.clone(), &["reference"], "")).await.unwrap_err();
    assert_eq!(refused.code(), Code::FailedPrecondition, "{refused:?}");
    assert!(refused.message().contains("recipe.reference.image_sha256") && refused.message().contains("PutImage"));
    let details = refused.get_error_details();
    let violation = &details.precondition_failure().unwrap().violations[0];
    assert_eq!((violation.r#type.as_str(), violation.subject.as_str()), ("IMAGE_NOT_STORED", sha.as_str()));

    let stored = client
        .put_image(pb::PutImageRequest { image: Some(pb::Image { data: teach_image.clone(), ..Default::default() }) })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((stored.sha256.as_str(), stored.width, stored.height), (sha.as_str(), 64, 48));
    let third = client.update_recipe(update(2, with_reference, &["reference"], "reference pose")).await.unwrap();
    let third = third.into_inner().revision.unwrap();
    assert_eq!(third.revision, 3);
    assert_eq!(third.recipe.as_ref().unwrap().calibration, second.recipe.as_ref().unwrap().calibration, "kept");

    // Two teachers both working from revision 3: the second one is told to re-read.
    let views = pb::Recipe { viewpoints: vec![viewpoint("left", 0.3), viewpoint("right", 0.5)], ..Default::default() };
    let fourth = client.update_recipe(update(3, views.clone(), &["viewpoints"], "two viewpoints")).await.unwrap();
    assert_eq!(fourth.into_inner().revision.unwrap().missing, Vec::<String>::new());
    let stale = client.update_recipe(update(3, views, &["viewpoints"], "")).await.unwrap_err();
    assert_eq!(stale.code(), Code::Aborted, "{stale:?}");
    assert!(stale.message().contains("at revision 4"), "{}", stale.message());

    // A bad field is named by its path in the request, in the message and the details.
    let twins = pb::Recipe { viewpoints: vec![viewpoint("left", 0.3), viewpoint("left", 0.5)], ..Default::default() };
    let bad = client.update_recipe(update(4, twins, &["viewpoints"], "")).await.unwrap_err();
    assert_eq!(bad.code(), Code::InvalidArgument);
    let details = bad.get_error_details();
    let field = &details.bad_request().unwrap().field_violations[0];
    assert_eq!(field.field, "recipe.viewpoints[1].name", "{bad:?}");
    let mut short = viewpoint("left", 0.3);
    short.joints.truncate(5);
    let short = pb::Recipe { viewpoints: vec![short], ..Default::default() };
    let bad = client.update_recipe(update(4, short, &["viewpoints"], "")).await.unwrap_err();
    assert!(bad.message().starts_with("recipe.viewpoints[0].joints: 6 joint angles"), "{}", bad.message());
    let bad = client.update_recipe(update(4, calibrated(), &["minScore"], "")).await.unwrap_err();
    assert!(bad.message().starts_with("update_mask.paths[0]"), "{}", bad.message());
    let bad = client.update_recipe(update(0, calibrated(), &[], "")).await.unwrap_err();
    assert!(bad.message().starts_with("expected_revision: is 0"), "{}", bad.message());

    // History, an old revision, a rollback.
    let history = client
        .list_recipe_revisions(pb::ListRecipeRevisionsRequest { name: "duck".into() })
        .await
        .unwrap()
        .into_inner()
        .revisions;
    let changes: Vec<&str> = history.iter().map(|r| r.change.as_str()).collect();
    assert_eq!(changes, ["created", "calibrated", "reference pose", "two viewpoints"]);
    let old = client.get_recipe(pb::GetRecipeRequest { name: "duck".into(), revision: 2 }).await.unwrap();
    assert_eq!(old.into_inner().revision.unwrap(), second);
    let rolled = client
        .rollback_recipe(pb::RollbackRecipeRequest { name: "duck".into(), to_revision: 3, expected_revision: 4 })
        .await
        .unwrap()
        .into_inner()
        .revision
        .unwrap();
    assert_eq!((rolled.revision, rolled.change.as_str()), (5, "rolled back to revision 3"));
    assert_eq!(rolled.recipe, third.recipe);
    let latest = client.get_recipe(pb::GetRecipeRequest { name: "duck".into(), revision: 0 }).await.unwrap();
    assert_eq!(latest.into_inner().revision.unwrap().revision, 5);
    let missing = client.get_recipe(pb::GetRecipeRequest { name: "mug".into(), revision: 0 }).await.unwrap_err();
    assert_eq!(missing.code(), Code::NotFound);

    // Images come back byte for byte; what is not an image is refused.
    let image =
        client.get_image(pb::GetImageRequest { sha256: sha.clone() }).await.unwrap().into_inner().image.unwrap();
    assert_eq!((image.data, image.encoding, image.width), (teach_image, pb::ImageEncoding::Png as i32, 64));
    let garbage = pb::Image { data: b"GIF89a not ours".to_vec(), ..Default::default() };
    let bad = client.put_image(pb::PutImageRequest { image: Some(garbage) }).await.unwrap_err();
    assert_eq!(bad.message(), "image.data: is not a PNG or JPEG image");
    let bad = client.get_image(pb::GetImageRequest { sha256: "0".repeat(64) }).await.unwrap_err();
    assert_eq!(bad.code(), Code::NotFound);
    running.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_on_postgres_loses_nothing_and_a_duplicate_name_is_refused() {
    let database = TestDatabase::postgres().await;
    let state = tempfile::tempdir().unwrap();
    let running = spawn(&database.url, state.path()).await;
    let mut client = connect(&running).await;
    let create = pb::CreateRecipeRequest { name: "duck".into(), recipe: Some(calibrated()), change: "taught".into() };
    client.create_recipe(create.clone()).await.unwrap();
    let views = pb::Recipe { viewpoints: vec![viewpoint("top", 0.4)], ..Default::default() };
    client.update_recipe(update(1, views, &["viewpoints"], "one viewpoint")).await.unwrap();
    let before = client.list_recipe_revisions(pb::ListRecipeRevisionsRequest { name: "duck".into() }).await.unwrap();
    let duplicate = client.create_recipe(create).await.unwrap_err();
    assert_eq!(duplicate.code(), Code::AlreadyExists, "{duplicate:?}");
    running.stop().await;

    let running = spawn(&database.url, state.path()).await;
    let mut client = connect(&running).await;
    let after = client.list_recipe_revisions(pb::ListRecipeRevisionsRequest { name: "duck".into() }).await.unwrap();
    assert_eq!(after.into_inner(), before.into_inner());
    let listed = client.list_recipes(pb::ListRecipesRequest {}).await.unwrap().into_inner().recipes;
    assert_eq!(listed.iter().map(|r| (r.name.as_str(), r.revision)).collect::<Vec<_>>(), [("duck", 2)]);
    running.stop().await;
}
