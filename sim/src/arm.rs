//! The simulated arm behind the controller: the state machine of docs/xarm-protocol.md §5 and §9, a
//! kinematic end-effector that moves in straight lines at the commanded speed, and the gripper.
//! Time is passed in explicitly, so the model is deterministic under test.

use std::collections::VecDeque;

use fowm_xarm::command::{Command, TargetState};
use fowm_xarm::frame::put_f32s;
use fowm_xarm::gripper;
use fowm_xarm::report::{ArmState, NormalReport, RealReport, RichReport};
use fowm_xarm::{FirmwareVersion, Status};

/// How far from the base (mm) the simulated arm can reach before a kinematic error (21).
pub const REACH_MM: f32 = 700.0;
/// The pose the arm starts in: above the paper's workspace, gripper pointing down.
pub const START_POSE: [f32; 6] = [350.0, 0.0, 250.0, std::f32::consts::PI, 0.0, 0.0];
/// Gripper travel per second at speed 1500 r/min, in pulses (full travel in about 0.6 s).
const GRIPPER_PULSES_PER_S_AT_1500: f32 = 1500.0;

/// Controller states (docs/xarm-protocol.md §5).
pub mod state {
    /// Moving.
    pub const MOVING: u8 = 1;
    /// Ready / idle.
    pub const READY: u8 = 2;
    /// Paused.
    pub const PAUSED: u8 = 3;
    /// Stopped (power-up, errors); rejects motion until set_state(0).
    pub const STOPPED: u8 = 4;
    /// Mode or configuration changed; rejects motion until set_state(0).
    pub const CONFIG_CHANGED: u8 = 5;
}

/// A reply's status byte and payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// Status byte.
    pub status: Status,
    /// Payload.
    pub payload: Vec<u8>,
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    target: [f32; 6],
    speed: f32,
}

/// The simulated arm.
#[derive(Debug, Clone)]
pub struct Arm {
    version: FirmwareVersion,
    state: u8,
    mode: u8,
    enabled: bool,
    error: u8,
    warning: u8,
    pose: [f32; 6],
    queue: VecDeque<Segment>,
    gripper_enabled: bool,
    gripper_speed: u16,
    gripper_target: f32,
    gripper_position: f32,
    gripper_error: u8,
    /// Raise this error on the next motion command (fault injection).
    pub error_on_motion: u8,
}

impl Arm {
    /// A powered-up arm: stopped, motors disabled, at [`START_POSE`], gripper open.
    pub fn new(version: FirmwareVersion) -> Self {
        Arm {
            version,
            state: state::STOPPED,
            mode: 0,
            enabled: false,
            error: 0,
            warning: 0,
            pose: START_POSE,
            queue: VecDeque::new(),
            gripper_enabled: false,
            gripper_speed: 1500,
            gripper_target: gripper::OPEN as f32,
            gripper_position: gripper::OPEN as f32,
            gripper_error: 0,
            error_on_motion: 0,
        }
    }

    /// Controller state.
    pub fn state(&self) -> u8 {
        self.state
    }

    /// Current pose.
    pub fn pose(&self) -> [f32; 6] {
        self.pose
    }

    /// Current error code.
    pub fn error(&self) -> u8 {
        self.error
    }

    /// Gripper position, pulses.
    pub fn gripper_position(&self) -> f32 {
        self.gripper_position
    }

    /// Puts the arm at `pose` and the gripper at `pulses` (target and position), as a scene's start
    /// state requires; the queue is emptied.
    pub fn place(&mut self, pose: [f32; 6], pulses: f32) {
        self.pose = pose;
        self.queue.clear();
        self.gripper_target = pulses;
        self.gripper_position = pulses;
    }

    /// Keeps the gripper from closing past `pulses`: the fingers stall on a held object.
    pub fn stall_gripper_at(&mut self, pulses: f32) {
        if self.gripper_position < pulses {
            self.gripper_position = pulses;
        }
    }

    /// Sets the gripper error code (fault injection).
    pub fn set_gripper_error(&mut self, code: u8) {
        self.gripper_error = code;
    }

