//! The real rig: an xArm control box on the network, cameras (RealSense behind the `realsense`
//! feature, or any [`FrameSource`]), their measured poses, and the task's detector. A reset moves
//! the arm to the episode's start position (a fixed evaluation position, or the task's home) and
//! then waits for the operator to set the scene by hand, as the paper did.

use std::collections::BTreeMap;
use std::path::Path;

use fowm_schemas::{CameraSpec, MillimetresPerSecond, MillimetresPerSecond2};

use crate::detect::for_task;
use crate::rig::arm::{ArmRig, ArmRigConfig};
use crate::rig::{Rig, RigError, Start, Transition};
use fowm_camera::calibration::{CameraModel, CameraPose, Intrinsics};
use fowm_camera::FrameSource;
use fowm_sim::arm::START_POSE;
use fowm_sim::task::{TaskKind, TaskSpec};
use fowm_xarm::client::{ClientConfig, XArmClient};
use fowm_xarm::envelope::{Envelope, EnvelopeConfig};
use fowm_xarm::gripper;
use fowm_xarm::report::RealReport;

/// Asks the operator something and waits; `false` means they declined (quit).
pub type Prompt = Box<dyn FnMut(&str) -> bool + Send>;

/// Measured camera poses, read from a JSON file of the form
/// `{"front": {"eye": [x, y, z], "look_at": [x, y, z], "up": [0, 0, 1]}, ...}` (mm, robot base
/// frame).
pub fn read_calibration(path: &Path) -> Result<BTreeMap<String, CameraPose>, RigError> {
    let bad = |why: String| RigError::BadStart(format!("calibration {}: {why}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let obj = v
        .as_object()
        .ok_or_else(|| bad("not a JSON object".into()))?;
    let mut out = BTreeMap::new();
    for (name, c) in obj {
        let vec3 = |k: &str| -> Result<[f32; 3], RigError> {
            let a = c[k]
                .as_array()
                .filter(|a| a.len() == 3)
                .ok_or_else(|| bad(format!("{name}.{k} must be [x, y, z]")))?;
            let mut o = [0f32; 3];
            for (i, x) in a.iter().enumerate() {
                o[i] = x
                    .as_f64()
                    .ok_or_else(|| bad(format!("{name}.{k} must hold numbers")))?
                    as f32;
            }
            Ok(o)
        };
        let up = if c.get("up").is_some() {
            vec3("up")?
        } else {
            [0.0, 0.0, 1.0]
        };
        out.insert(
            name.clone(),
            CameraPose::looking_at(vec3("eye")?, vec3("look_at")?, up),
        );
    }
    Ok(out)
}

/// How the real rig is set up.
#[derive(Debug, Clone)]
pub struct RealRigConfig {
    /// The task and variant.
    pub spec: TaskSpec,
    /// The control box's host name or IP.
    pub host: String,
    /// Control steps per second.
    pub fps: f64,
    /// The safety envelope (workspace box: set it for your table).
    pub envelope: EnvelopeConfig,
    /// Each camera's name, device description and measured pose.
    pub cameras: Vec<(String, String, CameraPose)>,
}

/// The real rig.
pub struct RealRig {
    rig: ArmRig,
    cfg: RealRigConfig,
    prompt: Prompt,
}

impl RealRig {
    /// Connects to the arm and wires `cameras` (whose frames name the configured cameras).
    pub fn connect(
        cfg: RealRigConfig,
        cameras: Box<dyn FrameSource>,
        prompt: Prompt,
    ) -> Result<Self, RigError> {
        for name in cfg.spec.cameras() {
            if !cfg.cameras.iter().any(|(n, _, _)| n == name) {
                return Err(RigError::BadStart(format!(
                    "task {} needs a camera named {name}",
                    cfg.spec.kind
                )));
            }
        }
        let client = XArmClient::connect(
            ClientConfig::new(cfg.host.clone()),
            Envelope::new(cfg.envelope.clone())?,
        )?;
        // Intrinsics come from each frame; only the poses matter here.
        let placeholder = Intrinsics {
            fx: 1.0,
            fy: 1.0,
            ppx: 0.0,
            ppy: 0.0,
            width: 1,
            height: 1,
        };
        let poses = cfg
            .cameras
            .iter()
            .map(|(n, _, pose)| {
                (
                    n.clone(),
                    CameraModel {
                        intrinsics: placeholder,
                        pose: *pose,
                    },
                )
            })
            .collect();
        let specs = cfg
            .cameras
            .iter()
            .map(|(n, device, _)| CameraSpec {
                name: n.clone(),
                width: None,
                height: None,
                device: Some(device.clone()),
            })
            .collect();
        let rig = ArmRig::new(
            ArmRigConfig {
                spec: cfg.spec,
                fps: cfg.fps,
                time_scale: 1.0,
                speed: MillimetresPerSecond(150.0),
                acc: MillimetresPerSecond2(1000.0),
                rpy: [START_POSE[3], START_POSE[4], START_POSE[5]],
                robot: format!("xarm7@{}", cfg.host),
                cameras: specs,
            },
            client,
            cameras,
            poses,
            for_task(cfg.spec),
        )?;
        Ok(RealRig { rig, cfg, prompt })
    }
}

impl Rig for RealRig {
    fn spec(&self) -> TaskSpec {
        self.cfg.spec
    }

    fn paced(&self) -> bool {
        true
    }

    fn robot(&self) -> String {
        self.rig.config().robot.clone()
    }

    fn cameras(&self) -> Vec<CameraSpec> {
        self.rig.config().cameras.clone()
    }

    fn fps(&self) -> f64 {
        self.cfg.fps
    }

    fn reset(&mut self, start: Start) -> Result<Transition, RigError> {
        let spec = self.cfg.spec;
        let ee = match start {
            Start::Eval(i) => spec.eval_start(i).ee,
            Start::Seed(_) => [START_POSE[0], START_POSE[1], START_POSE[2]],
        };
        let c = self.rig.client();
        let _ = c.clean_error();
        c.bring_up(0)?;
        let r = [START_POSE[3], START_POSE[4], START_POSE[5]];
        c.step_to(
            [ee[0], ee[1], ee[2], r[0], r[1], r[2]],
            MillimetresPerSecond(100.0),
            MillimetresPerSecond2(500.0),
        )?;
        // Reach starts with the prism in the closed gripper; the others with it open.
        let pulses = if spec.kind == TaskKind::Reach {
            0
        } else {
            gripper::OPEN
        };
        let checked = c.envelope().gripper(pulses)?;
        c.gripper_move(checked)?;
        self.rig.set_gripper_command(pulses as f32);
        let what = match start {
            Start::Eval(i) => format!("evaluation position {i}"),
            Start::Seed(_) => "a start position of your choice".into(),
        };
        if !(self.prompt)(&format!(
            "set the {} scene for {what} (see the README), then press Enter (q to quit)",
            spec.kind
        )) {
            return Err(RigError::BadStart("the operator quit".into()));
        }
        self.rig.restart_schedule();
        let t = self.rig.observe(false, false)?;
        self.rig.drain_reports();
        Ok(t)
    }

    fn step(&mut self, action: &[f32]) -> Result<Transition, RigError> {
        self.rig.step(action)
    }

    fn drain_reports(&mut self) -> Vec<(RealReport, u64)> {
        self.rig.drain_reports()
    }

    fn dropped_frames(&self) -> u64 {
        self.rig.dropped_frames()
    }

    fn camera_drops(&self) -> Vec<(String, u64)> {
        self.rig.camera_drops()
    }

    fn stop(&mut self) {
        self.rig.stop();
    }
}
