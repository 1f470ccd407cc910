//! The controller's mode enumerations (`ur-interfaces.md` §6), shared by RTDE
//! fields (as numbers) and dashboard replies (as names).

macro_rules! named_enum {
    ($(#[$meta:meta])* $name:ident { $($variant:ident = $num:expr, $text:literal;)+ }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($variant,)+
        }

        impl $name {
            /// Every value.
            pub const ALL: &'static [$name] = &[$($name::$variant,)+];

            /// The number RTDE carries.
            pub fn number(self) -> i64 {
                match self {
                    $($name::$variant => $num,)+
                }
            }

            /// The value of an RTDE number.
            pub fn from_number(n: i64) -> Option<Self> {
                match n {
                    $($num => Some($name::$variant),)+
                    _ => None,
                }
            }

            /// The name the dashboard server uses.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text,)+
                }
            }

            /// The value of a dashboard name.
            pub fn from_name(s: &str) -> Option<Self> {
                match s {
                    $($text => Some($name::$variant),)+
                    _ => None,
                }
            }
        }
    };
}

named_enum! {
    /// RTDE `robot_mode`, dashboard `robotmode`.
    RobotMode {
        NoController = -1, "NO_CONTROLLER";
        Disconnected = 0, "DISCONNECTED";
        ConfirmSafety = 1, "CONFIRM_SAFETY";
        Booting = 2, "BOOTING";
        PowerOff = 3, "POWER_OFF";
        PowerOn = 4, "POWER_ON";
        Idle = 5, "IDLE";
        Backdrive = 6, "BACKDRIVE";
        Running = 7, "RUNNING";
        UpdatingFirmware = 8, "UPDATING_FIRMWARE";
    }
}

named_enum! {
    /// RTDE `safety_mode` / `safety_status`, dashboard `safetymode` / `safetystatus`.
    SafetyMode {
        Normal = 1, "NORMAL";
        Reduced = 2, "REDUCED";
        ProtectiveStop = 3, "PROTECTIVE_STOP";
        Recovery = 4, "RECOVERY";
        SafeguardStop = 5, "SAFEGUARD_STOP";
        SystemEmergencyStop = 6, "SYSTEM_EMERGENCY_STOP";
        RobotEmergencyStop = 7, "ROBOT_EMERGENCY_STOP";
        Violation = 8, "VIOLATION";
        Fault = 9, "FAULT";
        ValidateJointId = 10, "VALIDATE_JOINT_ID";
        UndefinedSafetyMode = 11, "UNDEFINED_SAFETY_MODE";
        AutomaticModeSafeguardStop = 12, "AUTOMATIC_MODE_SAFEGUARD_STOP";
        SystemThreePositionEnablingStop = 13, "SYSTEM_THREE_POSITION_ENABLING_STOP";
    }
}

named_enum! {
    /// RTDE `runtime_state` (the program's state).
    RuntimeState {
        Stopping = 0, "STOPPING";
        Stopped = 1, "STOPPED";
        Playing = 2, "PLAYING";
        Pausing = 3, "PAUSING";
        Paused = 4, "PAUSED";
        Resuming = 5, "RESUMING";
    }
}

impl SafetyMode {
    /// Whether the arm may move in this mode.
    pub fn allows_motion(self) -> bool {
        matches!(self, Self::Normal | Self::Reduced)
    }
}