    /// Moves time forward by `dt` seconds.
    pub fn advance(&mut self, dt: f32) {
        let mut left = dt;
        while left > 0.0 && self.state == state::MOVING {
            let Some(seg) = self.queue.front().copied() else {
                self.state = state::READY;
                break;
            };
            let d: Vec<f32> = (0..3).map(|i| seg.target[i] - self.pose[i]).collect();
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let can = seg.speed * left;
            if can >= dist {
                self.pose = seg.target;
                left -= if seg.speed > 0.0 {
                    dist / seg.speed
                } else {
                    left
                };
                self.queue.pop_front();
                if self.queue.is_empty() {
                    self.state = state::READY;
                }
            } else {
                for (i, di) in d.iter().enumerate() {
                    self.pose[i] += di / dist * can;
                }
                left = 0.0;
            }
        }
        let rate = GRIPPER_PULSES_PER_S_AT_1500 * self.gripper_speed as f32 / 1500.0;
        if self.gripper_enabled && self.gripper_error == 0 {
            let d = self.gripper_target - self.gripper_position;
            let step = (rate * dt).min(d.abs());
            self.gripper_position += step * d.signum();
        }
    }

    fn raise(&mut self, error: u8) {
        self.error = error;
        self.state = state::STOPPED;
        self.queue.clear();
    }

    fn status(&self, refused_motion: bool) -> Status {
        let mut s = 0;
        if self.error != 0 {
            s |= Status::ERROR;
        }
        if self.warning != 0 {
            s |= Status::WARNING;
        }
        if refused_motion {
            s |= Status::CANNOT_MOVE;
        }
        Status(s)
    }

    fn reply(&self, payload: Vec<u8>) -> Reply {
        Reply {
            status: self.status(false),
            payload,
        }
    }

    fn can_move(&self, mode: u8) -> bool {
        self.enabled
            && self.error == 0
            && self.mode == mode
            && matches!(self.state, state::READY | state::MOVING)
    }

    /// Pseudo joint angles for the current pose (the sim has no arm geometry, only a consistent
    /// mapping so that joint reads change with the pose).
    pub fn joints(&self) -> [f32; 7] {
        let [x, y, z, roll, pitch, yaw] = self.pose;
        let r = (x * x + y * y).sqrt();
        [
            y.atan2(x),
            (r / REACH_MM).clamp(-1.0, 1.0).asin(),
            0.0,
            (z / REACH_MM).clamp(-1.0, 1.0).acos(),
            roll - std::f32::consts::PI,
            pitch,
            yaw,
        ]
    }

    /// Handles one command from a client; `None` is a register the model does not know (or
    /// parameters that do not parse).
    pub fn handle(&mut self, cmd: Option<Command>) -> Reply {
        let Some(cmd) = cmd else {
            // Unknown command code: warning 13, our choice, docs/xarm-protocol.md §9.
            self.warning = 13;
            return self.reply(Vec::new());
        };
        match cmd {
            Command::GetVersion => self.reply(self.version.to_payload().to_vec()),
            Command::MotionEnable { joint, enable } => {
                if joint == 8 || (1..=7).contains(&joint) {
                    self.enabled = enable;
                }
                self.queue.clear();
                self.state = state::STOPPED;
                self.reply(Vec::new())
            }
            Command::SetState(t) => {
                match t {
                    TargetState::Ready => {
                        if self.enabled && self.error == 0 {
                            self.state = if self.queue.is_empty() {
                                state::READY
                            } else {
                                state::MOVING
                            };
                        }
                    }
                    TargetState::Pause => {
                        if self.state == state::MOVING {
                            self.state = state::PAUSED;
                        }
                    }
                    TargetState::Stop | TargetState::DeceleratedStop => {
                        self.queue.clear();
                        self.state = state::STOPPED;
                    }
                }
                self.reply(Vec::new())
            }
            Command::GetState => self.reply(vec![self.state]),
            Command::GetCmdNum => self.reply((self.queue.len() as u16).to_be_bytes().to_vec()),
            Command::GetErrorWarning => self.reply(vec![self.error, self.warning]),
            Command::CleanError => {
                self.error = 0;
                self.queue.clear();
                self.state = state::STOPPED;
                self.reply(Vec::new())
            }
            Command::CleanWarning => {
                self.warning = 0;
                self.reply(Vec::new())
            }
            Command::SetMode(m) => {
                self.mode = m;
                self.queue.clear();
                self.state = state::CONFIG_CHANGED;
                self.reply(Vec::new())
            }
            Command::MoveLine { pose, speed, .. } => self.motion(0, pose, speed, true),
            Command::ServoCartesian { pose, speed, .. } => self.motion(1, pose, speed, false),
            Command::MoveJoint { .. } => {
                // Joint-space motion is outside the kinematic model: refuse it visibly.
                self.warning = 12;
                Reply {
                    status: self.status(true),
                    payload: 0u16.to_be_bytes().to_vec(),
                }
            }
            Command::GetPosition => {
                let mut p = Vec::new();
                put_f32s(&mut p, &self.pose);
                self.reply(p)
            }
            Command::GetJointAngles => {
                let mut p = Vec::new();
                put_f32s(&mut p, &self.joints());
                self.reply(p)
            }
            Command::Rs485 { host, rtu } => {
                let mut payload = vec![host];
                payload.extend(self.gripper_rtu(&rtu));
                self.reply(payload)
            }
            Command::TgpioRead { addr } => {
                // 0x0A0B: tool RS-485 baud index; 11 = 2 Mbit/s, what the gripper needs.
                let v: i32 = if addr == 0x0A0B { 11 } else { 0 };
                self.reply(v.to_be_bytes().to_vec())
            }
            Command::TgpioWrite { .. } | Command::SetFeedbackType(_) => self.reply(Vec::new()),
        }
    }

