//! The report streams (docs/xarm-protocol.md §4): 30001 "normal", 30002 "rich" (the SDK default),
//! 30003 "real" (100 Hz). Each frame starts with its total length as a big-endian u32; fields are
//! parsed by length, so frames from newer firmware with longer tails still parse (the tail is
//! ignored).

use crate::frame::{get_f32s, put_f32s};
use crate::ProtocolError;

/// The largest report frame accepted. Firmware 2.x sends 587 bytes on 30002; the limit leaves
/// room for growth while refusing garbage lengths.
pub const MAX_REPORT_LEN: usize = 4096;
/// Length of a 30003 frame without the force/torque block.
pub const REAL_LEN: usize = 87;
/// Length of a 30003 frame with the force/torque block.
pub const REAL_FT_LEN: usize = 135;
/// Length of the 30001 frame on old firmware (no gravity vector).
pub const NORMAL_OLD_LEN: usize = 133;
/// Length of the 30001 frame / the common part of 30002.
pub const NORMAL_LEN: usize = 145;
/// The 30002 frame length of firmware 2.x, which the simulated controller sends.
pub const RICH_LEN: usize = 587;

/// Splits one report frame off the front of `buf`: `Ok(None)` until it is complete.
pub fn split_report(buf: &[u8]) -> Result<Option<(&[u8], usize)>, ProtocolError> {
    if buf.len() < 4 {
        return Ok(None);
    }
    let length = u32::from_be_bytes([buf[0], buf[1], buf[2], buf[3]]) as usize;
    if length < REAL_LEN {
        return Err(ProtocolError::BadLength {
            what: "report frame",
            length,
            min: REAL_LEN,
        });
    }
    if length > MAX_REPORT_LEN {
        return Err(ProtocolError::Oversized {
            what: "report frame",
            length,
            max: MAX_REPORT_LEN,
        });
    }
    if buf.len() < length {
        return Ok(None);
    }
    Ok(Some((&buf[..length], length)))
}

/// What every report stream starts with.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmState {
    /// Controller state (1 moving, 2 ready, 3 paused, 4 stopped, 5 config changed, 6 decelerating).
    pub state: u8,
    /// Control mode (0 position, 1 servo, ...).
    pub mode: u8,
    /// Queued motion commands.
    pub cmd_count: u16,
    /// Actual joint angles, rad.
    pub joints: [f32; 7],
    /// Actual TCP pose: x, y, z in mm, roll, pitch, yaw in rad.
    pub pose: [f32; 6],
    /// Joint torques (or currents).
    pub torques: [f32; 7],
}

impl ArmState {
    fn parse(frame: &[u8], what: &'static str) -> Result<Self, ProtocolError> {
        if frame.len() < REAL_LEN {
            return Err(ProtocolError::Truncated {
                what,
                needed: REAL_LEN,
                got: frame.len(),
            });
        }
        let state = frame[4] & 0x0F;
        let mode = frame[4] >> 4;
        if state > 9 {
            return Err(ProtocolError::OutOfRange {
                field: "state",
                value: state.into(),
                range: "0..=9",
            });
        }
        if mode > 11 {
            return Err(ProtocolError::OutOfRange {
                field: "mode",
                value: mode.into(),
                range: "0..=11",
            });
        }
        Ok(ArmState {
            state,
            mode,
            cmd_count: u16::from_be_bytes([frame[5], frame[6]]),
            joints: get_f32s(frame, 7, what)?,
            pose: get_f32s(frame, 35, what)?,
            torques: get_f32s(frame, 59, what)?,
        })
    }

    fn encode_into(&self, out: &mut Vec<u8>) {
        out.push((self.mode << 4) | (self.state & 0x0F));
        out.extend_from_slice(&self.cmd_count.to_be_bytes());
        put_f32s(out, &self.joints);
        put_f32s(out, &self.pose);
        put_f32s(out, &self.torques);
    }
}

/// A 30003 frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RealReport {
    /// State, joints, pose, torques.
    pub arm: ArmState,
    /// Force/torque sensor, filtered and raw, when the frame carries it.
    pub force_torque: Option<([f32; 6], [f32; 6])>,
}

impl RealReport {
    /// Parses a whole frame (as returned by [`split_report`]).
    pub fn parse(frame: &[u8]) -> Result<Self, ProtocolError> {
        let arm = ArmState::parse(frame, "30003 report")?;
        let force_torque = if frame.len() >= REAL_FT_LEN {
            Some((
                get_f32s(frame, 87, "30003 report")?,
                get_f32s(frame, 111, "30003 report")?,
            ))
        } else {
            None
        };
        Ok(RealReport { arm, force_torque })
    }

