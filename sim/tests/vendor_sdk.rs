//! The unmodified vendor Python SDK (xarm-python-sdk 1.18.4, installed into the test venv by
//! scripts/setup) drives the simulated controller: connect, enable, move with `set_position(...,
//! wait=True)`, read `get_position()`, drive the gripper, stream servo steps, emergency stop (the
//! sequence of docs/xarm-protocol.md §9). The SDK only knows the real report ports, so this test
//! serves 30002; the command port is free and handed to the SDK through its config.

use std::process::Command;

use fowm_sim::{ControllerConfig, SimController};
use fowm_testkit::python::test_python;

const SMOKE: &str = r#"
import sys, time
from xarm.core.config.x_config import XCONF
XCONF.SocketConf.TCP_CONTROL_PORT = int(sys.argv[1])
from xarm.wrapper import XArmAPI


def say(line):
    # One write per line: the SDK's own threads print too, and an unbuffered print's separate
    # writes of its parts can be split by theirs.
    sys.stdout.write(line + '\n')
    sys.stdout.flush()


arm = XArmAPI('127.0.0.1', is_radian=False, forbid_uds=True)
assert arm.connected, 'not connected'
say(f'version {arm.version}')
say(f'axis {arm.axis}')
codes = {}
codes['motion_enable'] = arm.motion_enable(enable=True)
codes['set_mode'] = arm.set_mode(0)
codes['set_state'] = arm.set_state(0)
time.sleep(0.3)
code, pos = arm.get_position()
codes['get_position'] = code
say(f'start {[round(v, 2) for v in pos]}')
codes['set_position'] = arm.set_position(x=400, y=20, z=230, roll=180, pitch=0, yaw=0, speed=200, wait=True)
code, pos = arm.get_position()
say(f'after {[round(v, 2) for v in pos]}')
codes['set_gripper_mode'] = arm.set_gripper_mode(0)
codes['set_gripper_enable'] = arm.set_gripper_enable(True)
codes['set_gripper_speed'] = arm.set_gripper_speed(3000)
codes['set_gripper_position'] = arm.set_gripper_position(400, wait=True)
code, g = arm.get_gripper_position()
codes['get_gripper_position'] = code
say(f'gripper {round(g)}')
codes['servo_mode'] = arm.set_mode(1)
codes['servo_state'] = arm.set_state(0)
time.sleep(0.2)
for i in range(10):
    codes['set_servo_cartesian'] = arm.set_servo_cartesian([400, 20 + i, 230, 180, 0, 0])
    time.sleep(0.01)
arm.emergency_stop()
code, state = arm.get_state()
say(f'state {state}')
arm.disconnect()
bad = {k: v for k, v in codes.items() if v != 0}
say('codes ' + ('all 0' if not bad else str(bad)))
"#;

#[test]
fn the_vendor_sdk_drives_the_simulated_controller() {
    let cfg = ControllerConfig {
        rich_port: Some(30002),
        ..ControllerConfig::loopback_any_port()
    };
    let sim =
        SimController::start(cfg).expect("serve 30002 (is another simulated controller running?)");
    let out = Command::new(test_python())
        .arg("-c")
        .arg(SMOKE)
        .arg(sim.command_addr().port().to_string())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "SDK script failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("axis 7"), "{stdout}");
    assert!(
        stdout.contains("start [350.0, 0.0, 250.0, 180.0"),
        "{stdout}"
    );
    assert!(stdout.contains("after [400.0, 20.0, 230.0"), "{stdout}");
    assert!(stdout.contains("gripper 400"), "{stdout}");
    assert!(stdout.contains("state 4"), "{stdout}");
    assert!(stdout.contains("codes all 0"), "{stdout}\n{stderr}");
    let pose = sim.with_arm(|a| a.pose());
    assert!(
        (pose[1] - 29.0).abs() < 1.0,
        "servo steps moved the arm: {pose:?}"
    );
}
