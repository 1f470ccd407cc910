//! A UR controller simulator. So far: the RTDE server (port 30004 of a real
//! controller) and the dashboard server (29999) over a shared, simulated controller
//! state. Script port, motion and camera follow (issue #3).

pub mod clock;
pub mod dashboard_server;
pub mod fields;
pub mod rtde_server;
pub mod simulator;
pub mod state;

pub use dashboard_server::DashboardServer;
pub use rtde_server::RtdeServer;
pub use simulator::{Ports, Simulator};
pub use state::{ControllerState, SharedState};
