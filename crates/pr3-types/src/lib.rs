//! Domain types shared by the PR3 cell crates and services: the 3-DoF image pose,
//! angle arithmetic on the circle (with rotational symmetry), the paper's pose metrics
//! and the grayscale network frame that training and inference both feed the model.

pub mod angle;
pub mod frame;
pub mod metrics;
pub mod peak;
pub mod pose;

pub use angle::{angle_error_deg, wrap_deg_360, wrap_deg_signed};
pub use frame::GrayFrame;
pub use metrics::{PoseErrors, PoseMetrics, METRIC_SCALE, SUCCESS_THRESHOLD};
pub use pose::ImagePose;
