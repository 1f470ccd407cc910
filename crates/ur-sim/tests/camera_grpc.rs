//! The simulated camera through a real gRPC client: what a capture returns, that it
//! is the scene's view from the arm's pose of the moment, bad requests, and server
//! reflection (what `grpcurl` relies on).

use pr3_proto::v1::camera_service_client::CameraServiceClient;
use pr3_proto::v1::{CaptureRequest, GetCameraInfoRequest, ImageEncoding};
use std::path::Path;
use std::time::SystemTime;
use tonic::transport::Channel;
use ur_kinematics::TcpPose;
use ur_sim::scene::{Lighting, Scene, SceneGeometry};
use ur_sim::{Ports, Simulator};

async fn simulator() -> (Simulator, CameraServiceClient<Channel>) {
    let dataset = pr3_synth::Dataset::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck")).unwrap();
    let mut scene = Scene::from_dataset(&dataset, SceneGeometry::default()).unwrap();
    scene.lighting = Lighting { strength: 1.0, seed: 5 };
    let sim = Simulator::start_with_scene(&Ports::ephemeral(), scene).await.unwrap();
    let client = CameraServiceClient::connect(format!("http://{}", sim.camera_addr().unwrap())).await.unwrap();
    (sim, client)
}

fn decode(data: &[u8]) -> image::RgbImage {
    image::load_from_memory(data).expect("a decodable image").to_rgb8()
}

#[tokio::test]
async fn a_capture_is_the_scene_seen_from_the_arm_pose_of_that_instant() {
    let (sim, mut client) = simulator().await;
    let scene = sim.scene.clone().unwrap();
    let p0 = scene.lock().unwrap().geometry().nominal_tcp;
    sim.state.lock().unwrap().actual_tcp_pose = p0.0;

    let before = SystemTime::now();
    let reply = client.capture(CaptureRequest::default()).await.unwrap().into_inner();
    let after = SystemTime::now();
    let image = reply.image.unwrap();
    assert_eq!((image.width, image.height, image.encoding()), (896, 600, ImageEncoding::Png));
    assert_eq!(reply.frame_number, 1);
    let taken = SystemTime::try_from(reply.capture_time.unwrap()).unwrap();
    assert!(before <= taken && taken <= after, "capture time {taken:?} outside the call");
    // PNG is lossless: exactly the scene's render of capture 1 from P0.
    assert_eq!(decode(&image.data), scene.lock().unwrap().render(&p0, 1));

    // The arm moved 5 cm: the next capture is the view from there.
    let mut moved = p0;
    moved.0[0] += 0.05;
    sim.state.lock().unwrap().actual_tcp_pose = moved.0;
    let reply = client.capture(CaptureRequest::default()).await.unwrap().into_inner();
    assert_eq!(reply.frame_number, 2);
    assert_eq!(decode(&reply.image.unwrap().data), scene.lock().unwrap().render(&moved, 2));
}

#[tokio::test]
async fn jpeg_captures_honour_the_quality() {
    let (_sim, mut client) = simulator().await;
    let jpeg = |quality| CaptureRequest { encoding: ImageEncoding::Jpeg.into(), jpeg_quality: quality };
    let low = client.capture(jpeg(30)).await.unwrap().into_inner().image.unwrap();
    let high = client.capture(jpeg(0)).await.unwrap().into_inner().image.unwrap();
    assert_eq!(low.encoding(), ImageEncoding::Jpeg);
    assert_eq!(image::guess_format(&high.data).unwrap(), image::ImageFormat::Jpeg);
    assert_eq!(decode(&high.data).dimensions(), (896, 600));
    assert!(
        low.data.len() < high.data.len(),
        "quality 30: {} bytes, default 92: {} bytes",
        low.data.len(),
        high.data.len()
    );
}

#[tokio::test]
async fn bad_requests_are_refused_naming_the_field() {
    let (_sim, mut client) = simulator().await;
    let e = client.capture(CaptureRequest { encoding: 7, jpeg_quality: 0 }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("encoding 7"), "{}", e.message());
    let e =
        client.capture(CaptureRequest { encoding: ImageEncoding::Jpeg.into(), jpeg_quality: 101 }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("jpeg_quality 101"), "{}", e.message());
}

#[tokio::test]
async fn camera_info_gives_the_intrinsics_and_the_mount() {
    let (sim, mut client) = simulator().await;
    let info = client.get_camera_info(GetCameraInfoRequest {}).await.unwrap().into_inner();
    let k = info.intrinsics.unwrap();
    assert_eq!((k.fx, k.fy, k.cx, k.cy, k.width, k.height), (2400.0, 2400.0, 448.0, 300.0, 896, 600));
    let m = info.camera_in_flange.unwrap();
    let expected = TcpPose::from_isometry(&sim.scene.as_ref().unwrap().lock().unwrap().geometry().camera_in_flange).0;
    assert_eq!([m.x, m.y, m.z, m.rx, m.ry, m.rz], expected);
    assert!(info.name.contains("duck"), "{}", info.name);
}

#[tokio::test]
async fn reflection_lists_the_camera_service() {
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    let (sim, _) = simulator().await;
    let channel =
        Channel::from_shared(format!("http://{}", sim.camera_addr().unwrap())).unwrap().connect().await.unwrap();
    let mut client = ServerReflectionClient::new(channel);
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut replies = client.server_reflection_info(tokio_stream::iter([request])).await.unwrap().into_inner();
    let reply = replies.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = reply.message_response else { panic!("{reply:?}") };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    assert!(names.contains(&"pr3.v1.CameraService".to_string()), "{names:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_camera_answers_standard_health_checks() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::health_client::HealthClient;
    use tonic_health::pb::HealthCheckRequest;
    let (sim, _) = simulator().await;
    let channel =
        Channel::from_shared(format!("http://{}", sim.camera_addr().unwrap())).unwrap().connect().await.unwrap();
    let mut health = HealthClient::new(channel);
    for service in ["", "pr3.v1.CameraService"] {
        let reply = health.check(HealthCheckRequest { service: service.into() }).await.unwrap().into_inner();
        assert_eq!(reply.status, ServingStatus::Serving as i32, "{service:?}");
    }
}
