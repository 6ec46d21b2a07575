//! The simulated xArm controller: the command port and the report ports on loopback, speaking the
//! protocol of docs/xarm-protocol.md §2–§4 (one thread per connection; replies echo tid, protocol
//! id and register exactly, as the vendor SDK requires). It presents itself as the paper's arm, an
//! xArm 7.

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::arm::{Arm, START_POSE};
use crate::scene::{Scene, MM_PER_PULSE};
use crate::task::TaskSpec;
use crate::Faults;
use fowm_xarm::frame::{Request, Response, PROTOCOL_HEARTBEAT};
use fowm_xarm::{Command, FirmwareVersion};

/// The version string the simulated controller reports: an xArm 7 on firmware 2.6.0, which selects
/// every modern code path of the vendor SDK (protocol id 3, the common move_line, feedback, +inf).
pub const XARM7_VERSION: &str = "7,7,XI1303,AC1303,v2.6.0";

/// Where and how the controller listens.
#[derive(Debug, Clone)]
pub struct ControllerConfig {
    /// Address to bind (loopback by default).
    pub host: IpAddr,
    /// Command port (502 on a real arm; 0 picks a free one).
    pub command_port: u16,
    /// The rich report port (30002 on a real arm; 0 picks a free one; `None` serves none).
    pub rich_port: Option<u16>,
    /// The real-time report port (30003 on a real arm).
    pub real_port: Option<u16>,
    /// Rich report rate, Hz (the real controller: 5).
    pub rich_hz: f32,
    /// Real report rate, Hz (the real controller: 100).
    pub real_hz: f32,
    /// The version string served.
    pub version: FirmwareVersion,
    /// The task whose scene the arm acts in, and the seed of its start state.
    pub task: Option<(TaskSpec, u64)>,
    /// Simulated seconds per wall-clock second (1 = real time). Faster-than-real-time runs let
    /// tests and demos record many episodes quickly; report streams keep their wall-clock rates.
    /// Ignored in lockstep.
    pub time_scale: f32,
    /// Lockstep: simulated time does not follow the wall clock at all and moves only when
    /// [`SimController::run_for`] says so. A client that drives the arm in lockstep gets the
    /// same motion however long its own computation or the machine's load takes: the same
    /// commands at the same simulated times give the same episode, bit for bit.
    pub lockstep: bool,
    /// Connections served at once on each port; one more is accepted and closed at once, so a
    /// misbehaving peer cannot exhaust the process's threads.
    pub max_connections: usize,
    /// A command connection that sends nothing for this long is closed (the vendor SDK's
    /// keep-alive comes every 30 s). A report connection whose peer stops reading is closed once
    /// a frame cannot be written for [`REPORT_WRITE_TIMEOUT`].
    pub idle_timeout: Duration,
}

/// How long a report frame may wait for a peer that does not read before the stream is closed.
pub const REPORT_WRITE_TIMEOUT: Duration = Duration::from_secs(5);

impl ControllerConfig {
    /// An xArm 7 on loopback with free ports chosen by the OS (for tests).
    pub fn loopback_any_port() -> Self {
        ControllerConfig {
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            command_port: 0,
            rich_port: Some(0),
            real_port: Some(0),
            rich_hz: 5.0,
            real_hz: 100.0,
            version: FirmwareVersion::parse(XARM7_VERSION.as_bytes()).expect("valid"),
            task: None,
            time_scale: 1.0,
            lockstep: false,
            max_connections: 16,
            idle_timeout: Duration::from_secs(300),
        }
    }

    /// An xArm 7 on the real ports (502, 30002, 30003).
    pub fn real_ports(host: IpAddr) -> Self {
        ControllerConfig {
            host,
            command_port: 502,
            rich_port: Some(30002),
            real_port: Some(30003),
            ..Self::loopback_any_port()
        }
    }
}

/// The physics step, simulated nanoseconds. The world integrates in whole steps of this on a
/// fixed grid of simulated time, so where a grasp happens does not depend on how often, or when,
/// commands and report streams look at the world.
pub const PHYSICS_STEP_NS: f64 = 5e6;

/// Where simulated time comes from.
#[derive(Debug, Clone, Copy)]
enum Clock {
    /// The wall clock times a factor; `last` is when it was last read.
    Wall { last: Instant, scale: f64 },
    /// Only [`SimController::run_for`] moves time.
    Lockstep,
}

