//! The controller's RTDE field table: name → official type (`ur-interfaces.md`
//! §2.5). Clients decode data packages with their own table, so every type here
//! must be the controller's. This is what an orchestrator needs, every register, and
//! everything `ur_rtde` 1.6.5 asks for with its default list; URCL's full table
//! (≈ 400 names) is still to be copied in.

use ur_rtde::FieldType::{self, *};

const OUTPUTS: &[(&str, FieldType)] = &[
    ("timestamp", Double),
    ("actual_q", Vector6d),
    ("actual_qd", Vector6d),
    ("target_q", Vector6d),
    ("target_qd", Vector6d),
    ("actual_TCP_pose", Vector6d),
    ("actual_TCP_speed", Vector6d),
    ("target_TCP_pose", Vector6d),
    ("actual_TCP_force", Vector6d),
    ("robot_mode", Int32),
    ("joint_mode", Vector6Int32),
    ("safety_mode", Int32),
    ("safety_status", Int32),
    ("runtime_state", Uint32),
    ("robot_status_bits", Uint32),
    ("safety_status_bits", Uint32),
    ("speed_scaling", Double),
    ("target_speed_fraction", Double),
    ("actual_digital_input_bits", Uint64),
    ("actual_digital_output_bits", Uint64),
    ("output_bit_registers0_to_31", Uint32),
    ("output_bit_registers32_to_63", Uint32),
    ("elbow_position", Vector3d),
    ("elbow_velocity", Vector3d),
    ("payload", Double),
    ("payload_cog", Vector3d),
    ("payload_inertia", Vector6d),
    ("tcp_offset", Vector6d),
    ("ft_raw_wrench", Vector6d),
    // The rest of the list a client such as ur_rtde asks for by default.
    ("target_qdd", Vector6d),
    ("target_current", Vector6d),
    ("target_moment", Vector6d),
    ("actual_current", Vector6d),
    ("actual_current_as_torque", Vector6d),
    ("joint_control_output", Vector6d),
    ("target_TCP_speed", Vector6d),
    ("joint_temperatures", Vector6d),
    ("actual_execution_time", Double),
    ("actual_tool_accelerometer", Vector3d),
    ("actual_momentum", Double),
    ("actual_main_voltage", Double),
    ("actual_robot_voltage", Double),
    ("actual_robot_current", Double),
    ("actual_joint_voltage", Vector6d),
    ("standard_analog_input0", Double),
    ("standard_analog_input1", Double),
    ("standard_analog_output0", Double),
    ("standard_analog_output1", Double),
];

const INPUTS: &[(&str, FieldType)] = &[
    ("speed_slider_mask", Uint32),
    ("speed_slider_fraction", Double),
    ("standard_digital_output_mask", Uint8),
    ("standard_digital_output", Uint8),
    ("configurable_digital_output_mask", Uint8),
    ("configurable_digital_output", Uint8),
    ("standard_analog_output_mask", Uint8),
    ("standard_analog_output_type", Uint8),
    ("standard_analog_output_0", Double),
    ("standard_analog_output_1", Double),
    ("input_bit_registers0_to_31", Uint32),
    ("input_bit_registers32_to_63", Uint32),
    ("external_force_torque", Vector6d),
];

/// The type of output field `name` (what the controller sends), if it exists.
pub fn output_type(name: &str) -> Option<FieldType> {
    OUTPUTS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).or_else(|| register(name, "output_")).or_else(|| {
        // Input registers can be read back as outputs.
        register(name, "input_")
    })
}

/// The type of input field `name` (what a client writes), if it exists.
pub fn input_type(name: &str) -> Option<FieldType> {
    INPUTS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).or_else(|| register(name, "input_"))
}

/// `{prefix}int_register_N` / `{prefix}double_register_N` (N 0..47) and
/// `{prefix}bit_register_N` (N 64..127).
fn register(name: &str, prefix: &str) -> Option<FieldType> {
    let rest = name.strip_prefix(prefix)?;
    let index = |s: &str| s.parse::<u32>().ok().filter(|n| s == n.to_string());
    if let Some(n) = rest.strip_prefix("int_register_").and_then(index) {
        return (n < 48).then_some(Int32);
    }
    if let Some(n) = rest.strip_prefix("double_register_").and_then(index) {
        return (n < 48).then_some(Double);
    }
    if let Some(n) = rest.strip_prefix("bit_register_").and_then(index) {
        return (64..128).contains(&n).then_some(Bool);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registers_and_fields_have_the_official_types() {
        assert_eq!(output_type("actual_TCP_pose"), Some(Vector6d));
        assert_eq!(output_type("runtime_state"), Some(Uint32));
        assert_eq!(output_type("output_int_register_47"), Some(Int32));
        assert_eq!(output_type("output_int_register_48"), None);
        assert_eq!(output_type("output_int_register_07"), None);
        assert_eq!(output_type("input_double_register_24"), Some(Double));
        assert_eq!(input_type("input_bit_register_64"), Some(Bool));
        assert_eq!(input_type("input_bit_register_63"), None);
        assert_eq!(input_type("actual_q"), None, "outputs cannot be written");
    }
}
