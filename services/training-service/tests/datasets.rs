//! Data sets over real gRPC: every change a new revision, one-click masks, and bad
//! input refused with the field named and nothing written.

mod common;

use common::{image, spawn, toy};
use pr3_proto::v1 as pb;
use tonic::Code;
use tonic_types::StatusExt;

fn field_of(status: &tonic::Status) -> String {
    let details = status.get_error_details();
    let violations = &details.bad_request().unwrap_or_else(|| panic!("no BadRequest in {status:?}")).field_violations;
    violations[0].field.clone()
}

fn annotation(dir: &std::path::Path, mask: bool) -> pb::SetAnnotationRequest {
    pb::SetAnnotationRequest {
        dataset: "toy".into(),
        image: image(&dir.join("annotated/image.png")),
        label: Some(pb::ImagePose { u: 96.0, v: 64.0, theta_deg: 30.0 }),
        keypoints: vec![],
        mask: if mask { image(&dir.join("annotated/mask.png")) } else { None },
        background: None,
    }
}

/// The bundled sample: a colour image with the object's shadow beside it.
fn duck() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mask_is_derived_from_the_background_and_each_change_is_a_revision() {
    let data = duck();
    let state = tempfile::tempdir().unwrap();
    let server = spawn(training_service::Config::new(state.path())).await;
    let mut client = server.client().await;
    let created = client.create_dataset(pb::CreateDatasetRequest { name: "duck".into() }).await.unwrap().into_inner();
    assert_eq!((created.revision, created.missing.len()), (1, 4), "{created:?}");
    let again = client.create_dataset(pb::CreateDatasetRequest { name: "duck".into() }).await.unwrap_err();
    assert_eq!(again.code(), Code::AlreadyExists);

    let label: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("annotated/label.json")).unwrap()).unwrap();
    let annotation = || pb::SetAnnotationRequest {
        dataset: "duck".into(),
        image: image(&data.join("annotated/image.png")),
        label: Some(pb::ImagePose {
            u: label["u"].as_f64().unwrap(),
            v: label["v"].as_f64().unwrap(),
            theta_deg: label["theta_deg"].as_f64().unwrap(),
        }),
        ..Default::default()
    };
    // No mask and no background yet: nothing to derive one from.
    let refused = client.set_annotation(annotation()).await.unwrap_err();
    assert_eq!((refused.code(), field_of(&refused)), (Code::InvalidArgument, "mask".into()), "{refused:?}");
    let background = pb::SetBackgroundRequest { dataset: "duck".into(), image: image(&data.join("background.png")) };
    assert_eq!(client.set_background(background).await.unwrap().into_inner().revision, 2);
    let annotated = client.set_annotation(annotation()).await.unwrap().into_inner();
    assert_eq!((annotated.revision, annotated.has_annotation, annotated.width, annotated.height), (3, true, 896, 600));
    assert!(annotated.change.contains("derived"), "{}", annotated.change);

    let stored = state.path().join("artifacts/datasets/duck/3");
    let derived = image::open(stored.join("annotated/mask.png")).unwrap().to_luma8();
    let drawn = image::open(data.join("annotated/mask.png")).unwrap().to_luma8();
    let (mut both, mut either) = (0, 0);
    for (a, b) in derived.pixels().zip(drawn.pixels()) {
        both += (a.0[0] >= 128 && b.0[0] >= 128) as u32;
        either += (a.0[0] >= 128 || b.0[0] >= 128) as u32;
    }
    assert!(both as f64 / either as f64 > 0.98, "derived mask IoU {both}/{either} with the drawn one");
    // Stored byte for byte, so that `pr3 train` on these files trains the same.
    assert_eq!(
        std::fs::read(stored.join("background.png")).unwrap(),
        std::fs::read(data.join("background.png")).unwrap()
    );
    // Revision 2 is untouched by revision 3.
    assert!(!state.path().join("artifacts/datasets/duck/2/annotated").exists());
    let first =
        client.get_dataset(pb::GetDatasetRequest { dataset: "duck".into(), revision: 1 }).await.unwrap().into_inner();
    assert!(!first.has_background);
    let listed = client.list_datasets(pb::ListDatasetsRequest {}).await.unwrap().into_inner().datasets;
    assert_eq!(listed.iter().map(|d| (d.dataset.as_str(), d.revision)).collect::<Vec<_>>(), [("duck", 3)]);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_names_the_field_and_writes_no_revision() {
    let (_tmp, data) = toy();
    let state = tempfile::tempdir().unwrap();
    let server = spawn(training_service::Config::new(state.path())).await;
    let mut client = server.client().await;
    let unknown = client.set_background(pb::SetBackgroundRequest {
        dataset: "nope".into(),
        image: image(&data.join("background.png")),
    });
    assert_eq!(unknown.await.unwrap_err().code(), Code::NotFound);
    let bad_name = client.create_dataset(pb::CreateDatasetRequest { name: "toy@2".into() }).await.unwrap_err();
    assert_eq!(field_of(&bad_name), "name");
    client.create_dataset(pb::CreateDatasetRequest { name: "toy".into() }).await.unwrap();

    let garbage = pb::SetBackgroundRequest {
        dataset: "toy".into(),
        image: Some(pb::Image { data: b"not an image".to_vec(), ..Default::default() }),
    };
    let refused = client.set_background(garbage).await.unwrap_err();
    assert_eq!((refused.code(), field_of(&refused)), (Code::InvalidArgument, "image.data".into()));
    let mut outside = annotation(&data, true);
    outside.label = Some(pb::ImagePose { u: 500.0, v: 64.0, theta_deg: 0.0 });
    let refused = client.set_annotation(outside).await.unwrap_err();
    assert_eq!(field_of(&refused), "label.u", "{refused:?}");
    assert!(refused.message().contains("outside the 192x128 image"), "{}", refused.message());
    let facts = training_service::convert::json_to_struct(&serde_json::json!({"symmetry_order": 0}));
    let refused = client.set_facts(pb::SetFactsRequest { dataset: "toy".into(), facts }).await.unwrap_err();
    assert_eq!(field_of(&refused), "facts");
    assert!(refused.message().contains("symmetry_order must be at least 1"), "{}", refused.message());

    client.set_annotation(annotation(&data, true)).await.unwrap();
    let small = {
        let mut png = Vec::new();
        image::DynamicImage::new_rgb8(64, 48)
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        png
    };
    let refused = client
        .set_background(pb::SetBackgroundRequest {
            dataset: "toy".into(),
            image: Some(pb::Image { data: small.clone(), ..Default::default() }),
        })
        .await
        .unwrap_err();
    assert!(refused.message().contains("is 64x48 but the annotated image is 192x128"), "{}", refused.message());
    let messages = vec![
        pb::AddUnlabeledImageRequest {
            dataset: "toy".into(),
            file_name: "a.png".into(),
            image: image(&data.join("unlabeled/000000.png")),
        },
        pb::AddUnlabeledImageRequest {
            dataset: String::new(),
            file_name: "b.png".into(),
            image: Some(pb::Image { data: small, ..Default::default() }),
        },
    ];
    let refused = client.add_unlabeled_images(tokio_stream::iter(messages)).await.unwrap_err();
    assert!(refused.message().contains("b.png") && refused.message().contains("64x48"), "{}", refused.message());
    let bad_name = vec![pb::AddUnlabeledImageRequest {
        dataset: "toy".into(),
        file_name: "../x.png".into(),
        image: image(&data.join("unlabeled/000000.png")),
    }];
    assert_eq!(field_of(&client.add_unlabeled_images(tokio_stream::iter(bad_name)).await.unwrap_err()), "file_name");

    let latest =
        client.get_dataset(pb::GetDatasetRequest { dataset: "toy".into(), revision: 0 }).await.unwrap().into_inner();
    assert_eq!((latest.revision, latest.unlabeled_images), (2, 0), "no refused change made a revision");
    let folders: Vec<_> = std::fs::read_dir(state.path().join("artifacts/datasets/toy"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(folders.len(), 2, "no staging folder is left behind: {folders:?}");
    server.stop().await.unwrap();
}
