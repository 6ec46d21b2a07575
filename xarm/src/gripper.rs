//! The xArm Gripper on the tool RS-485 bus (Modbus slave 8), reached through register 124
//! (docs/xarm-protocol.md §6): Modbus-RTU frames without CRC (the controller adds it). Register
//! data is big-endian; 32-bit values span two registers, high word first.

use crate::ProtocolError;

/// Host id of the tool RS-485 bus in register-124 parameters.
pub const TOOL_HOST: u8 = 9;
/// Modbus slave id of the gripper.
pub const SLAVE: u8 = 8;
/// Modbus function: read holding registers.
pub const READ_HOLDING: u8 = 0x03;
/// Modbus function: write multiple registers.
pub const WRITE_MULTIPLE: u8 = 0x10;

/// Status (bits 0–1: 0 stopped, 1 moving, 2 gripped).
pub const REG_STATUS: u16 = 0x0000;
/// Error code (0 = ok).
pub const REG_ERROR: u16 = 0x000F;
/// Enable (1) / disable (0).
pub const REG_ENABLE: u16 = 0x0100;
/// Mode (0 = position).
pub const REG_MODE: u16 = 0x0101;
/// Reset the error (write 1).
pub const REG_RESET_ERROR: u16 = 0x0109;
/// Position speed, r/min.
pub const REG_SPEED: u16 = 0x0303;
/// Target position, pulses (two registers).
pub const REG_TARGET: u16 = 0x0700;
/// Current position, pulses (two registers).
pub const REG_POSITION: u16 = 0x0702;

/// Fully closed, in pulses.
pub const CLOSED: i32 = 0;
/// Fully open, in pulses.
pub const OPEN: i32 = 850;

/// The RTU frame (slave, function, data) that writes `values` starting at `addr`.
pub fn write_registers(addr: u16, values: &[u16]) -> Vec<u8> {
    let mut out = vec![SLAVE, WRITE_MULTIPLE];
    out.extend_from_slice(&addr.to_be_bytes());
    out.extend_from_slice(&(values.len() as u16).to_be_bytes());
    out.push((values.len() * 2) as u8);
    for v in values {
        out.extend_from_slice(&v.to_be_bytes());
    }
    out
}

/// The RTU frame that writes a signed 32-bit value (two registers, high word first).
pub fn write_i32(addr: u16, value: i32) -> Vec<u8> {
    let v = value as u32;
    write_registers(addr, &[(v >> 16) as u16, v as u16])
}

/// The RTU frame that reads `count` registers from `addr`.
pub fn read_registers(addr: u16, count: u16) -> Vec<u8> {
    let mut out = vec![SLAVE, READ_HOLDING];
    out.extend_from_slice(&addr.to_be_bytes());
    out.extend_from_slice(&count.to_be_bytes());
    out
}

/// The register values of a read reply (`slave, 0x03, byte count, data...`).
pub fn parse_read_reply(rtu: &[u8]) -> Result<Vec<u16>, ProtocolError> {
    const WHAT: &str = "gripper read reply";
    if rtu.len() < 3 {
        return Err(ProtocolError::Truncated {
            what: WHAT,
            needed: 3,
            got: rtu.len(),
        });
    }
    if rtu[1] != READ_HOLDING {
        return Err(ProtocolError::OutOfRange {
            field: "gripper reply function code",
            value: rtu[1].into(),
            range: "3 (a Modbus exception sets bit 7)",
        });
    }
    let n = rtu[2] as usize;
    if !n.is_multiple_of(2) || rtu.len() < 3 + n {
        return Err(ProtocolError::Truncated {
            what: WHAT,
            needed: 3 + n,
            got: rtu.len(),
        });
    }
    Ok(rtu[3..3 + n]
        .chunks(2)
        .map(|c| u16::from_be_bytes([c[0], c[1]]))
        .collect())
}

/// Joins two registers, high word first, into a signed 32-bit value.
pub fn join_i32(words: &[u16]) -> Result<i32, ProtocolError> {
    match words {
        [hi, lo, ..] => Ok((((*hi as u32) << 16) | *lo as u32) as i32),
        _ => Err(ProtocolError::Truncated {
            what: "32-bit gripper value",
            needed: 2,
            got: words.len(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_examples() {
        // set_gripper_position(400): params after the host id.
        assert_eq!(
            write_i32(REG_TARGET, 400),
            [0x08, 0x10, 0x07, 0x00, 0x00, 0x02, 0x04, 0x00, 0x00, 0x01, 0x90]
        );
        assert_eq!(
            read_registers(REG_POSITION, 2),
            [0x08, 0x03, 0x07, 0x02, 0x00, 0x02]
        );
        let words = parse_read_reply(&[0x08, 0x03, 0x04, 0x00, 0x00, 0x01, 0x90]).unwrap();
        assert_eq!(join_i32(&words).unwrap(), 400);
        assert_eq!(
            join_i32(&parse_read_reply(&[8, 3, 4, 0xFF, 0xFF, 0xFF, 0xFB]).unwrap()).unwrap(),
            -5
        );
    }

    #[test]
    fn bad_replies_are_errors() {
        assert!(parse_read_reply(&[8, 3]).is_err());
        assert!(parse_read_reply(&[8, 0x83, 2]).is_err());
        assert!(parse_read_reply(&[8, 3, 4, 0, 0]).is_err());
        assert!(parse_read_reply(&[8, 3, 3, 0, 0, 0]).is_err());
        assert!(join_i32(&[1]).is_err());
    }
}