    /// The frame's bytes (87, or 135 with force/torque).
    pub fn encode(&self) -> Vec<u8> {
        let len = if self.force_torque.is_some() {
            REAL_FT_LEN
        } else {
            REAL_LEN
        };
        let mut out = Vec::with_capacity(len);
        out.extend_from_slice(&(len as u32).to_be_bytes());
        self.arm.encode_into(&mut out);
        if let Some((filtered, raw)) = &self.force_torque {
            put_f32s(&mut out, filtered);
            put_f32s(&mut out, raw);
        }
        debug_assert_eq!(out.len(), len);
        out
    }
}

/// A 30001 frame, which is also the first 145 bytes of a 30002 frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NormalReport {
    /// State, joints, pose, torques.
    pub arm: ArmState,
    /// Motor brake bits (bit i = joint i+1).
    pub brake_mask: u8,
    /// Motor enable bits (bit i = joint i+1).
    pub enable_mask: u8,
    /// Controller error code (0 = none).
    pub error: u8,
    /// Controller warning code (0 = none).
    pub warning: u8,
    /// TCP offset, mm and rad.
    pub tcp_offset: [f32; 6],
    /// TCP payload: mass kg, centre of mass x, y, z mm.
    pub tcp_load: [f32; 4],
    /// Collision sensitivity 0–5.
    pub collision_sensitivity: u8,
    /// Teach sensitivity 0–5.
    pub teach_sensitivity: u8,
    /// Gravity direction (absent on old firmware).
    pub gravity: Option<[f32; 3]>,
}

impl NormalReport {
    /// Parses a 30001 frame or the common part of a 30002 frame.
    pub fn parse(frame: &[u8]) -> Result<Self, ProtocolError> {
        const WHAT: &str = "30001/30002 report";
        if frame.len() < NORMAL_OLD_LEN {
            return Err(ProtocolError::Truncated {
                what: WHAT,
                needed: NORMAL_OLD_LEN,
                got: frame.len(),
            });
        }
        let arm = ArmState::parse(frame, WHAT)?;
        for (field, v) in [
            ("collision sensitivity", frame[131]),
            ("teach sensitivity", frame[132]),
        ] {
            if v > 5 {
                return Err(ProtocolError::OutOfRange {
                    field,
                    value: v.into(),
                    range: "0..=5",
                });
            }
        }
        Ok(NormalReport {
            arm,
            brake_mask: frame[87],
            enable_mask: frame[88],
            error: frame[89],
            warning: frame[90],
            tcp_offset: get_f32s(frame, 91, WHAT)?,
            tcp_load: get_f32s(frame, 115, WHAT)?,
            collision_sensitivity: frame[131],
            teach_sensitivity: frame[132],
            gravity: if frame.len() >= NORMAL_LEN {
                Some(get_f32s(frame, 133, WHAT)?)
            } else {
                None
            },
        })
    }

    fn encode_into(&self, out: &mut Vec<u8>) {
        self.arm.encode_into(out);
        out.extend_from_slice(&[self.brake_mask, self.enable_mask, self.error, self.warning]);
        put_f32s(out, &self.tcp_offset);
        put_f32s(out, &self.tcp_load);
        out.extend_from_slice(&[self.collision_sensitivity, self.teach_sensitivity]);
        put_f32s(out, &self.gravity.unwrap_or([0.0, 0.0, -1.0]));
    }
}

/// A 30002 frame: the normal report plus the fields fowm uses from the rich tail. Each tail
/// field is `None` when the frame is too short to hold it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RichReport {
    /// The common part.
    pub normal: NormalReport,
    /// Robot type code (byte 145).
    pub robot_type: Option<u8>,
    /// Number of joints (byte 146).
    pub axes: Option<u8>,
    /// Firmware version text (bytes 151–180).
    pub firmware: Option<String>,
    /// Joint temperatures in °C (bytes 245–251).
    pub temperatures: Option<[i8; 7]>,
    /// The controller says it drives a simulated robot (byte 314); the SDK then skips enabling.
    pub simulation_robot: Option<bool>,
}

impl RichReport {
    /// Parses a whole 30002 frame.
    pub fn parse(frame: &[u8]) -> Result<Self, ProtocolError> {
        let normal = NormalReport::parse(frame)?;
        let byte = |at: usize| frame.get(at).copied();
        let firmware = (frame.len() >= 181).then(|| {
            let raw = &frame[151..181];
            let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
            String::from_utf8_lossy(&raw[..end]).into_owned()
        });
        let temperatures = (frame.len() >= 252).then(|| {
            let mut t = [0i8; 7];
            for (i, v) in t.iter_mut().enumerate() {
                *v = frame[245 + i] as i8;
            }
            t
        });
        Ok(RichReport {
            normal,
            robot_type: byte(145),
            axes: byte(146),
            firmware,
            temperatures,
            simulation_robot: byte(314).map(|b| b != 0),
        })
    }

