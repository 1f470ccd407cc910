//! The UR dashboard server (TCP 29999, `ur-interfaces.md` §4): a line protocol for
//! power, brakes, programs and modes. [`protocol`] turns commands into lines and
//! reply lines into types (no I/O); [`DashboardClient`] speaks it over TCP with a
//! timeout on every wait.

mod client;
pub mod protocol;

pub use client::{DashboardClient, DEFAULT_PORT, DEFAULT_TIMEOUT};
pub use protocol::{Command, DashboardError, ProgramState, Reply};
