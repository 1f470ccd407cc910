//! The register map of the project's control program (`def pr3_control(): … end`,
//! shipped by `ur-link`, executed by the controller or the simulator), in the
//! general-purpose RTDE registers 24-47 (0-23 belong to fieldbus adapters).

/// Command: 1 movel, 2 movej, 3 stop (decelerate at the acceleration register; the
/// one command taken while a move runs).
pub const IN_COMMAND: &str = "input_int_register_24";
/// A new number for each command; the program acts once per number.
pub const IN_SEQUENCE: &str = "input_int_register_25";
/// Must change at least every [`WATCHDOG_TIMEOUT_S`] while the arm moves, or the
/// program halts.
pub const IN_WATCHDOG: &str = "input_int_register_26";
/// Target pose (x, y, z, rx, ry, rz; or six joint angles) in input doubles 24-29,
/// speed in 30, acceleration in 31.
pub const IN_TARGET_FIRST: usize = 24;
/// Program state: see the `STATE_*` values.
pub const OUT_STATE: &str = "output_int_register_24";
/// The sequence number of the command being (or last) executed.
pub const OUT_SEQUENCE: &str = "output_int_register_25";

pub const CMD_NONE: i32 = 0;
pub const CMD_MOVEL: i32 = 1;
pub const CMD_MOVEJ: i32 = 2;
pub const CMD_STOP: i32 = 3;

pub const STATE_IDLE: i32 = 0;
pub const STATE_MOVING: i32 = 1;
pub const STATE_DONE: i32 = 2;
/// The watchdog register stopped changing during a move; the program halted.
pub const STATE_WATCHDOG: i32 = 3;
pub const STATE_UNKNOWN_COMMAND: i32 = 5;

/// The longest the watchdog register may stay unchanged during a move, seconds.
pub const WATCHDOG_TIMEOUT_S: f64 = 0.1;

/// The input doubles of the target, speed and acceleration, in order.
pub fn target_registers() -> Vec<String> {
    (IN_TARGET_FIRST..IN_TARGET_FIRST + 8).map(|i| format!("input_double_register_{i}")).collect()
}