    fn motion(&mut self, mode: u8, mut target: [f32; 6], speed: f32, queued: bool) -> Reply {
        // From firmware 2.4.101, +inf in an axis means "keep the current value" (the vendor SDK
        // sends it for axes the caller left out).
        if self.version.inf_keeps_axis() {
            for (t, now) in target.iter_mut().zip(self.pose) {
                if *t == f32::INFINITY {
                    *t = now;
                }
            }
        }
        let count = |a: &Arm| {
            if queued {
                (a.queue.len() as u16).to_be_bytes().to_vec()
            } else {
                Vec::new()
            }
        };
        if !self.can_move(mode) {
            return Reply {
                status: self.status(true),
                payload: count(self),
            };
        }
        // Accepted, then the planner finds the problem: the controller stops with an error.
        if self.error_on_motion != 0 {
            let e = std::mem::take(&mut self.error_on_motion);
            self.raise(e);
            return self.reply(count(self));
        }
        let r = (target[0] * target[0] + target[1] * target[1] + target[2] * target[2]).sqrt();
        if !target.iter().all(|v| v.is_finite()) || r > REACH_MM || target[2] < 0.0 {
            self.raise(21);
            return self.reply(count(self));
        }
        let speed = speed.clamp(0.1, 1000.0);
        if !queued {
            // Servo: only the latest target counts.
            self.queue.clear();
        }
        self.queue.push_back(Segment { target, speed });
        self.state = state::MOVING;
        self.reply(count(self))
    }

    fn gripper_rtu(&mut self, rtu: &[u8]) -> Vec<u8> {
        if rtu.len() < 6 || rtu[0] != gripper::SLAVE {
            // No such slave: echo nothing useful, as a silent bus would.
            return vec![];
        }
        let addr = u16::from_be_bytes([rtu[2], rtu[3]]);
        let count = u16::from_be_bytes([rtu[4], rtu[5]]);
        match rtu[1] {
            gripper::WRITE_MULTIPLE => {
                let data = &rtu[7.min(rtu.len())..];
                let word = |i: usize| -> u16 {
                    data.get(2 * i..2 * i + 2)
                        .map_or(0, |b| u16::from_be_bytes([b[0], b[1]]))
                };
                match addr {
                    gripper::REG_ENABLE => self.gripper_enabled = word(0) == 1,
                    gripper::REG_SPEED => self.gripper_speed = word(0),
                    gripper::REG_TARGET => {
                        let v = gripper::join_i32(&[word(0), word(1)]).unwrap_or(0);
                        self.gripper_target = v as f32;
                    }
                    gripper::REG_RESET_ERROR => self.gripper_error = 0,
                    _ => {}
                }
                rtu[..6].to_vec()
            }
            gripper::READ_HOLDING => {
                let value = |a: u16| -> Vec<u16> {
                    match a {
                        gripper::REG_STATUS => {
                            let moving = (self.gripper_target - self.gripper_position).abs() > 0.5;
                            vec![if moving { 1 } else { 0 }]
                        }
                        gripper::REG_ERROR => vec![self.gripper_error as u16],
                        gripper::REG_POSITION => {
                            let v = self.gripper_position.round() as i32 as u32;
                            vec![(v >> 16) as u16, v as u16]
                        }
                        0x0801 => vec![3],
                        0x0802 => vec![4],
                        0x0803 => vec![3],
                        _ => vec![0],
                    }
                };
                let mut words = value(addr);
                words.resize(count as usize, 0);
                let mut out = vec![
                    gripper::SLAVE,
                    gripper::READ_HOLDING,
                    (words.len() * 2) as u8,
                ];
                for w in words {
                    out.extend_from_slice(&w.to_be_bytes());
                }
                out
            }
            _ => vec![gripper::SLAVE, rtu[1] | 0x80, 1],
        }
    }

