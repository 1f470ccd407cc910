//! The UR link, client side: an RTDE session (handshake, recipes, data) and a
//! receive loop that always holds the latest robot state, notices a stale stream
//! and reconnects with backoff; sending URScript programs; the project's control
//! program (generated with its watchdog time, uploaded and waited for) and the
//! motion API on top of it. Dashboard: crate `ur-dashboard`.

pub mod motion;
pub mod program;
mod receiver;
pub mod script;
mod session;
mod slider;

pub use motion::{MotionClient, MotionConfig, MotionError, PoseCheck, StopHandle, Tolerance};
pub use program::{control_program, upload_control_program, UploadError, CONTROL_PROGRAM};
pub use receiver::{spawn_receiver, LinkState};
pub use session::{stale_after_for, RtdeConfig, RtdeError, RtdeSession, SessionReader, SessionWriter, StateSample};
pub use slider::{set_speed_slider, SliderError};
