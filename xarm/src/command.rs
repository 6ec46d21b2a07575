//! Typed commands and their parameter layouts (docs/xarm-protocol.md §3). `encode` picks the layout
//! the firmware version calls for; `decode` reads any layout a client may send, keyed off the
//! parameter length (the simulated controller must accept both the old and the new `move_line`).
//!
//! Units on the wire: mm, rad, mm/s, mm/s², rad/s, rad/s².

use crate::frame::{get_f32s, put_f32s};
use crate::register as reg;
use crate::{FirmwareVersion, ProtocolError};

/// Values of `set_state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetState {
    /// 0: start / ready for motion.
    Ready,
    /// 3: pause.
    Pause,
    /// 4: stop (what emergency stop sends).
    Stop,
    /// 6: decelerated stop.
    DeceleratedStop,
}

impl TargetState {
    fn code(self) -> u8 {
        match self {
            TargetState::Ready => 0,
            TargetState::Pause => 3,
            TargetState::Stop => 4,
            TargetState::DeceleratedStop => 6,
        }
    }

    fn from_code(c: u8) -> Result<Self, ProtocolError> {
        Ok(match c {
            0 => TargetState::Ready,
            3 => TargetState::Pause,
            4 => TargetState::Stop,
            6 => TargetState::DeceleratedStop,
            v => {
                return Err(ProtocolError::OutOfRange {
                    field: "set_state value",
                    value: v.into(),
                    range: "0, 3, 4, 6",
                })
            }
        })
    }
}

/// A command the client sends (the subset a data-collection and RL client needs).
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Register 1.
    GetVersion,
    /// Register 11: joint 1–7, or 8 for all.
    MotionEnable {
        /// Joint number, 8 = all.
        joint: u8,
        /// Enable or disable.
        enable: bool,
    },
    /// Register 12.
    SetState(TargetState),
    /// Register 13.
    GetState,
    /// Register 14.
    GetCmdNum,
    /// Register 15.
    GetErrorWarning,
    /// Register 16.
    CleanError,
    /// Register 17.
    CleanWarning,
    /// Register 19: 0 position, 1 servo, 4 joint velocity, 5 Cartesian velocity, ...
    SetMode(u8),
    /// Register 21: linear move to `pose` (x, y, z mm; roll, pitch, yaw rad).
    MoveLine {
        /// Target pose.
        pose: [f32; 6],
        /// mm/s.
        speed: f32,
        /// mm/s².
        acc: f32,
        /// Motion time (0 = from speed).
        mvtime: f32,
        /// Blend radius (−1 = none); only in the common layout.
        radius: f32,
    },
    /// Register 23: joint move (always 7 joints; unused ones 0).
    MoveJoint {
        /// Target joint angles, rad.
        joints: [f32; 7],
        /// rad/s.
        speed: f32,
        /// rad/s².
        acc: f32,
        /// Motion time.
        mvtime: f32,
    },
    /// Register 30: one servo step in Cartesian space (mode 1).
    ServoCartesian {
        /// Target pose.
        pose: [f32; 6],
        /// mm/s.
        speed: f32,
        /// mm/s².
        acc: f32,
        /// Tool coordinates instead of base.
        tool_coord: bool,
    },
    /// Register 41.
    GetPosition,
    /// Register 42.
    GetJointAngles,
    /// Register 124: Modbus-RTU pass-through without CRC (`host` 9 = tool RS-485).
    Rs485 {
        /// Host id.
        host: u8,
        /// The RTU frame without CRC (slave id, function code, data).
        rtu: Vec<u8>,
    },
    /// Register 128: read a tool GPIO 16-bit register.
    TgpioRead {
        /// Register address.
        addr: u16,
    },
    /// Register 127: write a tool GPIO register.
    TgpioWrite {
        /// Register address.
        addr: u16,
        /// Value (sent as f32).
        value: f32,
    },
    /// Register 254: feedback frames wanted (bitmask).
    SetFeedbackType(u8),
}