    fn arm_state(&self) -> ArmState {
        ArmState {
            state: self.state,
            mode: self.mode,
            cmd_count: self.queue.len() as u16,
            joints: self.joints(),
            pose: self.pose,
            torques: [0.0; 7],
        }
    }

    /// The 30003 frame for now.
    pub fn real_report(&self) -> RealReport {
        RealReport {
            arm: self.arm_state(),
            force_torque: None,
        }
    }

    /// The 30002 frame for now: an xArm 7, not flagged as a simulation robot (byte 314 = 0, or
    /// the vendor SDK would skip enabling and the gripper).
    pub fn rich_report(&self) -> RichReport {
        let mask = if self.enabled { 0x7F } else { 0 };
        RichReport {
            normal: NormalReport {
                arm: self.arm_state(),
                brake_mask: mask,
                enable_mask: mask,
                error: self.error,
                warning: self.warning,
                collision_sensitivity: 3,
                teach_sensitivity: 3,
                gravity: Some([0.0, 0.0, -1.0]),
                ..Default::default()
            },
            robot_type: Some(self.version.robot_type),
            axes: Some(self.version.axes),
            firmware: Some(format!(
                "v{}.{}.{}",
                self.version.number.0, self.version.number.1, self.version.number.2
            )),
            temperatures: Some([30; 7]),
            simulation_robot: Some(false),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> Arm {
        Arm::new(FirmwareVersion::parse(b"7,7,XI1303,AC1303,v2.6.0").unwrap())
    }

    fn bring_up(a: &mut Arm, mode: u8) {
        a.handle(Some(Command::MotionEnable {
            joint: 8,
            enable: true,
        }));
        a.handle(Some(Command::SetMode(mode)));
        assert_eq!(a.state(), state::CONFIG_CHANGED);
        a.handle(Some(Command::SetState(TargetState::Ready)));
        assert_eq!(a.state(), state::READY);
    }

    fn line(x: f32) -> Command {
        Command::MoveLine {
            pose: [x, 0.0, 250.0, 3.0, 0.0, 0.0],
            speed: 100.0,
            acc: 1000.0,
            mvtime: 0.0,
            radius: -1.0,
        }
    }

    #[test]
    fn moves_at_the_commanded_speed_then_idles() {
        let mut a = arm();
        // Power-up: stopped, motion refused.
        let r = a.handle(Some(line(400.0)));
        assert!(r.status.cannot_move());
        bring_up(&mut a, 0);
        let r = a.handle(Some(line(400.0)));
        assert!(r.status.is_clear());
        assert_eq!(a.state(), state::MOVING);
        a.advance(0.25);
        assert!((a.pose()[0] - 375.0).abs() < 1e-3);
        a.advance(0.5);
        assert_eq!(a.pose()[0], 400.0);
        assert_eq!(a.state(), state::READY);
    }

    #[test]
    fn errors_stop_and_stick() {
        let mut a = arm();
        bring_up(&mut a, 0);
        a.handle(Some(line(900.0)));
        assert_eq!((a.state(), a.error()), (state::STOPPED, 21));
        let r = a.handle(Some(Command::GetState));
        assert!(r.status.has_error());
        assert!(a.handle(Some(line(400.0))).status.cannot_move());
        a.handle(Some(Command::CleanError));
        bring_up(&mut a, 0);
        a.error_on_motion = 31;
        a.handle(Some(line(400.0)));
        assert_eq!(a.error(), 31);
        let unknown = a.handle(None);
        assert!(unknown.status.has_warning());
    }

    #[test]
    fn gripper_slews_to_target() {
        let mut a = arm();
        a.handle(Some(Command::Rs485 {
            host: 9,
            rtu: gripper::write_registers(gripper::REG_ENABLE, &[1]),
        }));
        let r = a.handle(Some(Command::Rs485 {
            host: 9,
            rtu: gripper::write_i32(gripper::REG_TARGET, 400),
        }));
        assert_eq!(r.payload, [0x09, 0x08, 0x10, 0x07, 0x00, 0x00, 0x02]);
        a.advance(1.0);
        let r = a.handle(Some(Command::Rs485 {
            host: 9,
            rtu: gripper::read_registers(gripper::REG_POSITION, 2),
        }));
        assert_eq!(r.payload, [0x09, 0x08, 0x03, 0x04, 0x00, 0x00, 0x01, 0x90]);
    }
}
