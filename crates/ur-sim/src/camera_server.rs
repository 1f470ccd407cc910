//! The simulator's gRPC server: the simulated camera (`pr3.v1.CameraService`,
//! proto/pr3/v1/camera.proto) beside the simulator's controls (module
//! [`crate::simulator_service`]). The camera:
//! each capture renders the scene from the TCP pose the controller has at that
//! instant. Server reflection is on, so `grpcurl` needs no .proto files.

use crate::scene::Scene;
use crate::state::SharedState;
use crate::TcpServer;
use pr3_proto::v1::camera_service_server::{CameraService, CameraServiceServer};
use pr3_proto::v1::{
    CameraInfo, CameraIntrinsics, CaptureRequest, CaptureResponse, GetCameraInfoRequest, Image, ImageEncoding, Pose,
};
use std::io::Cursor;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::net::TcpListener;
use tonic::server::NamedService;
use tonic::{Request, Response, Status};
use ur_kinematics::TcpPose;

/// The scene as the camera server and tests share it (tests move the object).
pub type SharedScene = Arc<Mutex<Scene>>;

/// JPEG quality when a request leaves it at 0: the data sets' own.
pub const DEFAULT_JPEG_QUALITY: u8 = 92;

/// Serves the simulator's gRPC services on `address` with the cell's standard gRPC
/// server (health, reflection, limits: `pr3_grpc`): `pr3.v1.SimulatorService`
/// always, `pr3.v1.CameraService` when there is a scene, the camera seeing from the
/// TCP pose in `state`. It stops when the returned server is dropped.
pub async fn start(address: &str, scene: Option<SharedScene>, state: SharedState) -> std::io::Result<TcpServer> {
    let listener = TcpListener::bind(address).await?;
    let addr = listener.local_addr()?;
    let simulator = crate::simulator_service::server(scene.clone(), Arc::clone(&state));
    let camera = scene.map(|scene| {
        CameraServiceServer::new(SimulatedCamera { scene, state, frames: AtomicU64::new(0) })
            .max_encoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES)
    });
    let mut names = vec![crate::simulator_service::NAME];
    if camera.is_some() {
        names.push(<CameraServiceServer<SimulatedCamera> as NamedService>::NAME);
    }
    let server = pr3_grpc::GrpcServer::new(&names).await;
    // A simulator is ready as soon as it listens.
    server.readiness().ready().await;
    let task = tokio::spawn(async move {
        let serving = server.serve(
            |routes| {
                let routes = routes.add_service(simulator);
                match camera {
                    Some(camera) => routes.add_service(camera),
                    None => routes,
                }
            },
            listener,
            pr3_grpc::ServerLimits::default(),
            std::future::pending(),
        );
        if let Err(e) = serving.await {
            tracing::error!(%addr, error = %e, "the simulator's gRPC server stopped");
        }
    });
    Ok(TcpServer::from_task(addr, task))
}

struct SimulatedCamera {
    scene: SharedScene,
    state: SharedState,
    frames: AtomicU64,
}

#[tonic::async_trait]
impl CameraService for SimulatedCamera {
    async fn capture(&self, request: Request<CaptureRequest>) -> Result<Response<CaptureResponse>, Status> {
        let request = request.into_inner();
        let encoding = match ImageEncoding::try_from(request.encoding) {
            Ok(ImageEncoding::Unspecified) | Ok(ImageEncoding::Png) => ImageEncoding::Png,
            Ok(ImageEncoding::Jpeg) => ImageEncoding::Jpeg,
            Err(_) => {
                return Err(Status::invalid_argument(format!(
                    "encoding {}: not an ImageEncoding (1 = PNG, 2 = JPEG, 0 = the default PNG)",
                    request.encoding
                )))
            }
        };
        let quality = match request.jpeg_quality {
            0 => DEFAULT_JPEG_QUALITY,
            q @ 1..=100 => q as u8,
            q => {
                return Err(Status::invalid_argument(format!(
                    "jpeg_quality {q}: must be 1-100, or 0 for {DEFAULT_JPEG_QUALITY}"
                )))
            }
        };
        // The exposure: the pose and time of this instant; rendering comes after,
        // off the async threads and without holding the controller's state.
        // The camera is on the flange: the TCP pose less the active TCP offset.
        let tcp = {
            let s = self.state.lock().expect("controller state lock");
            TcpPose::from_isometry(&(TcpPose(s.actual_tcp_pose).to_isometry() * s.tcp().inverse()))
        };
        let capture_time = std::time::SystemTime::now();
        let frame_number = self.frames.fetch_add(1, Ordering::Relaxed) + 1;
        let scene = Arc::clone(&self.scene);
        let image = tokio::task::spawn_blocking(move || {
            let rendered = scene.lock().expect("scene lock").render(&tcp, frame_number);
            encode(&rendered, encoding, quality)
        })
        .await
        .map_err(|e| Status::internal(format!("rendering failed: {e}")))??;
        Ok(Response::new(CaptureResponse {
            image: Some(image),
            capture_time: Some(prost_types::Timestamp::from(capture_time)),
            frame_number,
        }))
    }

    async fn get_camera_info(&self, _: Request<GetCameraInfoRequest>) -> Result<Response<CameraInfo>, Status> {
        let scene = self.scene.lock().expect("scene lock");
        let c = scene.camera();
        let [x, y, z, rx, ry, rz] = TcpPose::from_isometry(&scene.geometry().camera_in_flange).0;
        Ok(Response::new(CameraInfo {
            name: format!("ur-sim simulated camera ({} scene)", scene.name()),
            intrinsics: Some(CameraIntrinsics {
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                width: c.width,
                height: c.height,
            }),
            camera_in_flange: Some(Pose { x, y, z, rx, ry, rz }),
        }))
    }
}

fn encode(rgb: &image::RgbImage, encoding: ImageEncoding, quality: u8) -> Result<Image, Status> {
    let mut data = Vec::new();
    let failed =
        |e: &dyn std::fmt::Display| Status::internal(format!("encoding the image as {encoding:?} failed: {e}"));
    match encoding {
        // jpeg-encoder: several times faster than the image crate's JPEG encoder.
        ImageEncoding::Jpeg => {
            let (width, height) = (u16::try_from(rgb.width()), u16::try_from(rgb.height()));
            let (Ok(width), Ok(height)) = (width, height) else {
                return Err(failed(&"JPEG images are at most 65535 pixels wide and high"));
            };
            jpeg_encoder::Encoder::new(&mut data, quality)
                .encode(rgb.as_raw(), width, height, jpeg_encoder::ColorType::Rgb)
                .map_err(|e| failed(&e))?
        }
        _ => rgb.write_to(&mut Cursor::new(&mut data), image::ImageFormat::Png).map_err(|e| failed(&e))?,
    }
    Ok(Image { data, encoding: encoding.into(), width: rgb.width(), height: rgb.height() })
}
