//! A UR controller simulator. So far: the RTDE server (port 30004 of a real
//! controller) over a shared, simulated controller state. Dashboard, script port,
//! motion and camera follow (issue #3).

pub mod fields;
pub mod rtde_server;
pub mod state;

pub use rtde_server::RtdeServer;
pub use state::{ControllerState, SharedState};
