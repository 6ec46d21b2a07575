//! The sim rig: the simulated xArm controller started in-process on loopback, driven through the
//! same TCP client as a real arm, with the sim's rendered cameras (colour and depth) and the same
//! detectors. A reset puts a fresh start state on the table and the arm where it begins, as a
//! person resetting the real rig by hand would.

use fowm_schemas::{CameraSpec, MillimetresPerSecond, MillimetresPerSecond2};

use crate::detect::for_task;
use crate::rig::arm::{ArmRig, ArmRigConfig};
use crate::rig::{Rig, RigError, Start, Transition};
use fowm_sim::arm::START_POSE;
use fowm_sim::camera::SimCameras;
use fowm_sim::scene::MM_PER_PULSE;
use fowm_sim::task::TaskSpec;
use fowm_sim::{ControllerConfig, SimController};
use fowm_xarm::client::{ClientConfig, XArmClient};
use fowm_xarm::envelope::{Envelope, EnvelopeConfig};
use fowm_xarm::report::RealReport;

/// How the sim rig is set up.
#[derive(Debug, Clone)]
pub struct SimRigConfig {
    /// The task and variant.
    pub spec: TaskSpec,
    /// Camera image side, pixels.
    pub image_size: usize,
    /// Control steps per second (sim time).
    pub fps: f64,
    /// Sim seconds per wall second (ignored in lockstep).
    pub time_scale: f64,
    /// Lockstep: every control step is exactly one period of simulated time, however long the
    /// step's computation (a policy's planning, rendering, writing) took, so the same seed and
    /// the same actions give the same episode on any machine under any load, as fast as it
    /// computes. Off, the sim follows the wall clock times `time_scale`, as a real arm would,
    /// and a step that takes longer than its slot overruns.
    pub lockstep: bool,
}

impl SimRigConfig {
    /// The task at 224 pixels, 5 steps per second, real time.
    pub fn new(spec: TaskSpec) -> Self {
        SimRigConfig {
            spec,
            image_size: 224,
            fps: 5.0,
            time_scale: 1.0,
            lockstep: false,
        }
    }
}

/// The simulated rig.
pub struct SimRig {
    // Field order matters: the rig (its client) goes before the controller it talks to.
    rig: ArmRig,
    sim: SimController,
    cfg: SimRigConfig,
}

impl SimRig {
    /// Starts the simulated controller and connects the rig to it.
    pub fn start(cfg: SimRigConfig) -> Result<Self, RigError> {
        let spec = cfg.spec;
        let sim = SimController::start(ControllerConfig {
            task: Some((spec, 0)),
            time_scale: cfg.time_scale as f32,
            lockstep: cfg.lockstep,
            rich_port: None,
            ..ControllerConfig::loopback_any_port()
        })
        .map_err(RigError::Sim)?;
        let client = XArmClient::connect(
            ClientConfig {
                command_port: sim.command_addr().port(),
                report_port: sim.real_addr().map(|a| a.port()),
                ..ClientConfig::new("127.0.0.1")
            },
            Envelope::new(EnvelopeConfig::default())?,
        )?;
        let cameras = SimCameras::new(spec.cameras(), cfg.image_size, true, sim.scene_feed());
        let poses = cameras
            .cameras_used()
            .iter()
            .map(|c| (c.name.to_string(), c.model()))
            .collect();
        let camera_specs = spec
            .cameras()
            .iter()
            .map(|n| CameraSpec {
                name: n.to_string(),
                width: Some(cfg.image_size as u32),
                height: Some(cfg.image_size as u32),
                device: Some("sim".into()),
            })
            .collect();
        let rig = ArmRig::new(
            ArmRigConfig {
                spec,
                fps: cfg.fps,
                time_scale: cfg.time_scale,
                speed: MillimetresPerSecond(250.0),
                acc: MillimetresPerSecond2(2000.0),
                rpy: [START_POSE[3], START_POSE[4], START_POSE[5]],
                robot: "sim-xarm7".into(),
                cameras: camera_specs,
            },
            client,
            Box::new(cameras),
            poses,
            for_task(spec),
        )?;
        let rig = if cfg.lockstep {
            rig.in_lockstep(sim.clock_handle())
        } else {
            rig
        };
        Ok(SimRig { rig, sim, cfg })
    }

    /// The simulated controller (fault injection in tests).
    pub fn controller(&self) -> &SimController {
        &self.sim
    }

    fn with_truth(&self, mut t: Transition) -> Transition {
        t.observation.truth = self.sim.with_scene(|_, s| s.clone());
        t
    }
}

impl Rig for SimRig {
    fn spec(&self) -> TaskSpec {
        self.cfg.spec
    }

    fn paced(&self) -> bool {
        !self.cfg.lockstep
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
        let scene = match start {
            Start::Seed(seed) => spec.start(seed),
            Start::Eval(i) => spec.eval_start(i),
        };
        // Holding something (reach starts so) means fingers commanded shut and stopped on it.
        let pulses = if scene.held.is_some() {
            0.0
        } else {
            (scene.opening / MM_PER_PULSE).round()
        };
        // Clear any error from the last episode, then set the table.
        let c = self.rig.client();
        let _ = c.clean_error();
        let _ = c.clean_warning();
        self.sim.reset_scene(spec, scene);
        let c = self.rig.client();
        c.bring_up(0)?;
        let checked = c.envelope().gripper(pulses as i32)?;
        c.gripper_move(checked)?;
        self.rig.set_gripper_command(pulses);
        self.rig.restart_schedule();
        let t = self.rig.observe(false, false)?;
        // Reports from before the reset belong to no episode.
        self.rig.drain_reports();
        Ok(self.with_truth(t))
    }

    fn step(&mut self, action: &[f32]) -> Result<Transition, RigError> {
        let t = self.rig.step(action)?;
        Ok(self.with_truth(t))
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