impl Command {
    /// Register and parameter bytes, in the layout `fw` calls for (the newest when unknown, which
    /// only happens for `GetVersion`, always sent first).
    pub fn encode(&self, fw: Option<&FirmwareVersion>) -> (u8, Vec<u8>) {
        let common = fw.is_none_or(|v| v.move_line_common());
        let mode_flag = fw.is_none_or(|v| v.set_mode_has_flag());
        let mut p = Vec::new();
        let r = match self {
            Command::GetVersion => reg::GET_VERSION,
            Command::MotionEnable { joint, enable } => {
                p.extend_from_slice(&[*joint, u8::from(*enable)]);
                reg::MOTION_ENABLE
            }
            Command::SetState(s) => {
                p.push(s.code());
                reg::SET_STATE
            }
            Command::GetState => reg::GET_STATE,
            Command::GetCmdNum => reg::GET_CMDNUM,
            Command::GetErrorWarning => reg::GET_ERROR_WARNING,
            Command::CleanError => reg::CLEAN_ERROR,
            Command::CleanWarning => reg::CLEAN_WARNING,
            Command::SetMode(m) => {
                p.push(*m);
                if mode_flag {
                    p.push(0);
                }
                reg::SET_MODE
            }
            Command::MoveLine {
                pose,
                speed,
                acc,
                mvtime,
                radius,
            } => {
                put_f32s(&mut p, pose);
                put_f32s(&mut p, &[*speed, *acc, *mvtime]);
                if common {
                    put_f32s(&mut p, &[*radius]);
                    // base coordinates, roll/pitch/yaw, execute (no only-check)
                    p.extend_from_slice(&[0, 0, 0]);
                }
                reg::MOVE_LINE
            }
            Command::MoveJoint {
                joints,
                speed,
                acc,
                mvtime,
            } => {
                put_f32s(&mut p, joints);
                put_f32s(&mut p, &[*speed, *acc, *mvtime]);
                reg::MOVE_JOINT
            }
            Command::ServoCartesian {
                pose,
                speed,
                acc,
                tool_coord,
            } => {
                put_f32s(&mut p, pose);
                put_f32s(&mut p, &[*speed, *acc, f32::from(u8::from(*tool_coord))]);
                reg::SERVO_CARTESIAN
            }
            Command::GetPosition => reg::GET_POSITION,
            Command::GetJointAngles => reg::GET_JOINT_ANGLES,
            Command::Rs485 { host, rtu } => {
                p.push(*host);
                p.extend_from_slice(rtu);
                reg::RS485_RTU
            }
            Command::TgpioRead { addr } => {
                p.push(9);
                p.extend_from_slice(&addr.to_be_bytes());
                reg::TGPIO_READ
            }
            Command::TgpioWrite { addr, value } => {
                p.push(9);
                p.extend_from_slice(&addr.to_be_bytes());
                put_f32s(&mut p, &[*value]);
                reg::TGPIO_WRITE
            }
            Command::SetFeedbackType(t) => {
                p.push(*t);
                reg::SET_FEEDBACK_TYPE
            }
        };
        (r, p)
    }

