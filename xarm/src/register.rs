//! Register (command code) numbers of the private protocol, and their names for logs and errors.

/// Firmware version string (40 bytes).
pub const GET_VERSION: u8 = 1;
/// Arm and control-box serial numbers.
pub const GET_ROBOT_SN: u8 = 2;
/// Enable or disable joints (8 = all); a system reset.
pub const MOTION_ENABLE: u8 = 11;
/// Set the state: 0 ready, 3 pause, 4 stop, 6 decelerated stop.
pub const SET_STATE: u8 = 12;
/// Read the state.
pub const GET_STATE: u8 = 13;
/// Queued command count.
pub const GET_CMDNUM: u8 = 14;
/// Error and warning codes.
pub const GET_ERROR_WARNING: u8 = 15;
/// Clear the error (a system reset).
pub const CLEAN_ERROR: u8 = 16;
/// Clear the warning.
pub const CLEAN_WARNING: u8 = 17;
/// Set the mode: 0 position, 1 servo, 4/5 velocity, ...
pub const SET_MODE: u8 = 19;
/// Linear move to a pose (two layouts, chosen by firmware version).
pub const MOVE_LINE: u8 = 21;
/// Joint move.
pub const MOVE_JOINT: u8 = 23;
/// Move home.
pub const MOVE_GOHOME: u8 = 25;
/// Servo streaming in joint space (mode 1).
pub const SERVO_J: u8 = 29;
/// Servo streaming in Cartesian space (mode 1).
pub const SERVO_CARTESIAN: u8 = 30;
/// Current TCP pose.
pub const GET_POSITION: u8 = 41;
/// Current joint angles.
pub const GET_JOINT_ANGLES: u8 = 42;
/// RS-485 Modbus-RTU pass-through (the gripper).
pub const RS485_RTU: u8 = 124;
/// Tool GPIO: write a 16-bit register (tool bus settings).
pub const TGPIO_WRITE: u8 = 127;
/// Tool GPIO: read a 16-bit register.
pub const TGPIO_READ: u8 = 128;
/// Choose which feedback frames this connection receives.
pub const SET_FEEDBACK_TYPE: u8 = 254;
/// Marks an unsolicited feedback frame (not a reply).
pub const FEEDBACK: u8 = 255;

/// The register's name as the vendor documents it, or "unknown".
pub fn name(register: u8) -> &'static str {
    match register {
        GET_VERSION => "get_version",
        GET_ROBOT_SN => "get_robot_sn",
        MOTION_ENABLE => "motion_enable",
        SET_STATE => "set_state",
        GET_STATE => "get_state",
        GET_CMDNUM => "get_cmdnum",
        GET_ERROR_WARNING => "get_err_warn_code",
        CLEAN_ERROR => "clean_error",
        CLEAN_WARNING => "clean_warn",
        SET_MODE => "set_mode",
        MOVE_LINE => "move_line",
        MOVE_JOINT => "move_joint",
        MOVE_GOHOME => "move_gohome",
        SERVO_J => "servo_j",
        SERVO_CARTESIAN => "servo_cartesian",
        GET_POSITION => "get_position",
        GET_JOINT_ANGLES => "get_joint_angles",
        RS485_RTU => "rs485_rtu",
        TGPIO_WRITE => "tgpio_write",
        TGPIO_READ => "tgpio_read",
        SET_FEEDBACK_TYPE => "set_feedback_type",
        FEEDBACK => "feedback",
        _ => "unknown",
    }
}