/// The arm, the scene it acts in (if a task was given), and the simulated time not yet
/// integrated.
struct World {
    arm: Arm,
    scene: Option<(TaskSpec, Scene)>,
    clock: Clock,
    /// Simulated nanoseconds that have passed but are less than one physics step.
    owed_ns: f64,
}

impl World {
    fn new(cfg: &ControllerConfig) -> Self {
        let clock = if cfg.lockstep {
            Clock::Lockstep
        } else {
            Clock::Wall {
                last: Instant::now(),
                scale: f64::from(cfg.time_scale.max(0.01)),
            }
        };
        let mut w = World {
            arm: Arm::new(cfg.version.clone()),
            scene: None,
            clock,
            owed_ns: 0.0,
        };
        if let Some((spec, seed)) = cfg.task {
            w.set_scene(spec, spec.start(seed));
        }
        w
    }

    /// Replaces the scene and puts the arm where the scene has the end-effector.
    fn set_scene(&mut self, spec: TaskSpec, scene: Scene) {
        let [x, y, z] = scene.ee;
        self.arm.place(
            [x, y, z, START_POSE[3], START_POSE[4], START_POSE[5]],
            scene.opening / MM_PER_PULSE,
        );
        self.scene = Some((spec, scene));
        // A new episode starts on the physics grid.
        self.owed_ns = 0.0;
    }

    /// Brings the arm and the scene up to now (on a wall clock; in lockstep, "now" is where
    /// the last [`World::run_for`] left it).
    fn advance(&mut self) {
        if let Clock::Wall { last, scale } = &mut self.clock {
            let now = Instant::now();
            self.owed_ns += now.duration_since(*last).as_nanos() as f64 * *scale;
            *last = now;
        }
        self.integrate();
    }

    /// Lets `d` of simulated time pass.
    fn run_for(&mut self, d: Duration) {
        self.owed_ns += d.as_nanos() as f64;
        self.integrate();
    }

    /// Integrates every whole physics step owed.
    fn integrate(&mut self) {
        while self.owed_ns >= PHYSICS_STEP_NS {
            self.arm.advance((PHYSICS_STEP_NS * 1e-9) as f32);
            self.sync_scene();
            self.owed_ns -= PHYSICS_STEP_NS;
        }
    }

    /// Lets the scene follow the arm: a carried object moves with it, a closing gripper grasps.
    /// Calling it again with nothing changed changes nothing.
    fn sync_scene(&mut self) {
        if let Some((_, scene)) = &mut self.scene {
            let p = self.arm.pose();
            scene.update([p[0], p[1], p[2]], self.arm.gripper_position());
            // What the gripper reports while holding is the object's width, as on the real one.
            if scene.held.is_some() {
                self.arm.stall_gripper_at(scene.opening / MM_PER_PULSE);
            }
        }
    }
}

struct Shared {
    world: Mutex<World>,
    faults: Arc<Faults>,
    stop: AtomicBool,
    max_connections: usize,
    idle_timeout: Duration,
}

impl Shared {
    fn world<R>(&self, f: impl FnOnce(&mut World) -> R) -> R {
        let mut w = self.world.lock().unwrap_or_else(|p| p.into_inner());
        w.advance();
        let out = f(&mut w);
        // A command may have moved the arm or the gripper at once (servo, placement).
        w.sync_scene();
        out
    }

    fn with_arm<R>(&self, f: impl FnOnce(&mut Arm) -> R) -> R {
        self.world(|w| f(&mut w.arm))
    }
}

/// A running simulated controller. Dropping it (or [`SimController::shutdown`]) stops every thread.
pub struct SimController {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    command_addr: SocketAddr,
    rich_addr: Option<SocketAddr>,
    real_addr: Option<SocketAddr>,
}

