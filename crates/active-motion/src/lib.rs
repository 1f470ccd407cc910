//! Active motion (paper section IV): from the object's image pose at the
//! measurement viewpoint P0 to where the camera must go for each taught viewpoint.
//!
//! - [`AffineCamera`]: the camera at P0 as an affine map from the platform (robot
//!   base frame x, y, metres) to the image (u, v, pixels), eq. 9, with a general
//!   2×2 K (the paper then takes K = f·I; a real camera is never exactly square to
//!   the platform); image angle ↔ platform angle, the general form of eq. 10.
//! - [`PlanarMotion`]: the rigid motion D of the platform plane that takes the
//!   object from its taught placement to the measured one (eq. 11), applied to full
//!   TCP poses, position and orientation: P_A = D·P_T (eq. 12).
//! - [`calibration`]: K, u0, v0 fitted by least squares, from known platform points
//!   or from arm moves around P0, with residuals and conditioning reported and a
//!   bad fit refused.
//!
//! Nothing here knows the simulator: its own projection code checks this crate.

mod affine;
pub mod calibration;
mod planar;

pub use affine::{AffineCamera, CameraError};
pub use planar::{PlanarMotion, PlanarPose};
