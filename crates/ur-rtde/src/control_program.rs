//! The register map of the project's control program (`def pr3_control(): … end`,
//! shipped by `ur-link`, executed by the controller or the simulator), in the
//! general-purpose RTDE registers 24-47 (0-23 belong to fieldbus adapters).
//!
//! A command is a level, not an edge: the program runs a move only while the client
//! keeps the move's command and sequence number in the input registers and keeps
//! changing the watchdog register. Any other value (no command, another number, a
//! stop) ends the move at once, and the program stops it on its own when the
//! watchdog register stands still for the program's watchdog time.

/// Command: see the `CMD_*` values.
pub const IN_COMMAND: &str = "input_int_register_24";
/// A new number for each command; the program acts once per number.
pub const IN_SEQUENCE: &str = "input_int_register_25";
/// Must change at least every watchdog time ([`OUT_WATCHDOG_S`]) while the arm
/// moves, or the program stops the move.
pub const IN_WATCHDOG: &str = "input_int_register_26";
/// Target pose (x, y, z, rx, ry, rz; or six joint angles) in input doubles 24-29,
/// speed in 30, acceleration (deceleration for a stop) in 31.
pub const IN_TARGET_FIRST: usize = 24;
/// Program state: see the `STATE_*` values; it belongs to the command whose number
/// is in [`OUT_SEQUENCE`].
pub const OUT_STATE: &str = "output_int_register_24";
/// The sequence number of the command being (or last) executed.
pub const OUT_SEQUENCE: &str = "output_int_register_25";
/// [`PROGRAM_ID`] once the program is ready for commands: a client commands only a
/// program that says it is this one.
pub const OUT_PROGRAM: &str = "output_int_register_26";
/// The answer to [`CMD_CHECK_POSE`]: bit 0 an inverse kinematics solution exists
/// (its joints in output doubles 24-29), bit 1 the pose is within the safety limits.
pub const OUT_CHECK: &str = "output_int_register_27";
/// The first of the six output doubles holding the joints of a checked pose.
pub const OUT_JOINTS_FIRST: usize = 24;
/// The instance number the program was generated with (shown with [`OUT_PROGRAM`]).
pub const OUT_INSTANCE: &str = "output_int_register_28";
/// A count the program's main loop raises every cycle (modulo 1 000 000): a
/// client's proof that our program runs, not one that inherited our registers.
pub const OUT_HEARTBEAT: &str = "output_int_register_29";
/// The program's watchdog time, seconds (an output double).
pub const OUT_WATCHDOG_S: &str = "output_double_register_30";

pub const CMD_NONE: i32 = 0;
pub const CMD_MOVEL: i32 = 1;
pub const CMD_MOVEJ: i32 = 2;
/// stopl: decelerate in tool space at the acceleration register (m/s²).
pub const CMD_STOPL: i32 = 3;
/// stopj: decelerate in joint space at the acceleration register (rad/s²).
pub const CMD_STOPJ: i32 = 4;
/// The controller's own check of the target pose: `get_inverse_kin` near the
/// current joints and `is_within_safety_limits`; answered in [`OUT_CHECK`].
pub const CMD_CHECK_POSE: i32 = 5;

/// Freedrive (teach mode) on: the arm gives way to a hand; moves are refused.
pub const CMD_FREEDRIVE: i32 = 6;
/// Freedrive off.
pub const CMD_END_FREEDRIVE: i32 = 7;
/// set_tcp: the active TCP (flange frame) from the target registers.
pub const CMD_SET_TCP: i32 = 8;
/// set_payload: mass (kg) in input double 24, centre of gravity (m) in 25-27.
pub const CMD_SET_PAYLOAD: i32 = 9;

pub const STATE_IDLE: i32 = 0;
pub const STATE_MOVING: i32 = 1;
pub const STATE_DONE: i32 = 2;
/// The watchdog register stood still during the move; the program stopped the arm
/// (and keeps running).
pub const STATE_WATCHDOG: i32 = 3;
/// The client withdrew the move (another command, no command, a stop); the
/// program stopped the arm.
pub const STATE_ABORTED: i32 = 4;
pub const STATE_UNKNOWN_COMMAND: i32 = 5;
/// A move was refused because freedrive is on.
pub const STATE_REFUSED_FREEDRIVE: i32 = 6;

/// What [`OUT_PROGRAM`] holds: "PR3" and the register protocol's version (3).
pub const PROGRAM_ID: i32 = 0x5052_3303;

/// The watchdog time the program is generated with unless told otherwise, seconds:
/// an uplink stall shorter than this (less one kick period) does not stop a move.
pub const DEFAULT_WATCHDOG_S: f64 = 0.2;

/// The input doubles of the target, speed and acceleration, in order.
pub fn target_registers() -> Vec<String> {
    (IN_TARGET_FIRST..IN_TARGET_FIRST + 8).map(|i| format!("input_double_register_{i}")).collect()
}