impl SimController {
    /// Binds the ports and starts serving.
    pub fn start(cfg: ControllerConfig) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            world: Mutex::new(World::new(&cfg)),
            faults: Arc::new(Faults::default()),
            stop: AtomicBool::new(false),
            max_connections: cfg.max_connections.max(1),
            idle_timeout: cfg.idle_timeout,
        });
        let mut threads = Vec::new();
        let command = TcpListener::bind((cfg.host, cfg.command_port))?;
        let command_addr = command.local_addr()?;
        let s = shared.clone();
        threads.push(std::thread::spawn(move || {
            accept_loop(command, s, serve_commands)
        }));
        let mut report =
            |port: Option<u16>, hz: f32, rich: bool| -> std::io::Result<Option<SocketAddr>> {
                let Some(port) = port else { return Ok(None) };
                let l = TcpListener::bind((cfg.host, port))?;
                let addr = l.local_addr()?;
                let s = shared.clone();
                let period = Duration::from_secs_f32(1.0 / hz.max(0.1));
                threads.push(std::thread::spawn(move || {
                    accept_loop(l, s, move |stream, s| push_reports(stream, s, period, rich))
                }));
                Ok(Some(addr))
            };
        let rich_addr = report(cfg.rich_port, cfg.rich_hz, true)?;
        let real_addr = report(cfg.real_port, cfg.real_hz, false)?;
        Ok(SimController {
            shared,
            threads,
            command_addr,
            rich_addr,
            real_addr,
        })
    }

    /// The command port's address.
    pub fn command_addr(&self) -> SocketAddr {
        self.command_addr
    }

    /// The rich (30002-style) report port's address, if served.
    pub fn rich_addr(&self) -> Option<SocketAddr> {
        self.rich_addr
    }

    /// The real-time (30003-style) report port's address, if served.
    pub fn real_addr(&self) -> Option<SocketAddr> {
        self.real_addr
    }

    /// The fault switches.
    pub fn faults(&self) -> &Faults {
        &self.shared.faults
    }

    /// The fault switches, to flip from another thread while the rig is busy.
    pub fn faults_handle(&self) -> Arc<Faults> {
        self.shared.faults.clone()
    }

    /// Looks at (or changes) the simulated arm, with time brought up to now.
    pub fn with_arm<R>(&self, f: impl FnOnce(&mut Arm) -> R) -> R {
        self.shared.with_arm(f)
    }

    /// Looks at the task's scene (ground truth), with time brought up to now; `None` without a task.
    pub fn with_scene<R>(&self, f: impl FnOnce(&TaskSpec, &Scene) -> R) -> Option<R> {
        self.shared
            .world(|w| w.scene.as_ref().map(|(spec, scene)| f(spec, scene)))
    }

    /// Lets `d` of simulated time pass at once, in physics steps, for a controller in lockstep
    /// ([`ControllerConfig::lockstep`]). On a wall clock time passes by itself, and this only
    /// adds `d` on top of it.
    pub fn run_for(&self, d: Duration) {
        self.clock_handle().run_for(d);
    }

    /// Whether simulated time moves only by [`SimController::run_for`].
    pub fn is_lockstep(&self) -> bool {
        self.shared.world(|w| matches!(w.clock, Clock::Lockstep))
    }

    /// A handle that lets simulated time pass from another owner (the rig that drives the arm
    /// in lockstep) while this controller runs.
    pub fn clock_handle(&self) -> SimClockHandle {
        SimClockHandle(self.shared.clone())
    }

    /// Starts a new episode's scene: the objects as in `scene`, the arm placed at its
    /// end-effector with the gripper at its opening (as a person resetting the rig would).
    pub fn reset_scene(&self, spec: TaskSpec, scene: Scene) {
        self.shared.world(|w| w.set_scene(spec, scene));
    }

    /// A feed of the current scene for the sim cameras: a copy of the ground truth each call,
    /// `None` once the controller has stopped or when it has no task.
    pub fn scene_feed(&self) -> crate::camera::SceneFeed {
        let shared = self.shared.clone();
        Box::new(move || {
            if shared.stop.load(Ordering::SeqCst)
                || shared.faults.cameras_dead.load(Ordering::SeqCst)
            {
                return None;
            }
            shared.world(|w| w.scene.as_ref().map(|(_, s)| s.clone()))
        })
    }

    /// Stops serving and waits for the threads.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for SimController {
    fn drop(&mut self) {
        self.stop_threads();
    }
}

/// Lets simulated time pass on a running controller ([`SimController::clock_handle`]).
#[derive(Clone)]
pub struct SimClockHandle(Arc<Shared>);

