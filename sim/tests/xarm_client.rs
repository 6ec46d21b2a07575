//! The xArm client against the simulated controller over real TCP on loopback: every register the
//! client uses, both control styles, the gripper, the report stream, and each injected fault
//! ending in a clear error and a stopped arm.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use fowm_schemas::{MillimetresPerSecond as Speed, MillimetresPerSecond2 as Acc};
use fowm_sim::arm::{state, START_POSE};
use fowm_sim::{ControllerConfig, SimController};
use fowm_xarm::client::{ClientConfig, XArmClient, XarmError};
use fowm_xarm::envelope::{Envelope, EnvelopeConfig};

fn sim() -> SimController {
    SimController::start(ControllerConfig::loopback_any_port()).unwrap()
}

fn client(sim: &SimController, timeout_ms: u64) -> XArmClient {
    let cfg = ClientConfig {
        host: "127.0.0.1".into(),
        command_port: sim.command_addr().port(),
        report_port: sim.real_addr().map(|a| a.port()),
        timeout: Duration::from_millis(timeout_ms),
        enable_timeout: Duration::from_millis(timeout_ms),
        motion_timeout: Duration::from_secs(5),
    };
    XArmClient::connect(cfg, Envelope::new(EnvelopeConfig::default()).unwrap()).unwrap()
}

const DOWN: [f32; 3] = [std::f32::consts::PI, 0.0, 0.0];

fn at(x: f32, y: f32, z: f32) -> [f32; 6] {
    [x, y, z, DOWN[0], DOWN[1], DOWN[2]]
}

#[test]
fn connects_as_an_xarm7_and_reads_every_register() {
    let s = sim();
    let mut c = client(&s, 1000);
    assert_eq!((c.version().axes, c.version().number), (7, (2, 6, 0)));
    assert_eq!(c.state().unwrap(), state::STOPPED, "power-up state");
    assert_eq!(c.error_warning().unwrap(), (0, 0));
    assert_eq!(c.position().unwrap(), START_POSE);
    assert_eq!(c.joint_angles().unwrap().len(), 7);
    c.bring_up(0).unwrap();
    assert_eq!(c.state().unwrap(), state::READY);
    c.clean_warning().unwrap();
    c.emergency_stop().unwrap();
    assert_eq!(c.state().unwrap(), state::STOPPED);
}

#[test]
fn position_steps_arrive_and_clamps_are_reported() {
    let s = sim();
    let mut c = client(&s, 1000);
    c.bring_up(0).unwrap();
    let clamps = c
        .step_to(at(380.0, 20.0, 240.0), Speed(200.0), Acc(2000.0))
        .unwrap();
    assert!(clamps.is_empty());
    let p = c.position().unwrap();
    assert!(
        (p[0] - 380.0).abs() < 1e-3 && (p[1] - 20.0).abs() < 1e-3,
        "{p:?}"
    );
    // Far outside the box: clamped to the box and to one step.
    let clamps = c
        .step_to(at(380.0, 20.0, 2000.0), Speed(200.0), Acc(2000.0))
        .unwrap();
    let what: Vec<_> = clamps.iter().map(|c| c.what).collect();
    assert_eq!(what, ["z", "step"]);
    let p = c.position().unwrap();
    assert!((p[2] - 290.0).abs() < 1e-2, "50 mm up from 240: {p:?}");
}

