//! A UR controller simulator. So far: the RTDE server (port 30004 of a real
//! controller), the dashboard server (29999) and the script ports (30001-30003) over
//! a shared, simulated controller state. Motion and camera follow (issue #3).

pub mod clock;
pub mod dashboard_server;
pub mod fields;
pub mod program;
pub mod rtde_server;
pub mod script_server;
pub mod server;
pub mod simulator;
pub mod state;

pub use server::TcpServer;
pub use simulator::{Ports, Simulator};
pub use state::{ControllerState, SharedState};
