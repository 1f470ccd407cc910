//! The UR link, client side. So far: an RTDE session (handshake, recipes, data) and
//! a receive loop that always holds the latest robot state, notices a stale stream
//! and reconnects with backoff; sending URScript programs. Dashboard: crate
//! `ur-dashboard`; the control program and the motion API follow (issue #3).

mod receiver;
pub mod script;
mod session;

pub use receiver::{spawn_receiver, LinkState};
pub use session::{RtdeConfig, RtdeError, RtdeSession, StateSample};