    /// Reads a command from its register and parameters, accepting every layout
    /// docs/xarm-protocol.md §3 lists. `Ok(None)` for a register this implementation does not model
    /// (the controller answers those with warning 13).
    pub fn decode(register: u8, p: &[u8]) -> Result<Option<Self>, ProtocolError> {
        let need = |n: usize, what: &'static str| {
            if p.len() < n {
                Err(ProtocolError::Truncated {
                    what,
                    needed: n,
                    got: p.len(),
                })
            } else {
                Ok(())
            }
        };
        Ok(Some(match register {
            reg::GET_VERSION => Command::GetVersion,
            reg::MOTION_ENABLE => {
                need(2, "motion_enable")?;
                Command::MotionEnable {
                    joint: p[0],
                    enable: p[1] != 0,
                }
            }
            reg::SET_STATE => {
                need(1, "set_state")?;
                Command::SetState(TargetState::from_code(p[0])?)
            }
            reg::GET_STATE => Command::GetState,
            reg::GET_CMDNUM => Command::GetCmdNum,
            reg::GET_ERROR_WARNING => Command::GetErrorWarning,
            reg::CLEAN_ERROR => Command::CleanError,
            reg::CLEAN_WARNING => Command::CleanWarning,
            reg::SET_MODE => {
                need(1, "set_mode")?;
                Command::SetMode(p[0])
            }
            reg::MOVE_LINE => {
                let f: [f32; 9] = get_f32s(p, 0, "move_line")?;
                // 36 (old), 37/38 (old + check bytes), 43/44 (common: + radius + 3/4 flags).
                let radius = match p.len() {
                    36..=38 => -1.0,
                    43 | 44 => get_f32s::<1>(p, 36, "move_line")?[0],
                    n => {
                        return Err(ProtocolError::OutOfRange {
                            field: "move_line parameter bytes",
                            value: n as i64,
                            range: "36, 37, 38, 43 or 44",
                        })
                    }
                };
                Command::MoveLine {
                    pose: [f[0], f[1], f[2], f[3], f[4], f[5]],
                    speed: f[6],
                    acc: f[7],
                    mvtime: f[8],
                    radius,
                }
            }
            reg::MOVE_JOINT => {
                let f: [f32; 10] = get_f32s(p, 0, "move_joint")?;
                Command::MoveJoint {
                    joints: [f[0], f[1], f[2], f[3], f[4], f[5], f[6]],
                    speed: f[7],
                    acc: f[8],
                    mvtime: f[9],
                }
            }
            reg::SERVO_CARTESIAN => {
                let f: [f32; 9] = get_f32s(p, 0, "servo_cartesian")?;
                Command::ServoCartesian {
                    pose: [f[0], f[1], f[2], f[3], f[4], f[5]],
                    speed: f[6],
                    acc: f[7],
                    tool_coord: f[8] != 0.0,
                }
            }
            reg::GET_POSITION => Command::GetPosition,
            reg::GET_JOINT_ANGLES => Command::GetJointAngles,
            reg::RS485_RTU => {
                need(1, "rs485 pass-through")?;
                Command::Rs485 {
                    host: p[0],
                    rtu: p[1..].to_vec(),
                }
            }
            reg::TGPIO_READ => {
                need(3, "tgpio read")?;
                Command::TgpioRead {
                    addr: u16::from_be_bytes([p[1], p[2]]),
                }
            }
            reg::TGPIO_WRITE => {
                need(7, "tgpio write")?;
                Command::TgpioWrite {
                    addr: u16::from_be_bytes([p[1], p[2]]),
                    value: get_f32s::<1>(p, 3, "tgpio write")?[0],
                }
            }
            reg::SET_FEEDBACK_TYPE => {
                need(1, "set_feedback_type")?;
                Command::SetFeedbackType(p[0])
            }
            _ => return Ok(None),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Request;

    fn v(s: &str) -> FirmwareVersion {
        FirmwareVersion::parse(s.as_bytes()).unwrap()
    }

    /// The length fields the vendor SDK sends, as observed on the wire (docs/xarm-protocol.md §3).
    #[test]
    fn length_fields_match_the_sdk() {
        let fw = v("7,7,XI1303,AC1303,v2.6.0");
        let len = |c: Command| {
            let (register, params) = c.encode(Some(&fw));
            let bytes = Request {
                tid: 1,
                protocol: 3,
                register,
                params,
            }
            .encode();
            u16::from_be_bytes([bytes[4], bytes[5]])
        };
        assert_eq!(
            len(Command::MotionEnable {
                joint: 8,
                enable: true
            }),
            0x03
        );
        assert_eq!(len(Command::SetState(TargetState::Ready)), 0x02);
        assert_eq!(len(Command::SetMode(0)), 0x03);
        let pose = [300.0, 0.0, 200.0, 3.0, 0.0, 0.0];
        assert_eq!(
            len(Command::MoveLine {
                pose,
                speed: 100.0,
                acc: 2000.0,
                mvtime: 0.0,
                radius: -1.0
            }),
            0x2C
        );
        assert_eq!(
            len(Command::ServoCartesian {
                pose,
                speed: 100.0,
                acc: 2000.0,
                tool_coord: false
            }),
            0x25
        );
        assert_eq!(len(Command::GetPosition), 0x01);
    }

    #[test]
    fn every_layout_round_trips() {
        let pose = [300.0, -20.0, 200.0, 3.1, 0.1, -0.2];
        let cmds = [
            Command::GetVersion,
            Command::MotionEnable {
                joint: 8,
                enable: true,
            },
            Command::SetState(TargetState::Stop),
            Command::SetMode(1),
            Command::MoveLine {
                pose,
                speed: 50.0,
                acc: 500.0,
                mvtime: 0.0,
                radius: 5.0,
            },
            Command::MoveJoint {
                joints: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
                speed: 0.3,
                acc: 5.0,
                mvtime: 0.0,
            },
            Command::ServoCartesian {
                pose,
                speed: 100.0,
                acc: 2000.0,
                tool_coord: true,
            },
            Command::Rs485 {
                host: 9,
                rtu: vec![8, 3, 7, 2, 0, 2],
            },
            Command::TgpioRead { addr: 0x0A0B },
            Command::TgpioWrite {
                addr: 0x1A0B,
                value: 11.0,
            },
            Command::SetFeedbackType(2),
        ];
        for c in cmds {
            let (r, p) = c.encode(None);
            assert_eq!(Command::decode(r, &p).unwrap(), Some(c));
        }
        // The old move_line layout has no radius: it reads back as "no blend".
        let old = v("6,6,XI1300,AC1300,v1.10.0");
        let (r, p) = Command::MoveLine {
            pose,
            speed: 50.0,
            acc: 500.0,
            mvtime: 0.0,
            radius: 5.0,
        }
        .encode(Some(&old));
        assert_eq!(p.len(), 36);
        match Command::decode(r, &p).unwrap() {
            Some(Command::MoveLine { radius, .. }) => assert_eq!(radius, -1.0),
            other => panic!("{other:?}"),
        }
        let (_, p) = Command::SetMode(1).encode(Some(&v("6,6,X,A,v1.9.0")));
        assert_eq!(p, [1], "no detection flag before 1.10.0");
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(Command::decode(reg::MOVE_LINE, &[0; 40]).is_err());
        assert!(Command::decode(reg::MOVE_LINE, &[0; 20]).is_err());
        assert!(Command::decode(reg::SET_STATE, &[9]).is_err());
        assert!(Command::decode(reg::MOTION_ENABLE, &[8]).is_err());
        assert_eq!(Command::decode(200, &[]).unwrap(), None);
    }
}