#[test]
fn servo_streaming_follows_targets() {
    let s = sim();
    let mut c = client(&s, 1000);
    c.bring_up(1).unwrap();
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < Duration::from_millis(500) {
        c.servo_to(at(360.0, 0.0, 250.0), Speed(100.0), Acc(2000.0))
            .unwrap();
        n += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    let p = c.position().unwrap();
    assert!(
        (p[0] - 360.0).abs() < 1e-2,
        "reached after {n} steps: {p:?}"
    );
}

#[test]
fn the_gripper_moves_and_reports() {
    let s = sim();
    let mut c = client(&s, 1000);
    c.gripper_enable(true).unwrap();
    c.gripper_speed(3000).unwrap();
    let target = c.envelope().gripper(400).unwrap();
    c.gripper_move(target).unwrap();
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(c.gripper_position().unwrap(), 400);
    assert_eq!(c.gripper_error().unwrap(), 0);
    s.faults().gripper_error.store(20, Ordering::SeqCst);
    let e = c
        .gripper_move(c.envelope().gripper(100).unwrap())
        .unwrap_err();
    assert!(matches!(e, XarmError::Gripper { code: 20, .. }), "{e}");
}

#[test]
fn reports_stream_and_survive_a_dropped_socket() {
    let s = sim();
    let c = client(&s, 1000);
    let wait = |c: &XArmClient| {
        let t = Instant::now();
        loop {
            if let Some((r, age)) = c.latest_report() {
                if age < Duration::from_millis(100) {
                    return r;
                }
            }
            assert!(t.elapsed() < Duration::from_secs(3), "no fresh report");
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    let r = wait(&c);
    assert_eq!(r.arm.pose, START_POSE);
    s.faults().drop_report_connections();
    std::thread::sleep(Duration::from_millis(200));
    wait(&c);
}

#[test]
fn controller_errors_stop_the_arm_and_say_what_happened() {
    for code in [21u8, 23, 31] {
        let s = sim();
        let mut c = client(&s, 1000);
        c.bring_up(0).unwrap();
        s.faults().error_on_motion.store(code, Ordering::SeqCst);
        let e = c
            .step_to(at(380.0, 0.0, 250.0), Speed(100.0), Acc(1000.0))
            .unwrap_err();
        match &e {
            XarmError::Controller { code: got, meaning } => {
                assert_eq!(*got, code);
                assert!(!meaning.contains("unknown"), "{e}");
            }
            other => panic!("code {code}: {other}"),
        }
        assert_eq!(s.with_arm(|a| a.state()), state::STOPPED);
        // Motion stays refused until the error is cleared and the arm brought up again.
        let e = c
            .step_to(at(380.0, 0.0, 250.0), Speed(100.0), Acc(1000.0))
            .unwrap_err();
        assert!(matches!(e, XarmError::Controller { .. }), "{e}");
        c.clean_error().unwrap();
        c.bring_up(0).unwrap();
        c.step_to(at(380.0, 0.0, 250.0), Speed(100.0), Acc(1000.0))
            .unwrap();
    }
}

#[test]
fn no_reply_and_slow_replies_time_out_without_confusing_later_calls() {
    let s = sim();
    let mut c = client(&s, 150);
    s.faults().no_reply.store(true, Ordering::SeqCst);
    let t = Instant::now();
    let e = c.state().unwrap_err();
    assert!(
        matches!(
            e,
            XarmError::Timeout {
                register: "get_state",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        t.elapsed() < Duration::from_millis(500),
        "bounded by the timeout"
    );
    s.faults().no_reply.store(false, Ordering::SeqCst);
    // A slow reply arrives after its call gave up; the next call must not take it for its own.
    s.faults().reply_delay_ms.store(300, Ordering::SeqCst);
    assert!(matches!(c.position(), Err(XarmError::Timeout { .. })));
    s.faults().reply_delay_ms.store(0, Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(c.state().unwrap(), state::STOPPED);
}

#[test]
fn a_dropped_connection_is_reported_and_repaired() {
    let s = sim();
    let mut c = client(&s, 500);
    c.bring_up(0).unwrap();
    s.faults().drop_command_connections();
    std::thread::sleep(Duration::from_millis(100));
    let e = c.state().unwrap_err();
    assert!(matches!(e, XarmError::Disconnected { .. }), "{e}");
    assert!(!c.is_connected());
    assert!(matches!(c.position(), Err(XarmError::Disconnected { .. })));
    c.reconnect().unwrap();
    assert_eq!(
        c.state().unwrap(),
        state::READY,
        "the controller kept its state"
    );
}

#[test]
fn nothing_listening_is_a_connect_error() {
    let s = sim();
    let port = s.command_addr().port();
    s.shutdown();
    let cfg = ClientConfig {
        command_port: port,
        report_port: None,
        ..ClientConfig::new("127.0.0.1")
    };
    let e = XArmClient::connect(cfg, Envelope::new(EnvelopeConfig::default()).unwrap())
        .err()
        .unwrap();
    assert!(matches!(e, XarmError::Connect { .. }), "{e}");
    assert!(e.to_string().contains(&port.to_string()));
}

#[test]
fn a_pick_driven_through_the_client_scores_in_the_scene() {
    use fowm_sim::task::TaskSpec;
    let spec = TaskSpec::parse("pick", "base").unwrap();
    let s = SimController::start(ControllerConfig {
        task: Some((spec, 7)),
        ..ControllerConfig::loopback_any_port()
    })
    .unwrap();
    let mut c = client(&s, 1000);
    let grip = s
        .with_scene(|_, scene| scene.objects[0].grip_point())
        .unwrap();
    assert_eq!(s.with_scene(|t, scene| t.reward(scene)), Some(0.0));
    c.bring_up(0).unwrap();
    c.gripper_enable(true).unwrap();
    c.gripper_speed(3000).unwrap();
    let go = |c: &mut XArmClient, p: [f32; 3]| {
        for _ in 0..40 {
            c.step_to(at(p[0], p[1], p[2]), Speed(250.0), Acc(2000.0))
                .unwrap();
            let now = c.position().unwrap();
            if (0..3).all(|i| (now[i] - p[i]).abs() < 0.5) {
                return;
            }
        }
        panic!("did not reach {p:?}");
    };
    go(&mut c, [grip[0], grip[1], grip[2] + 60.0]);
    go(&mut c, grip);
    c.gripper_move(c.envelope().gripper(0).unwrap()).unwrap();
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(
        s.with_scene(|t, scene| t.reward(scene)),
        Some(0.5),
        "grasped"
    );
    let width = s
        .with_scene(|_, scene| scene.objects[0].grip_width)
        .unwrap();
    let reported = c.gripper_position().unwrap();
    assert!(
        (reported as f32 - width * 10.0).abs() <= 1.0,
        "the fingers stall on the prism: {reported}"
    );
    go(&mut c, [grip[0], grip[1], grip[2] + 70.0]);
    assert_eq!(
        s.with_scene(|t, scene| t.reward(scene)),
        Some(1.0),
        "lifted"
    );
}

/// Whether the controller closed `s` within `within` (a read gives end of file or a reset).
fn closed_by_peer(s: &mut std::net::TcpStream, within: Duration) -> bool {
    use std::io::Read;
    s.set_read_timeout(Some(within)).unwrap();
    let mut b = [0u8; 64];
    let deadline = Instant::now() + within;
    loop {
        match s.read(&mut b) {
            Ok(0) => return true,
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return true,
            Err(_) => return false,
        }
        if Instant::now() > deadline {
            return false;
        }
    }
}

/// A peer opening connections without limit, or holding them silent, cannot pin the controller's
/// threads: past the cap a connection is closed at once, and silent ones are closed after the idle
/// timeout; then a real client still connects.
#[test]
fn the_controller_caps_connections_and_closes_silent_ones() {
    let s = SimController::start(ControllerConfig {
        max_connections: 2,
        idle_timeout: Duration::from_millis(600),
        ..ControllerConfig::loopback_any_port()
    })
    .unwrap();
    let addr = s.command_addr();
    let mut a = std::net::TcpStream::connect(addr).unwrap();
    let mut b = std::net::TcpStream::connect(addr).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let mut extra = std::net::TcpStream::connect(addr).unwrap();
    assert!(
        closed_by_peer(&mut extra, Duration::from_millis(400)),
        "a third connection is closed at once"
    );
    assert!(
        !closed_by_peer(&mut a, Duration::from_millis(50)),
        "the first two are served"
    );
    assert!(
        closed_by_peer(&mut a, Duration::from_secs(3)),
        "silent: closed"
    );
    assert!(
        closed_by_peer(&mut b, Duration::from_secs(3)),
        "silent: closed"
    );
    std::thread::sleep(Duration::from_millis(100));
    let mut c = client(&s, 1000);
    assert_eq!(c.version().axes, 7);
    c.position().unwrap();
}

/// One lockstep run of a grasp made while the arm is still descending: `slices` is how the
/// 400 ms after the commands are cut into [`SimController::run_for`] calls, and `meddle` looks
/// at the world between them (as a report stream or a camera does).
fn grasp_in_lockstep(
    slices: &[u64],
    meddle: bool,
) -> (Vec<f32>, f32, Vec<[f32; 3]>, Option<usize>) {
    use fowm_sim::task::TaskSpec;
    let spec = TaskSpec::parse("pick", "base").unwrap();
    let s = SimController::start(ControllerConfig {
        task: Some((spec, 7)),
        lockstep: true,
        ..ControllerConfig::loopback_any_port()
    })
    .unwrap();
    assert!(s.is_lockstep());
    let mut c = client(&s, 1000);
    let grip = s
        .with_scene(|_, scene| scene.objects[0].grip_point())
        .unwrap();
    c.bring_up(0).unwrap();
    c.gripper_enable(true).unwrap();
    c.gripper_speed(3000).unwrap();
    // The envelope cuts a move into steps of at most its step length: one per call.
    for _ in 0..40 {
        c.line_to(
            at(grip[0], grip[1], grip[2] + 30.0),
            Speed(250.0),
            Acc(2000.0),
        )
        .unwrap();
        if c.is_idle().unwrap() {
            break;
        }
        // Wall time passes, simulated time does not: the arm has not moved.
        let before = c.position().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(
            c.position().unwrap(),
            before,
            "lockstep time moved by itself"
        );
        s.run_for(Duration::from_secs(1));
        assert!(c.is_idle().unwrap(), "a 1 s run_for lets a step finish");
    }
    let p = c.position().unwrap();
    assert!(
        (p[2] - grip[2] - 30.0).abs() < 0.5,
        "above the object: {p:?}"
    );
    // Down onto the object while the fingers close: where the grasp happens depends on when the
    // fingers pass the object's width, so on how time is integrated.
    c.line_to(at(grip[0], grip[1], grip[2]), Speed(250.0), Acc(2000.0))
        .unwrap();
    c.gripper_move(c.envelope().gripper(0).unwrap()).unwrap();
    for &ms in slices {
        s.run_for(Duration::from_millis(ms));
        if meddle {
            let _ = c.position().unwrap();
            let _ = s.with_scene(|_, scene| scene.clone());
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let pose = c.position().unwrap().to_vec();
    let gripper = s.with_arm(|a| a.gripper_position());
    let objects = s
        .with_scene(|_, scene| scene.objects.iter().map(|o| o.position).collect())
        .unwrap();
    let held = s.with_scene(|_, scene| scene.held).unwrap();
    (pose, gripper, objects, held)
}

#[test]
fn in_lockstep_the_same_commands_give_the_same_world_however_time_is_sliced() {
    let whole = grasp_in_lockstep(&[400], false);
    let sliced = grasp_in_lockstep(&[5; 80], true);
    let uneven = grasp_in_lockstep(&[3, 7, 90, 1, 150, 149], true);
    assert_eq!(whole, sliced, "80 slices of 5 ms with looks in between");
    assert_eq!(whole, uneven, "uneven slices off the physics grid");
    assert!(
        whole.3.is_some(),
        "the descending grasp holds the object: {whole:?}"
    );
}
