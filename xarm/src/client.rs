//! The xArm TCP client: the code that drives a real arm, and the simulated one in tests.
//!
//! One outstanding request at a time on the command socket, every call bounded by a timeout
//! (2 s by default), replies matched by transaction id (late replies to timed-out calls are
//! discarded), a dropped connection reported as such and repairable with [`XArmClient::reconnect`].
//! The firmware version is read first and picks the command layouts. Motion goes only through the
//! [`Envelope`]; a controller error during motion stops the arm and comes back as
//! [`XarmError::Controller`] with its code and meaning.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fowm_schemas::{MillimetresPerSecond, MillimetresPerSecond2};

use crate::code;
use crate::command::{Command, TargetState};
use crate::envelope::{CheckedGripper, CheckedMotion, Clamp, Envelope, EnvelopeError};
use crate::frame::{get_f32s, Request, Response, PROTOCOL_PRIVATE, PROTOCOL_PRIVATE_HEARTBEAT};
use crate::report::{split_report, RealReport};
use crate::{gripper, register, FirmwareVersion, ProtocolError};

/// Everything that can go wrong talking to a controller.
#[derive(Debug, thiserror::Error)]
pub enum XarmError {
    /// The TCP connection could not be made.
    #[error("cannot connect to the xArm controller at {addr}: {source}")]
    Connect {
        /// Where.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// No reply within the timeout.
    #[error(
        "no reply to {register} within {after:?} (is the controller busy or the network down?)"
    )]
    Timeout {
        /// The command.
        register: &'static str,
        /// The timeout.
        after: Duration,
    },
    /// The controller closed the connection, or it is not open.
    #[error("the connection to the controller was lost ({during}); call reconnect")]
    Disconnected {
        /// What was going on.
        during: &'static str,
    },
    /// A socket error.
    #[error("socket error during {during}: {source}")]
    Io {
        /// What was going on.
        during: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The controller sent bytes that are not a valid frame.
    #[error("malformed reply from the controller: {0}")]
    Protocol(#[from] ProtocolError),
    /// A reply for another request or protocol.
    #[error("reply mismatch: sent {sent} (protocol {sent_protocol}), got register {got} (protocol {got_protocol})")]
    Mismatch {
        /// Register sent.
        sent: &'static str,
        /// Protocol sent.
        sent_protocol: u16,
        /// Register in the reply.
        got: u8,
        /// Protocol in the reply.
        got_protocol: u16,
    },
    /// The controller reports an error; motion was stopped.
    #[error("controller error {code}: {meaning} (clear it with clean_error, then enable and set_state(0))")]
    Controller {
        /// The code.
        code: u8,
        /// What it means.
        meaning: &'static str,
    },
    /// The controller refuses motion now.
    #[error("the arm cannot move now ({register} refused; state {state}): enable it, set the mode, then set_state(0)")]
    CannotMove {
        /// The command.
        register: &'static str,
        /// The controller state at that moment.
        state: u8,
    },
    /// Motion did not finish in time; the arm was stopped.
    #[error("motion did not finish within {0:?}; the arm was stopped")]
    MotionTimeout(Duration),
    /// The safety envelope refused the command (nothing was sent).
    #[error("safety envelope: {0}")]
    Envelope(#[from] EnvelopeError),
    /// The gripper reports an error.
    #[error("gripper error {code}: {meaning}")]
    Gripper {
        /// Gripper error code.
        code: u16,
        /// What it means.
        meaning: &'static str,
    },
    /// The first reply (the version) was not usable.
    #[error("the controller's version reply is unusable: {0}")]
    Version(ProtocolError),
}

/// Where the controller is and how patient to be.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Host name or IP of the control box.
    pub host: String,
    /// Command port (502).
    pub command_port: u16,
    /// Real-time report port (30003), or `None` to read no reports.
    pub report_port: Option<u16>,
    /// Timeout of each call.
    pub timeout: Duration,
    /// Timeout of motion_enable (the SDK allows 5 s).
    pub enable_timeout: Duration,
    /// How long a position step may take before it is abandoned and the arm stopped.
    pub motion_timeout: Duration,
}

impl ClientConfig {
    /// The real ports of a control box at `host`, with the SDK's timeouts.
    pub fn new(host: impl Into<String>) -> Self {
        ClientConfig {
            host: host.into(),
            command_port: 502,
            report_port: Some(30003),
            timeout: Duration::from_secs(2),
            enable_timeout: Duration::from_secs(5),
            motion_timeout: Duration::from_secs(10),
        }
    }
}

/// The latest real-time report and when it arrived.
type Latest = Arc<Mutex<Option<(RealReport, Instant)>>>;

/// A report and its host arrival time, ns since the Unix epoch.
pub type TimedReport = (RealReport, u64);

/// Report subscribers; each gets every report while its queue has room.
type Subscribers = Arc<Mutex<Vec<std::sync::mpsc::SyncSender<TimedReport>>>>;

struct ReportReader {
    latest: Latest,
    subscribers: Subscribers,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for ReportReader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A connection to one xArm controller.
pub struct XArmClient {
    cfg: ClientConfig,
    addr: SocketAddr,
    stream: Option<TcpStream>,
    rx: Vec<u8>,
    next_tid: u16,
    protocol: u16,
    /// Known once the first reply arrived; picks the command layouts.
    version: Option<FirmwareVersion>,
    envelope: Envelope,
    reports: Option<ReportReader>,
}

impl XArmClient {
    /// Connects, reads the version (protocol id 2, as the SDK does), switches to protocol id 3
    /// where the firmware has it, and starts reading reports.
    pub fn connect(cfg: ClientConfig, envelope: Envelope) -> Result<Self, XarmError> {
        let addr = resolve(&cfg.host, cfg.command_port)?;
        let mut c = XArmClient {
            cfg,
            addr,
            stream: None,
            rx: Vec::new(),
            next_tid: 1,
            protocol: PROTOCOL_PRIVATE,
            version: None,
            envelope,
            reports: None,
        };
        c.open()?;
        Ok(c)
    }

    fn open(&mut self) -> Result<(), XarmError> {
        let stream =
            TcpStream::connect_timeout(&self.addr, self.cfg.timeout).map_err(|source| {
                XarmError::Connect {
                    addr: self.addr.to_string(),
                    source,
                }
            })?;
        let _ = stream.set_nodelay(true);
        self.stream = Some(stream);
        self.rx.clear();
        self.protocol = PROTOCOL_PRIVATE;
        let reply = self.call(&Command::GetVersion, self.cfg.timeout)?;
        let version = FirmwareVersion::parse(&reply.payload).map_err(XarmError::Version)?;
        let protocol_3 = version.uses_protocol_3();
        self.version = Some(version);
        if protocol_3 {
            self.protocol = PROTOCOL_PRIVATE_HEARTBEAT;
        }
        if let Some(port) = self.cfg.report_port {
            let addr = resolve(&self.cfg.host, port)?;
            self.reports = Some(start_reports(addr));
        }
        Ok(())
    }

    /// Drops the connection (if any) and makes a new one, version check included.
    pub fn reconnect(&mut self) -> Result<(), XarmError> {
        log::warn!(
            "xArm at {}:{}: reconnecting",
            self.cfg.host,
            self.cfg.command_port
        );
        self.stream = None;
        self.reports = None;
        self.open()?;
        log::info!("xArm at {}: connected again", self.cfg.host);
        Ok(())
    }

    /// Whether the command socket is believed open (a lost connection shows on the next call).
    pub fn is_connected(&self) -> bool {
        self.stream.is_some()
    }

    /// The controller's firmware version.
    pub fn version(&self) -> &FirmwareVersion {
        self.version
            .as_ref()
            .expect("connect reads the version before returning")
    }

    /// The safety envelope in force.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// The latest real-time report and its age, if reports are being read.
    pub fn latest_report(&self) -> Option<(RealReport, Duration)> {
        let r = self.reports.as_ref()?;
        let g = r.latest.lock().unwrap_or_else(|p| p.into_inner());
        g.map(|(rep, at)| (rep, at.elapsed()))
    }

    /// Every real-time report from now on, with its arrival time, on a queue of `capacity`
    /// (reports that find it full are dropped, so a slow reader never stalls the client);
    /// `None` when reports are not being read.
    pub fn subscribe_reports(
        &self,
        capacity: usize,
    ) -> Option<std::sync::mpsc::Receiver<TimedReport>> {
        let r = self.reports.as_ref()?;
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        r.subscribers
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(tx);
        Some(rx)
    }

    /// Sends one command and waits for its reply. Private: motion reaches it only from
    /// [`XArmClient::send_motion`], which takes a [`CheckedMotion`].
    fn call(&mut self, cmd: &Command, timeout: Duration) -> Result<Response, XarmError> {
        let (reg, params) = cmd.encode(self.version.as_ref());
        let name = register::name(reg);
        let tid = self.next_tid;
        self.next_tid = if self.next_tid == u16::MAX {
            1
        } else {
            self.next_tid + 1
        };
        let frame = Request {
            tid,
            protocol: self.protocol,
            register: reg,
            params,
        }
        .encode();
        let stream = self
            .stream
            .as_mut()
            .ok_or(XarmError::Disconnected { during: name })?;
        if let Err(e) = stream.write_all(&frame) {
            self.stream = None;
            return Err(match e.kind() {
                ErrorKind::BrokenPipe
                | ErrorKind::ConnectionReset
                | ErrorKind::ConnectionAborted => XarmError::Disconnected { during: name },
                _ => XarmError::Io {
                    during: name,
                    source: e,
                },
            });
        }
        let deadline = Instant::now() + timeout;
        loop {
            match Response::decode(&self.rx) {
                Ok(Some((resp, used))) => {
                    self.rx.drain(..used);
                    // Feedback frames and late replies to earlier (timed-out) calls are not ours.
                    if resp.is_feedback() || resp.tid != tid {
                        continue;
                    }
                    if resp.register != reg || resp.protocol != self.protocol {
                        return Err(XarmError::Mismatch {
                            sent: name,
                            sent_protocol: self.protocol,
                            got: resp.register,
                            got_protocol: resp.protocol,
                        });
                    }
                    return Ok(resp);
                }
                Ok(None) => {}
                Err(e) => {
                    // A broken stream cannot be resynchronised: start again on reconnect.
                    self.stream = None;
                    return Err(e.into());
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(XarmError::Timeout {
                    register: name,
                    after: timeout,
                });
            }
            let stream = self
                .stream
                .as_mut()
                .ok_or(XarmError::Disconnected { during: name })?;
            let _ = stream.set_read_timeout(Some((deadline - now).max(Duration::from_millis(1))));
            let mut chunk = [0u8; 1024];
            match stream.read(&mut chunk) {
                Ok(0) => {
                    self.stream = None;
                    return Err(XarmError::Disconnected { during: name });
                }
                Ok(n) => self.rx.extend_from_slice(&chunk[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    self.stream = None;
                    return Err(XarmError::Io {
                        during: name,
                        source: e,
                    });
                }
            }
        }
    }

    fn simple(&mut self, cmd: &Command) -> Result<Response, XarmError> {
        let t = self.cfg.timeout;
        self.call(cmd, t)
    }

    /// Controller state (1 moving, 2 ready, 3 paused, 4 stopped, 5 config changed).
    pub fn state(&mut self) -> Result<u8, XarmError> {
        let r = self.simple(&Command::GetState)?;
        r.payload
            .first()
            .copied()
            .ok_or_else(|| short("get_state", 1, &r))
    }

    /// (error code, warning code).
    pub fn error_warning(&mut self) -> Result<(u8, u8), XarmError> {
        let r = self.simple(&Command::GetErrorWarning)?;
        match r.payload[..] {
            [e, w, ..] => Ok((e, w)),
            _ => Err(short("get_err_warn_code", 2, &r)),
        }
    }

    /// Clears the controller error (a system reset: enable and set_state(0) again afterwards).
    pub fn clean_error(&mut self) -> Result<(), XarmError> {
        self.simple(&Command::CleanError).map(drop)
    }

    /// Clears the controller warning.
    pub fn clean_warning(&mut self) -> Result<(), XarmError> {
        self.simple(&Command::CleanWarning).map(drop)
    }

    /// Enables (or disables) all joints.
    pub fn motion_enable(&mut self, enable: bool) -> Result<(), XarmError> {
        let t = self.cfg.enable_timeout;
        self.call(&Command::MotionEnable { joint: 8, enable }, t)
            .map(drop)
    }

    /// Sets the control mode (0 position, 1 servo).
    pub fn set_mode(&mut self, mode: u8) -> Result<(), XarmError> {
        self.simple(&Command::SetMode(mode)).map(drop)
    }

    /// Sets the state (ready, pause, stop).
    pub fn set_state(&mut self, s: TargetState) -> Result<(), XarmError> {
        self.simple(&Command::SetState(s)).map(drop)
    }

    /// The canonical bring-up: enable, set the mode, set_state(0); fails unless the arm is ready.
    pub fn bring_up(&mut self, mode: u8) -> Result<(), XarmError> {
        self.motion_enable(true)?;
        self.set_mode(mode)?;
        self.set_state(TargetState::Ready)?;
        self.check_error()?;
        match self.state()? {
            1 | 2 => Ok(()),
            state => Err(XarmError::CannotMove {
                register: "set_state",
                state,
            }),
        }
    }

    /// TCP pose: x, y, z mm; roll, pitch, yaw rad.
    pub fn position(&mut self) -> Result<[f32; 6], XarmError> {
        let r = self.simple(&Command::GetPosition)?;
        Ok(get_f32s(&r.payload, 0, "get_position reply")?)
    }

    /// Joint angles, rad.
    pub fn joint_angles(&mut self) -> Result<[f32; 7], XarmError> {
        let r = self.simple(&Command::GetJointAngles)?;
        Ok(get_f32s(&r.payload, 0, "get_joint_angles reply")?)
    }

    /// Stops the arm: `set_state(4)` until the controller reports state 4 (at most 3 s).
    pub fn emergency_stop(&mut self) -> Result<(), XarmError> {
        let deadline = Instant::now() + Duration::from_secs(3);
        loop {
            self.set_state(TargetState::Stop)?;
            if self.state()? == 4 || Instant::now() >= deadline {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// If the controller has an error pending: stops the arm and returns it.
    fn check_error(&mut self) -> Result<(), XarmError> {
        let (e, _) = self.error_warning()?;
        if e != 0 {
            let _ = self.set_state(TargetState::Stop);
            return Err(XarmError::Controller {
                code: e,
                meaning: code::error_meaning(e).unwrap_or("unknown error code"),
            });
        }
        Ok(())
    }

    /// Sends a motion command that passed the envelope. A refusal or a pending controller error
    /// stops the arm and is returned.
    pub fn send_motion(&mut self, m: &CheckedMotion) -> Result<(), XarmError> {
        let r = self.simple(m.command())?;
        if r.status.has_error() {
            self.check_error()?;
        }
        if r.status.cannot_move() {
            let state = self.state()?;
            return Err(XarmError::CannotMove {
                register: register::name(r.register),
                state,
            });
        }
        Ok(())
    }

    /// Position mode (0): one checked linear step to `target`, waiting until the arm arrives (or
    /// the motion timeout, after which it is stopped). Returns what the envelope clamped.
    pub fn step_to(
        &mut self,
        target: [f32; 6],
        speed: MillimetresPerSecond,
        acc: MillimetresPerSecond2,
    ) -> Result<Vec<Clamp>, XarmError> {
        let clamps = self.line_to(target, speed, acc)?;
        self.wait_until_idle()?;
        Ok(clamps)
    }

    /// Position mode (0): one checked linear step to `target`, sent without waiting for the arm
    /// to arrive (the caller waits with [`XArmClient::wait_until_idle`] or
    /// [`XArmClient::is_idle`], and may command the gripper meanwhile). Returns what the
    /// envelope clamped.
    pub fn line_to(
        &mut self,
        target: [f32; 6],
        speed: MillimetresPerSecond,
        acc: MillimetresPerSecond2,
    ) -> Result<Vec<Clamp>, XarmError> {
        let p = self.position()?;
        let m = self
            .envelope
            .move_line([p[0], p[1], p[2]], target, speed, acc)?;
        self.send_motion(&m)?;
        Ok(m.clamps().to_vec())
    }

    /// Servo mode (1): one checked streaming step towards `target`, not waiting.
    pub fn servo_to(
        &mut self,
        target: [f32; 6],
        speed: MillimetresPerSecond,
        acc: MillimetresPerSecond2,
    ) -> Result<Vec<Clamp>, XarmError> {
        let p = self.position()?;
        let m = self
            .envelope
            .servo_cartesian([p[0], p[1], p[2]], target, speed, acc)?;
        self.send_motion(&m)?;
        Ok(m.clamps().to_vec())
    }

    /// Polls the state every 20 ms until the arm is idle; an error on the way stops it and is
    /// returned; so is running past the motion timeout.
    pub fn wait_until_idle(&mut self) -> Result<(), XarmError> {
        let deadline = Instant::now() + self.cfg.motion_timeout;
        while !self.is_idle()? {
            if Instant::now() >= deadline {
                let _ = self.emergency_stop();
                return Err(XarmError::MotionTimeout(self.cfg.motion_timeout));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }

    /// Reads the state once: true when the arm is idle (state 2), false while it moves; a
    /// controller error, or a stopped arm, is returned as the error it is. A reply flagged as an
    /// error whose error code reads 0 counts as idle (nothing is moving it on).
    pub fn is_idle(&mut self) -> Result<bool, XarmError> {
        let r = self.simple(&Command::GetState)?;
        if r.status.has_error() {
            return self.check_error().map(|()| true);
        }
        match r.payload.first() {
            Some(2) => Ok(true),
            Some(4) => self.check_error().and(Err(XarmError::CannotMove {
                register: "move_line",
                state: 4,
            })),
            _ => Ok(false),
        }
    }

    fn gripper_rtu(&mut self, rtu: Vec<u8>) -> Result<Vec<u8>, XarmError> {
        let r = self.simple(&Command::Rs485 {
            host: gripper::TOOL_HOST,
            rtu,
        })?;
        match r.payload.split_first() {
            Some((&gripper::TOOL_HOST, rest)) => Ok(rest.to_vec()),
            _ => Err(short("rs485 reply", 1, &r)),
        }
    }

    fn gripper_write(&mut self, rtu: Vec<u8>) -> Result<(), XarmError> {
        self.gripper_rtu(rtu)?;
        // As the SDK does: every write is followed by a read of the error register.
        match self.gripper_error()? {
            0 => Ok(()),
            code => Err(XarmError::Gripper {
                code,
                meaning: code::gripper_error_meaning(code).unwrap_or("unknown gripper error"),
            }),
        }
    }

    /// Enables (or disables) the gripper, in position mode.
    pub fn gripper_enable(&mut self, enable: bool) -> Result<(), XarmError> {
        self.gripper_write(gripper::write_registers(gripper::REG_MODE, &[0]))?;
        self.gripper_write(gripper::write_registers(
            gripper::REG_ENABLE,
            &[u16::from(enable)],
        ))
    }

    /// Gripper speed, r/min.
    pub fn gripper_speed(&mut self, rpm: u16) -> Result<(), XarmError> {
        self.gripper_write(gripper::write_registers(gripper::REG_SPEED, &[rpm]))
    }

    /// Moves the gripper to a checked target.
    pub fn gripper_move(&mut self, target: CheckedGripper) -> Result<(), XarmError> {
        self.gripper_write(gripper::write_i32(gripper::REG_TARGET, target.pulses()))
    }

    /// Gripper position, pulses (0 closed … 850 open).
    pub fn gripper_position(&mut self) -> Result<i32, XarmError> {
        let reply = self.gripper_rtu(gripper::read_registers(gripper::REG_POSITION, 2))?;
        Ok(gripper::join_i32(&gripper::parse_read_reply(&reply)?)?)
    }

    /// Gripper error code (0 = none).
    pub fn gripper_error(&mut self) -> Result<u16, XarmError> {
        let reply = self.gripper_rtu(gripper::read_registers(gripper::REG_ERROR, 1))?;
        let words = gripper::parse_read_reply(&reply)?;
        words
            .first()
            .copied()
            .ok_or(XarmError::Protocol(ProtocolError::Truncated {
                what: "gripper error reply",
                needed: 1,
                got: 0,
            }))
    }
}

fn short(what: &'static str, needed: usize, r: &Response) -> XarmError {
    XarmError::Protocol(ProtocolError::Truncated {
        what,
        needed,
        got: r.payload.len(),
    })
}

fn resolve(host: &str, port: u16) -> Result<SocketAddr, XarmError> {
    (host, port)
        .to_socket_addrs()
        .map_err(|source| XarmError::Connect {
            addr: format!("{host}:{port}"),
            source,
        })?
        .next()
        .ok_or_else(|| XarmError::Connect {
            addr: format!("{host}:{port}"),
            source: std::io::Error::new(ErrorKind::NotFound, "no address"),
        })
}

/// Reads the report stream on its own thread, keeping the latest frame; reconnects every 0.5 s
/// after a drop, so a lost report socket does not take the command connection with it.
fn start_reports(addr: SocketAddr) -> ReportReader {
    let latest: Latest = Arc::new(Mutex::new(None));
    let subscribers: Subscribers = Arc::new(Mutex::new(Vec::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let (l, s, subs) = (latest.clone(), stop.clone(), subscribers.clone());
    let thread = std::thread::spawn(move || {
        while !s.load(Ordering::SeqCst) {
            let Ok(mut stream) = TcpStream::connect_timeout(&addr, Duration::from_millis(500))
            else {
                std::thread::sleep(Duration::from_millis(500));
                continue;
            };
            let _ = stream.set_read_timeout(Some(Duration::from_millis(100)));
            let mut buf = Vec::new();
            let mut chunk = [0u8; 4096];
            'read: while !s.load(Ordering::SeqCst) {
                match stream.read(&mut chunk) {
                    Ok(0) => break,
                    Ok(n) => buf.extend_from_slice(&chunk[..n]),
                    Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                        continue
                    }
                    Err(_) => break,
                }
                loop {
                    match split_report(&buf) {
                        Ok(Some((frame, used))) => {
                            if let Ok(r) = RealReport::parse(frame) {
                                *l.lock().unwrap_or_else(|p| p.into_inner()) =
                                    Some((r, Instant::now()));
                                let at = std::time::SystemTime::now()
                                    .duration_since(std::time::UNIX_EPOCH)
                                    .map_or(0, |d| d.as_nanos() as u64);
                                let mut subs = subs.lock().unwrap_or_else(|p| p.into_inner());
                                // A subscriber that went away is forgotten; a full one skips.
                                subs.retain(|tx| {
                                    !matches!(
                                        tx.try_send((r, at)),
                                        Err(std::sync::mpsc::TrySendError::Disconnected(_))
                                    )
                                });
                            }
                            buf.drain(..used);
                        }
                        Ok(None) => break,
                        Err(_) => break 'read,
                    }
                }
            }
        }
    });
    ReportReader {
        latest,
        subscribers,
        stop,
        thread: Some(thread),
    }
}
