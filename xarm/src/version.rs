//! The firmware version string (register 1) and the wire layouts each version selects
//! (docs/xarm-protocol.md §2, §3, §9). The client reads it first and picks layouts from it, as the
//! vendor SDK does.

use std::fmt;

use crate::ProtocolError;

/// A parsed version reply, e.g. `7,7,XI1303,AC1303,v2.6.0`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FirmwareVersion {
    /// Number of joints (5, 6, 7).
    pub axes: u8,
    /// Robot type code (7 = xArm 7, 9 = Lite 6, ...).
    pub robot_type: u8,
    /// Arm serial-number prefix.
    pub arm_sn: String,
    /// Control-box serial-number prefix.
    pub box_sn: String,
    /// (major, minor, revision).
    pub number: (u32, u32, u32),
}

impl FirmwareVersion {
    /// Parses the 40-byte NUL-padded reply (or any prefix of it holding the whole string).
    pub fn parse(payload: &[u8]) -> Result<Self, ProtocolError> {
        let end = payload
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(payload.len());
        let text = String::from_utf8_lossy(&payload[..end]).trim().to_string();
        let bad = || ProtocolError::BadVersion(text.clone());
        let parts: Vec<&str> = text.split(',').collect();
        if parts.len() != 5 {
            return Err(bad());
        }
        let axes: u8 = parts[0].trim().parse().map_err(|_| bad())?;
        let robot_type: u8 = parts[1].trim().parse().map_err(|_| bad())?;
        let v = parts[4].trim().strip_prefix('v').ok_or_else(bad)?;
        let nums: Vec<u32> = v
            .split('.')
            .map(|n| n.parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        if nums.len() != 3 || !(5..=7).contains(&axes) {
            return Err(bad());
        }
        Ok(FirmwareVersion {
            axes,
            robot_type,
            arm_sn: parts[2].trim().to_string(),
            box_sn: parts[3].trim().to_string(),
            number: (nums[0], nums[1], nums[2]),
        })
    }

    /// The 40-byte reply payload a controller sends for this version.
    pub fn to_payload(&self) -> [u8; 40] {
        let text = self.to_string();
        let mut out = [0u8; 40];
        let n = text.len().min(40);
        out[..n].copy_from_slice(&text.as_bytes()[..n]);
        out
    }

    fn at_least(&self, major: u32, minor: u32, rev: u32) -> bool {
        self.number >= (major, minor, rev)
    }

    /// Requests after the first use protocol id 3 (firmware ≥ 1.8.6).
    pub fn uses_protocol_3(&self) -> bool {
        self.at_least(1, 8, 6)
    }

    /// `set_mode` carries a second (detection flag) byte (firmware ≥ 1.10.0).
    pub fn set_mode_has_flag(&self) -> bool {
        self.at_least(1, 10, 0)
    }

    /// `move_line` uses the "common" layout: 10 floats and 3 flag bytes (firmware ≥ 1.11.100).
    pub fn move_line_common(&self) -> bool {
        self.at_least(1, 11, 100)
    }

    /// Feedback frames (register 254) exist (firmware ≥ 2.0.102).
    pub fn has_feedback(&self) -> bool {
        self.at_least(2, 0, 102)
    }

    /// +inf in a move_line axis means "keep the current value" (firmware ≥ 2.4.101).
    pub fn inf_keeps_axis(&self) -> bool {
        self.at_least(2, 4, 101)
    }
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (a, b, c) = self.number;
        write!(
            f,
            "{},{},{},{},v{a}.{b}.{c}",
            self.axes, self.robot_type, self.arm_sn, self.box_sn
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_gates() {
        let mut payload = [0u8; 40];
        payload[..24].copy_from_slice(b"7,7,XI1303,AC1303,v2.6.0");
        let v = FirmwareVersion::parse(&payload).unwrap();
        assert_eq!((v.axes, v.robot_type, v.number), (7, 7, (2, 6, 0)));
        assert!(
            v.uses_protocol_3() && v.move_line_common() && v.has_feedback() && v.inf_keeps_axis()
        );
        assert_eq!(v.to_payload(), payload);
        let old = FirmwareVersion::parse(b"6,6,XI1300,AC1300,v1.11.99").unwrap();
        assert!(old.uses_protocol_3() && old.set_mode_has_flag() && !old.move_line_common());
        let older = FirmwareVersion::parse(b"5,5,X,A,v1.8.5").unwrap();
        assert!(!older.uses_protocol_3() && !older.set_mode_has_flag());
    }

    #[test]
    fn junk_is_refused() {
        for bad in [
            &b""[..],
            b"hello",
            b"7,7,XI,AC,2.6.0",
            b"9,7,XI,AC,v2.6.0",
            b"7,7,XI,AC,v2.6",
            b"\xff\xfe,,,,",
        ] {
            assert!(FirmwareVersion::parse(bad).is_err(), "{bad:?}");
        }
    }
}
