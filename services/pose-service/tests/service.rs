//! The pose service in-process over real gRPC: answers as `pr3 predict` does, with
//! outcomes that agree with the doubt; every bad input a clear status with the
//! field named; deadlines; health.

mod common;

use common::{read, spawn, toy, toy_config, wait_until_serving};
use pr3_proto::v1::pose_service_client::PoseServiceClient;
use pr3_proto::v1::{EstimatePoseRequest, Image, ImageEncoding, ListServedModelsRequest, Outcome, PlacementWindow};
use std::time::Duration;
use tonic::Code;
use tonic_types::StatusExt;

fn request(model: &str, data: Vec<u8>) -> EstimatePoseRequest {
    EstimatePoseRequest { model: model.into(), image: Some(Image { data, ..Default::default() }), window: None }
}

fn field_of(status: &tonic::Status) -> String {
    let details = status.get_error_details();
    let violations = &details.bad_request().unwrap_or_else(|| panic!("no BadRequest in {status:?}")).field_violations;
    violations[0].field.clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poses_equal_the_estimators_and_outcomes_agree_with_the_doubt() {
    let toy = toy(3);
    let server = spawn(toy_config(&toy)).await;
    wait_until_serving(&server.url()).await;
    let mut client = PoseServiceClient::connect(server.url()).await.unwrap();
    let estimator = pr3_net::Estimator::load(&toy.model, tch::Device::Cpu).unwrap();

    for path in toy.test_images() {
        let expected = estimator.estimate_one(&image::open(&path).unwrap()).unwrap();
        let answer = client.estimate_pose(request("toy", read(&path))).await.unwrap().into_inner();
        let pose = answer.pose.unwrap();
        // What `pr3 predict` prints, to its 4 decimals.
        let printed = |x: f64| format!("{x:.4}");
        assert_eq!(
            (printed(pose.u), printed(pose.v), printed(pose.theta_deg)),
            (printed(expected.pose.u), printed(expected.pose.v), printed(expected.pose.theta_deg)),
            "{}",
            path.display()
        );
        let alignment = expected.alignment.unwrap();
        assert!((answer.score - alignment.score.clamp(0.0, 1.0)).abs() < 1e-12);
        assert_eq!(answer.angle_margin, alignment.angle_margin);
        assert_eq!((answer.twin_margin, answer.position_margin), (alignment.twin_margin, alignment.position_margin));
        assert_eq!(answer.magnification, alignment.scale);
        // The toy model's template carries its data set's background.
        assert!(alignment.bare_share.is_some(), "{}", path.display());
        assert_eq!(answer.bare_share, alignment.bare_share);
        let outcome = Outcome::try_from(answer.outcome).unwrap();
        match expected.doubt {
            None => assert_eq!((outcome, answer.reason.as_str()), (Outcome::Found, "")),
            Some(pr3_align::Doubt::LowScore) => assert_eq!(outcome, Outcome::NotFound),
            Some(_) => assert_eq!(outcome, Outcome::Ambiguous),
        }
        if let Some(doubt) = expected.doubt {
            let accept = estimator.checkpoint().align.unwrap().accept;
            assert_eq!(answer.reason, doubt.explain(&alignment, &accept));
        }
        let model = answer.model.unwrap();
        assert_eq!((model.name.as_str(), model.version), ("toy", 1));
        assert!(model.id.starts_with("sha256:") && model.id.len() == 7 + 64, "{}", model.id);
        assert!(answer.inference_time.is_some());
        assert_eq!(answer.batch_size, 1);
        // The same by version, and JPEG's encoding declared.
        let by_version = client.estimate_pose(request("toy@1", read(&path))).await.unwrap().into_inner();
        assert_eq!(by_version.pose, answer.pose);
    }

    // A placement window around the first image's pose: inside FOUND (when it
    // was), a window elsewhere OUT_OF_RANGE with the distance in the reason.
    let first = &toy.test_images()[0];
    let found = client.estimate_pose(request("toy", read(first))).await.unwrap().into_inner();
    if found.outcome == Outcome::Found as i32 {
        let mut elsewhere = found.pose.unwrap();
        elsewhere.u += 50.0;
        let mut windowed = request("toy", read(first));
        windowed.window = Some(PlacementWindow { reference: Some(elsewhere), max_offset_px: 10.0, max_angle_deg: 0.0 });
        let answer = client.estimate_pose(windowed).await.unwrap().into_inner();
        assert_eq!(answer.outcome, Outcome::OutOfRange as i32);
        assert!(answer.reason.contains("50.0 px from the window's reference"), "{}", answer.reason);
    }

    let served = client.list_served_models(ListServedModelsRequest {}).await.unwrap().into_inner().models;
    assert_eq!(served.len(), 1);
    assert_eq!((served[0].image_width, served[0].image_height), pr3_synth::toy::TOY_SIZE);
    assert!(served[0].judged);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_model_without_alignment_answers_with_its_heading_stage_as_predict_does() {
    let toy = toy(3);
    let model = toy.dir.path().join("unaligned");
    pr3_testkit::untrained_unaligned_toy_model_with_heading(&toy.data, 2, &model);
    let config = pose_service::Config::new(
        vec![pose_service::ModelArg { name: "toy".into(), dir: model.clone() }],
        &toy.dir.path().join("state"),
    );
    let server = spawn(config).await;
    wait_until_serving(&server.url()).await;
    let mut client = PoseServiceClient::connect(server.url()).await.unwrap();
    let with_heading = pr3_net::Estimator::load(&model, tch::Device::Cpu).unwrap();
    let without = pr3_net::Estimator::load(&model, tch::Device::Cpu).unwrap().without_heading();
    let mut moved = 0;
    for path in toy.test_images() {
        let image = image::open(&path).unwrap();
        let expected = with_heading.estimate_one(&image).unwrap().pose;
        let network = without.estimate_one(&image).unwrap().pose;
        let pose = client.estimate_pose(request("toy", read(&path))).await.unwrap().into_inner().pose.unwrap();
        let printed = |x: f64| format!("{x:.4}");
        assert_eq!(
            (printed(pose.u), printed(pose.v), printed(pose.theta_deg)),
            (printed(expected.u), printed(expected.v), printed(expected.theta_deg)),
            "{}",
            path.display()
        );
        // The stage, untrained, still moves the pose: the service ran it.
        moved += usize::from((expected.theta_deg - network.theta_deg).abs() > 1e-6);
    }
    assert!(moved > 0, "the heading stage changed no pose");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_a_status_that_names_the_field_and_the_service_keeps_serving() {
    let toy = toy(1);
    let server = spawn(toy_config(&toy)).await;
    wait_until_serving(&server.url()).await;
    let mut client = PoseServiceClient::connect(server.url()).await.unwrap();
    let good = read(&toy.test_images()[0]);

    let status = client.estimate_pose(request("toy", Vec::new())).await.unwrap_err();
    assert_eq!((status.code(), field_of(&status).as_str()), (Code::InvalidArgument, "image.data"));
    assert!(status.message().contains("is empty"), "{}", status.message());

    let status = client.estimate_pose(request("toy", b"GIF? no, plain text".to_vec())).await.unwrap_err();
    assert_eq!((status.code(), field_of(&status).as_str()), (Code::InvalidArgument, "image.data"));
    assert!(status.message().contains("neither PNG nor JPEG"), "{}", status.message());

    // A truncated PNG: the header is fine, the pixels are not.
    let status = client.estimate_pose(request("toy", good[..good.len() / 2].to_vec())).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");

    // Another size than the model's camera: the message says what was expected.
    let (w, h) = pr3_synth::toy::TOY_SIZE;
    let mut bigger = Vec::new();
    image::RgbImage::new(2 * w, 2 * h)
        .write_to(&mut std::io::Cursor::new(&mut bigger), image::ImageFormat::Png)
        .unwrap();
    let status = client.estimate_pose(request("toy", bigger)).await.unwrap_err();
    assert_eq!((status.code(), field_of(&status).as_str()), (Code::InvalidArgument, "image.data"));
    assert!(status.message().contains(&format!("model toy@1 takes {w}×{h} px")), "{}", status.message());

    // A PNG whose header claims 100000×100000 pixels: refused from the header, no
    // 30 GB decoded.
    let status = client.estimate_pose(request("toy", png_header_only(100_000, 100_000))).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(status.message().contains("100000×100000"), "{}", status.message());
    let status = client.estimate_pose(request("toy", png_header_only(0, 10))).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");

    let mut declared = request("toy", good.clone());
    declared.image.as_mut().unwrap().encoding = ImageEncoding::Jpeg.into();
    let status = client.estimate_pose(declared).await.unwrap_err();
    assert_eq!(field_of(&status), "image.encoding");
    assert!(status.message().contains("says Jpeg but the bytes are Png"), "{}", status.message());

    let status =
        client.estimate_pose(EstimatePoseRequest { model: "toy".into(), ..Default::default() }).await.unwrap_err();
    assert_eq!((status.code(), field_of(&status).as_str()), (Code::InvalidArgument, "image"));
    let status = client.estimate_pose(request("", good.clone())).await.unwrap_err();
    assert_eq!((status.code(), field_of(&status).as_str()), (Code::InvalidArgument, "model"));

    let status = client.estimate_pose(request("duck", good.clone())).await.unwrap_err();
    assert_eq!(status.code(), Code::NotFound);
    let info = status.get_error_details().resource_info().cloned().expect("ResourceInfo");
    assert_eq!((info.resource_type.as_str(), info.resource_name.as_str()), ("model", "duck"));
    assert!(status.message().contains("toy@1"), "names what is served: {}", status.message());
    assert_eq!(client.estimate_pose(request("toy@2", good.clone())).await.unwrap_err().code(), Code::NotFound);
    assert_eq!(client.estimate_pose(request("toy@production", good.clone())).await.unwrap_err().code(), Code::NotFound);
    let status = client.estimate_pose(request("toy@", good.clone())).await.unwrap_err();
    assert_eq!((status.code(), field_of(&status).as_str()), (Code::InvalidArgument, "model"));
    assert_eq!(status.message(), r#"model: "toy@": the alias is empty"#);
    let status = client.estimate_pose(request("to y", good.clone())).await.unwrap_err();
    assert!(status.message().contains(r#"the name "to y" may hold only letters"#), "{}", status.message());

    let mut negative = request("toy", good.clone());
    negative.window =
        Some(PlacementWindow { reference: Some(Default::default()), max_offset_px: -1.0, max_angle_deg: 0.0 });
    let status = client.estimate_pose(negative).await.unwrap_err();
    assert_eq!(field_of(&status), "window.max_offset_px");

    // Still serving.
    let answer = client.estimate_pose(request("toy", good)).await.unwrap().into_inner();
    assert!(answer.pose.is_some());
    server.stop().await.unwrap();
}

/// A PNG of `width`×`height` pixels as far as its header goes: signature, IHDR,
/// an empty IDAT and IEND (each chunk with its CRC), and no pixel data at all.
fn png_header_only(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]); // 8-bit RGB, deflate, no filter, no interlace
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    for (kind, body) in [(&b"IHDR"[..], &ihdr[..]), (b"IDAT", &[]), (b"IEND", &[])] {
        png.extend_from_slice(&(body.len() as u32).to_be_bytes());
        let chunk = [kind, body].concat();
        png.extend_from_slice(&chunk);
        png.extend_from_slice(&crc32(&chunk).to_be_bytes());
    }
    png
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0xedb8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_call_past_its_deadline_is_answered_deadline_exceeded() {
    let toy = toy(1);
    let server = spawn(toy_config(&toy)).await;
    wait_until_serving(&server.url()).await;
    // tonic's own Channel enforces `grpc-timeout` on the client side too and answers
    // CANCELLED locally when its timer wins the race with the server's answer; a bare
    // HTTP/2 client only sends the header, so what comes back is the server's answer.
    let http2 = hyper_util::client::legacy::Client::builder(hyper_util::rt::TokioExecutor::new())
        .http2_only(true)
        .build_http::<tonic::body::Body>();
    let mut client = PoseServiceClient::with_origin(http2, server.url().parse().unwrap());
    let mut call = tonic::Request::new(request("toy", read(&toy.test_images()[0])));
    call.set_timeout(Duration::from_millis(1));
    let status = client.estimate_pose(call).await.unwrap_err();
    assert_eq!(status.code(), Code::DeadlineExceeded, "{status:?}");
    // Either the deadline layer answers, or the queue dropped it first: both say so.
    assert!(status.message().contains("deadline"), "{}", status.message());
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_model_folder_that_does_not_load_ends_the_service_with_its_path() {
    let missing = std::path::PathBuf::from("/nonexistent/pr3-model");
    let state = tempfile::tempdir().unwrap();
    let models = vec![pose_service::ModelArg { name: "ghost".into(), dir: missing }];
    let server = spawn(pose_service::Config::new(models, state.path())).await;
    let ended = tokio::time::timeout(Duration::from_secs(30), server.task).await.unwrap().unwrap();
    let message = ended.unwrap_err().to_string();
    assert!(message.contains("ghost") && message.contains("/nonexistent/pr3-model"), "{message}");
    assert!(message.contains("model folder not found"), "{message}");
}
