//! The Universal Robots Real-Time Data Exchange (RTDE) protocol, version 2, as a
//! codec: packages to bytes and back, with no sockets, no async runtime and no
//! connection state. The connection state machine and the transport build on it.
//!
//! Facts and byte layouts: `../shared/reference/ur-interfaces.md` §2. Every package
//! is `uint16 size (including the 3-byte header) | uint8 type letter | payload`, all
//! big-endian. Request and reply share a type letter, so decoding needs to know which
//! way a package travels ([`Direction`]).

pub mod control_program;
mod error;
mod frame;
pub mod modes;
mod package;
mod recipe;
mod types;

pub use error::CodecError;
pub use frame::{split_frame, Frame, HEADER_LEN, MAX_PACKAGE_LEN};
pub use package::{decode, encode, Direction, Package, SetupAnswer, WarningLevel, PROTOCOL_VERSION};
pub use recipe::Recipe;
pub use types::{FieldType, Value};
