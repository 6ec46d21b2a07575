//! Controller error and warning codes (report bytes 89/90, register 15) and what they mean, so an
//! error can say more than a number.

/// The meaning of a controller error code (docs/xarm-protocol.md §5), or `None` for codes it does
/// not name.
pub fn error_meaning(code: u8) -> Option<&'static str> {
    Some(match code {
        0 => "no error",
        1 => "emergency stop button pressed",
        2 => "emergency IO triggered",
        3 => "three-state switch emergency stop",
        10 => "servo error",
        11..=17 => "servo error on a joint (11 = joint 1 ... 17 = joint 7)",
        19 => "end-effector communication error (tool RS-485, e.g. the gripper)",
        21 => "kinematic error (no inverse kinematics solution or singularity)",
        22 => "self-collision predicted",
        23 => "joint angle exceeds its limit",
        24 => "speed exceeds its limit",
        25 => "planning error",
        28 => "end-module communication error",
        31 => "collision detected (abnormal current)",
        35 => "safety boundary reached",
        60 => "linear speed limit exceeded in servo mode",
        _ => return None,
    })
}

/// The meaning of a controller warning code (docs/xarm-protocol.md §5), or `None` for codes it does
/// not name.
pub fn warning_meaning(code: u8) -> Option<&'static str> {
    Some(match code {
        0 => "no warning",
        11 => "command cache full",
        12 => "parameter error",
        13 => "command code does not exist",
        14 => "no solution for the command or its parameters",
        15 => "Modbus command queue full",
        _ => return None,
    })
}

/// The meaning of a gripper error code (register 0x000F); the vendor names only their class.
pub fn gripper_error_meaning(code: u16) -> Option<&'static str> {
    match code {
        0 => Some("no error"),
        9 | 11 | 12 | 14 | 15 | 20 | 21 | 23 | 25 | 26 | 33 | 34 | 36 => {
            Some("gripper current, speed, position, EEPROM or driver fault")
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_codes_the_fault_tests_use_are_named() {
        for c in [21, 23, 31, 19] {
            assert!(error_meaning(c).is_some(), "{c}");
        }
        assert_eq!(error_meaning(14), error_meaning(11));
        assert_eq!(warning_meaning(13), Some("command code does not exist"));
        assert_eq!(error_meaning(99), None);
        assert!(gripper_error_meaning(9).is_some() && gripper_error_meaning(1).is_none());
    }
}
