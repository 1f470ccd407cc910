//! The whole PR3 cell on one machine, driven over gRPC: `stack` starts the UR
//! simulator and the four services as processes, `cell` is the integrator's side
//! of their APIs, `train` makes a recipe's model from the cell's own captures,
//! `scenario` tells the story from an empty recipe to inspections, `score` holds
//! each visit against the simulator's ground truth and `report` writes it down.
//! The `pr3-cell` binary is the main job; the top-level `tests/` use this too.

pub mod cell;
pub mod report;
pub mod scenario;
pub mod score;
pub mod stack;
pub mod train;

pub use cell::{Cell, Progress};
pub use scenario::{ScenarioOptions, Story};
pub use stack::{Stack, StackOptions};
