//! The simulator as one unit: the controller state, its clock and its servers, and
//! optionally a scene with its camera server.

use crate::camera_server::{self, SharedScene};
use crate::scene::Scene;
use crate::state::{ControllerState, SharedState};
use crate::{clock, dashboard_server, rtde_server, script_server, TcpServer};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use tokio::task::JoinHandle;

/// Where the servers listen. A real controller uses 30004 and 29999 on its address.
#[derive(Debug, Clone)]
pub struct Ports {
    pub host: String,
    pub rtde: u16,
    pub dashboard: u16,
    /// Script ports: primary, secondary, real-time.
    pub script: Vec<u16>,
    /// The simulator's gRPC port: `pr3.v1.SimulatorService`, and with a scene the
    /// camera's `pr3.v1.CameraService`. No controller has one; 50051 is gRPC's
    /// customary port.
    pub grpc: u16,
}

impl Ports {
    /// The controller's standard ports on `host`.
    pub fn standard(host: &str) -> Self {
        Self { host: host.into(), rtde: 30004, dashboard: 29999, script: vec![30001, 30002, 30003], grpc: 50051 }
    }

    /// Ephemeral ports on 127.0.0.1, for tests.
    pub fn ephemeral() -> Self {
        Self { host: "127.0.0.1".into(), rtde: 0, dashboard: 0, script: vec![0], grpc: 0 }
    }
}

/// A running simulator; everything stops when it is dropped.
pub struct Simulator {
    pub state: SharedState,
    /// When control cycle 1 ran (timestamp 0.002): the controller clock's origin in
    /// this process's time, for latency measurements.
    pub started: std::time::Instant,
    pub rtde: TcpServer,
    pub dashboard: TcpServer,
    pub script: Vec<TcpServer>,
    /// The scene the camera sees (tests move its object), when started with one.
    pub scene: Option<SharedScene>,
    /// The gRPC server (simulator controls, and the camera with a scene).
    pub grpc: TcpServer,
    clock: JoinHandle<()>,
}

impl Drop for Simulator {
    fn drop(&mut self) {
        self.clock.abort();
    }
}

impl Simulator {
    /// The controller alone: RTDE, dashboard and script ports.
    pub async fn start(ports: &Ports) -> std::io::Result<Self> {
        Self::start_with(ports, None).await
    }

    /// The controller and a camera on its flange that sees `scene`, served on
    /// `ports.grpc`.
    pub async fn start_with_scene(ports: &Ports, scene: Scene) -> std::io::Result<Self> {
        Self::start_with(ports, Some(scene)).await
    }

    async fn start_with(ports: &Ports, scene: Option<Scene>) -> std::io::Result<Self> {
        let scene = scene.map(|s| Arc::new(Mutex::new(s)));
        let state: SharedState = Arc::new(Mutex::new(ControllerState::default()));
        let started = std::time::Instant::now();
        let (clock, cycles) = clock::start(Arc::clone(&state));
        let servers = async {
            // Each failure names the port: "address in use" alone does not say which.
            let at = |what: &str, port: u16| {
                let address = format!("{}:{port}", ports.host);
                let name = format!("{what} port {address}");
                (address, move |e: std::io::Error| std::io::Error::new(e.kind(), format!("{name}: {e}")))
            };
            let (address, context) = at("RTDE", ports.rtde);
            let rtde = rtde_server::start(&address, Arc::clone(&state), cycles).await.map_err(context)?;
            let (address, context) = at("dashboard", ports.dashboard);
            let dashboard = dashboard_server::start(&address, Arc::clone(&state)).await.map_err(context)?;
            let mut script = Vec::new();
            for &port in &ports.script {
                let (address, context) = at("script", port);
                script.push(script_server::start(&address, Arc::clone(&state)).await.map_err(context)?);
            }
            let (address, context) = at("gRPC", ports.grpc);
            let grpc = camera_server::start(&address, scene.clone(), Arc::clone(&state)).await.map_err(context)?;
            Ok::<_, std::io::Error>((rtde, dashboard, script, grpc))
        };
        match servers.await {
            Ok((rtde, dashboard, script, grpc)) => {
                Ok(Self { state, started, rtde, dashboard, script, scene, grpc, clock })
            }
            Err(e) => {
                clock.abort();
                Err(e)
            }
        }
    }

    pub fn rtde_addr(&self) -> SocketAddr {
        self.rtde.local_addr()
    }

    pub fn dashboard_addr(&self) -> SocketAddr {
        self.dashboard.local_addr()
    }

    /// The camera's gRPC address, when there is a scene.
    pub fn camera_addr(&self) -> Option<SocketAddr> {
        self.scene.as_ref().map(|_| self.grpc.local_addr())
    }

    /// The gRPC address (`pr3.v1.SimulatorService`, and the camera with a scene).
    pub fn grpc_addr(&self) -> SocketAddr {
        self.grpc.local_addr()
    }

    /// The first script port's address (the primary interface on standard ports).
    pub fn script_addr(&self) -> SocketAddr {
        self.script[0].local_addr()
    }
}
