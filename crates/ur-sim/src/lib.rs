//! A UR controller simulator: the RTDE server (port 30004 of a real controller), the
//! dashboard server (29999) and the script ports (30001-30003) over a shared,
//! simulated controller state that executes motion programs; and a simulated scene
//! whose camera, on the flange, is served over gRPC (`pr3.v1.CameraService`).

pub mod camera_server;
pub mod clock;
pub mod dashboard_server;
pub mod fields;
pub mod motion;
pub mod program;
pub mod rtde_server;
pub mod scene;
pub mod script_server;
pub mod server;
pub mod simulator;
pub mod simulator_service;
pub mod state;
pub mod urscript;

pub use server::TcpServer;
pub use simulator::{Ports, Simulator};
pub use state::{ControllerState, SharedState};