    /// A full 587-byte frame as firmware 2.x sends it; fields fowm does not model are zero.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(RICH_LEN);
        out.extend_from_slice(&(RICH_LEN as u32).to_be_bytes());
        self.normal.encode_into(&mut out);
        out.resize(RICH_LEN, 0);
        out[145] = self.robot_type.unwrap_or(0);
        out[146] = self.axes.unwrap_or(0);
        out[147] = 0xAA; // master id
        out[148] = 0x55; // slave id
        if let Some(fw) = &self.firmware {
            let n = fw.len().min(30);
            out[151..151 + n].copy_from_slice(&fw.as_bytes()[..n]);
        }
        if let Some(t) = self.temperatures {
            for (i, v) in t.iter().enumerate() {
                out[245 + i] = *v as u8;
            }
        }
        out[314] = u8::from(self.simulation_robot.unwrap_or(false));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> ArmState {
        ArmState {
            state: 2,
            mode: 1,
            cmd_count: 3,
            joints: [0.1, -0.2, 0.3, 1.0, 0.0, 0.5, -1.5],
            pose: [300.0, 0.0, 200.0, 2.5, 0.0, 0.0],
            torques: [0.0; 7],
        }
    }

    #[test]
    fn real_round_trips_with_and_without_force_torque() {
        for ft in [None, Some(([1.0; 6], [2.0; 6]))] {
            let r = RealReport {
                arm: arm(),
                force_torque: ft,
            };
            let bytes = r.encode();
            assert_eq!(bytes.len(), if ft.is_some() { 135 } else { 87 });
            let (frame, used) = split_report(&bytes).unwrap().unwrap();
            assert_eq!(used, bytes.len());
            assert_eq!(RealReport::parse(frame).unwrap(), r);
        }
    }

    #[test]
    fn rich_parses_by_length() {
        let rich = RichReport {
            normal: NormalReport {
                arm: arm(),
                enable_mask: 0x7F,
                collision_sensitivity: 3,
                teach_sensitivity: 3,
                gravity: Some([0.0, 0.0, -1.0]),
                ..Default::default()
            },
            robot_type: Some(7),
            axes: Some(7),
            firmware: Some("v2.6.0".into()),
            temperatures: Some([30, 31, 32, 33, 34, 35, 36]),
            simulation_robot: Some(false),
        };
        let full = rich.encode();
        assert_eq!(full.len(), RICH_LEN);
        assert_eq!(RichReport::parse(&full).unwrap(), rich);
        // Each length threshold: shorter frames lose exactly the fields beyond them.
        let cut = |n: usize| {
            let mut f = full[..n].to_vec();
            f[..4].copy_from_slice(&(n as u32).to_be_bytes());
            RichReport::parse(&f).unwrap()
        };
        let r = cut(133);
        assert_eq!((r.normal.gravity, r.robot_type), (None, None));
        let r = cut(145);
        assert!(r.normal.gravity.is_some() && r.robot_type.is_none());
        let r = cut(147);
        assert_eq!(
            (r.robot_type, r.axes, r.firmware.clone()),
            (Some(7), Some(7), None)
        );
        let r = cut(245);
        assert_eq!(r.firmware.as_deref(), Some("v2.6.0"));
        assert_eq!(r.temperatures, None);
        let r = cut(252);
        assert_eq!(r.temperatures, Some([30, 31, 32, 33, 34, 35, 36]));
        assert_eq!(r.simulation_robot, None);
        assert_eq!(cut(315).simulation_robot, Some(false));
        // A longer frame from newer firmware: the tail is ignored.
        let mut longer = full.clone();
        longer.extend_from_slice(&[9; 100]);
        longer[..4].copy_from_slice(&((RICH_LEN + 100) as u32).to_be_bytes());
        assert_eq!(RichReport::parse(&longer).unwrap(), rich);
    }

    #[test]
    fn bad_frames_are_errors_not_panics() {
        let good = RealReport {
            arm: arm(),
            force_torque: None,
        }
        .encode();
        assert_eq!(
            split_report(&good[..50]).unwrap(),
            None,
            "incomplete: wait for more"
        );
        let mut short = good.clone();
        short[..4].copy_from_slice(&10u32.to_be_bytes());
        assert!(matches!(
            split_report(&short),
            Err(ProtocolError::BadLength { .. })
        ));
        let mut huge = good.clone();
        huge[..4].copy_from_slice(&100_000u32.to_be_bytes());
        assert!(matches!(
            split_report(&huge),
            Err(ProtocolError::Oversized { .. })
        ));
        let mut bad_state = good.clone();
        bad_state[4] = 0x0C;
        assert!(matches!(
            RealReport::parse(&bad_state),
            Err(ProtocolError::OutOfRange { field: "state", .. })
        ));
        assert!(matches!(
            NormalReport::parse(&good),
            Err(ProtocolError::Truncated { .. })
        ));
        let mut rich = RichReport::default().encode();
        rich[131] = 9;
        assert!(matches!(
            RichReport::parse(&rich),
            Err(ProtocolError::OutOfRange { .. })
        ));
        assert!(RealReport::parse(&[0u8; 3]).is_err());
    }
}