impl SimClockHandle {
    /// As [`SimController::run_for`].
    pub fn run_for(&self, d: Duration) {
        self.0.world(|w| w.run_for(d));
    }
}

impl std::fmt::Debug for SimClockHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SimClockHandle")
    }
}

/// Accepts connections until stopped, one thread each, at most `max_connections` at once (one
/// beyond that is closed at once); polls so that shutdown is prompt.
fn accept_loop(
    listener: TcpListener,
    shared: Arc<Shared>,
    serve: impl Fn(TcpStream, &Shared) + Send + Sync + Clone + 'static,
) {
    if listener.set_nonblocking(true).is_err() {
        return;
    }
    let mut handlers: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, peer)) => {
                handlers.retain(|h| !h.is_finished());
                if handlers.len() >= shared.max_connections {
                    log::warn!(
                        "simulated controller: refusing {peer}: {} connections already served",
                        handlers.len()
                    );
                    let _ = stream.shutdown(std::net::Shutdown::Both);
                    continue;
                }
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_nodelay(true);
                let s = shared.clone();
                let serve = serve.clone();
                handlers.push(std::thread::spawn(move || serve(stream, &s)));
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
        handlers.retain(|h| !h.is_finished());
    }
    for h in handlers {
        let _ = h.join();
    }
}

fn serve_commands(mut stream: TcpStream, shared: &Shared) {
    let epoch = shared.faults.command_epoch.load(Ordering::SeqCst);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(20)));
    let mut buf: Vec<u8> = Vec::with_capacity(4096);
    let mut chunk = [0u8; 2048];
    let mut heard = Instant::now();
    loop {
        if shared.stop.load(Ordering::SeqCst)
            || shared.faults.command_epoch.load(Ordering::SeqCst) != epoch
            || heard.elapsed() >= shared.idle_timeout
        {
            let _ = stream.shutdown(std::net::Shutdown::Both);
            return;
        }
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => {
                heard = Instant::now();
                buf.extend_from_slice(&chunk[..n]);
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(_) => return,
        }
        loop {
            let (req, used) = match Request::decode(&buf) {
                Ok(Some(x)) => x,
                Ok(None) => break,
                // Garbage on the command port: a real controller drops the connection.
                Err(_) => return,
            };
            buf.drain(..used);
            if req.protocol == PROTOCOL_HEARTBEAT || shared.faults.no_reply.load(Ordering::SeqCst) {
                continue;
            }
            let delay = shared.faults.reply_delay_ms.load(Ordering::SeqCst);
            if delay > 0 {
                std::thread::sleep(Duration::from_millis(delay));
            }
            let reply = shared.with_arm(|arm| {
                let inject = shared.faults.error_on_motion.swap(0, Ordering::SeqCst);
                if inject != 0 {
                    arm.error_on_motion = inject;
                }
                let g = shared.faults.gripper_error.load(Ordering::SeqCst);
                if g != 0 {
                    arm.set_gripper_error(g);
                }
                // Parameters that do not parse get the "parameter error" treatment via None.
                let cmd = Command::decode(req.register, &req.params).ok().flatten();
                arm.handle(cmd)
            });
            let resp = Response {
                tid: req.tid,
                protocol: req.protocol,
                register: req.register,
                status: reply.status,
                payload: reply.payload,
            };
            if stream.write_all(&resp.encode()).is_err() {
                return;
            }
        }
    }
}

fn push_reports(mut stream: TcpStream, shared: &Shared, period: Duration, rich: bool) {
    let epoch = shared.faults.report_epoch.load(Ordering::SeqCst);
    // A peer that stops reading would block the write forever once its buffers fill.
    let _ = stream.set_write_timeout(Some(REPORT_WRITE_TIMEOUT));
    let mut next = Instant::now();
    loop {
        if shared.stop.load(Ordering::SeqCst)
            || shared.faults.report_epoch.load(Ordering::SeqCst) != epoch
        {
            let _ = stream.shutdown(std::net::Shutdown::Both);
            return;
        }
        let frame = shared.with_arm(|arm| {
            if rich {
                arm.rich_report().encode()
            } else {
                arm.real_report().encode()
            }
        });
        if stream.write_all(&frame).is_err() {
            return;
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}
