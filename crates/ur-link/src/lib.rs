//! The UR link, client side. So far: an RTDE session (handshake, recipes, data) and
//! a receive loop that always holds the latest robot state, notices a stale stream
//! and reconnects with backoff; sending URScript programs; the project's control
//! program and the motion API on top of it. Dashboard: crate `ur-dashboard`.

pub mod motion;
mod receiver;
pub mod script;
mod session;

pub use motion::{MotionClient, MotionError, Tolerance, CONTROL_PROGRAM};
pub use receiver::{spawn_receiver, LinkState};
pub use session::{RtdeConfig, RtdeError, RtdeSession, SessionReader, SessionWriter, StateSample};
