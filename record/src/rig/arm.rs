//! The rig around an xArm: the TCP client (every motion through its safety envelope), a camera
//! source, the task's detector, and the control schedule. Each step sends the end-effector's
//! move by the action's displacement in position mode (mode 0) and the gripper's target, so both
//! move during the step, waits for the arm to arrive and for the step's slot, then reads the pose,
//! the gripper and the cameras and asks the detector. On the sim in lockstep the slot is exactly
//! one control period of simulated time, whatever the computation took.

use std::sync::mpsc::Receiver;
use std::time::Duration;

use fowm_sim::SimClockHandle;

use fowm_schemas::{CameraSpec, Millimetres, MillimetresPerSecond, MillimetresPerSecond2, Radians};

use crate::detect::Detector;
use crate::observation::{Observation, Proprio};
use crate::rig::action::ActionSpace;
use crate::rig::{RigError, Transition};
use fowm_camera::calibration::CameraModel;
use fowm_camera::FrameSource;
use fowm_sim::scene::MM_PER_PULSE;
use fowm_sim::task::TaskSpec;
use fowm_xarm::client::{TimedReport, XArmClient};
use fowm_xarm::pacer::Pacer;

/// How long a camera may take to deliver a frame set before the episode is aborted.
pub const CAMERA_TIMEOUT: Duration = Duration::from_secs(2);

/// In lockstep, how much simulated time a move may take past its step before it is stopped.
pub const LOCKSTEP_MOTION_TIMEOUT: Duration = Duration::from_secs(10);

/// In lockstep, how much simulated time passes between looks at a move that overran its step
/// (the wall-clock client polls every 20 ms too).
const LOCKSTEP_POLL: Duration = Duration::from_millis(20);

/// How the rig keeps time between control steps.
enum Schedule {
    /// Real time (or the sim's scaled wall clock): each step starts at its slot.
    Wall(Pacer),
    /// The sim in lockstep: each step lets exactly one control period of simulated time pass.
    Lockstep(SimClockHandle),
}

/// How an arm rig is set up.
#[derive(Debug, Clone)]
pub struct ArmRigConfig {
    /// The task.
    pub spec: TaskSpec,
    /// Control steps per second (rig time).
    pub fps: f64,
    /// Rig seconds per wall second (1 on a real arm; the sim may run faster).
    pub time_scale: f64,
    /// Linear speed of each step.
    pub speed: MillimetresPerSecond,
    /// Linear acceleration of each step.
    pub acc: MillimetresPerSecond2,
    /// Tool orientation held throughout (roll, pitch, yaw; gripper pointing down).
    pub rpy: [f32; 3],
    /// Robot description for metadata.
    pub robot: String,
    /// Cameras for metadata.
    pub cameras: Vec<CameraSpec>,
}

/// An xArm with cameras and a detector.
pub struct ArmRig {
    cfg: ArmRigConfig,
    client: XArmClient,
    cameras: Box<dyn FrameSource>,
    poses: Vec<(String, CameraModel)>,
    detector: Box<dyn Detector>,
    actions: ActionSpace,
    schedule: Schedule,
    gripper_cmd: f32,
    reports: Option<Receiver<TimedReport>>,
    /// The end-effector position the last observation read, which the next step moves from
    /// (the client re-reads the live position for the envelope's checks).
    observed: Option<[f32; 3]>,
}

impl ArmRig {
    /// Brings the arm up in position mode, enables the gripper, and wires the cameras.
    pub fn new(
        cfg: ArmRigConfig,
        mut client: XArmClient,
        cameras: Box<dyn FrameSource>,
        poses: Vec<(String, CameraModel)>,
        detector: Box<dyn Detector>,
    ) -> Result<Self, RigError> {
        client.bring_up(0)?;
        client.gripper_enable(true)?;
        client.gripper_speed(3000)?;
        let reports = client.subscribe_reports(1024);
        let gripper_cmd = client.gripper_position()? as f32;
        Ok(ArmRig {
            schedule: Schedule::Wall(Pacer::new(cfg.fps * cfg.time_scale)),
            actions: ActionSpace { spec: cfg.spec },
            cfg,
            client,
            cameras,
            poses,
            detector,
            gripper_cmd,
            reports,
            observed: None,
        })
    }

    /// Drives the simulated controller behind `clock` in lockstep: each step lets exactly one
    /// control period of simulated time pass instead of waiting for a wall-clock slot (the
    /// controller must have been started with `lockstep`).
    pub fn in_lockstep(mut self, clock: SimClockHandle) -> Self {
        self.schedule = Schedule::Lockstep(clock);
        self
    }

    /// The configuration.
    pub fn config(&self) -> &ArmRigConfig {
        &self.cfg
    }

    /// The client, for resets that move the arm.
    pub fn client(&mut self) -> &mut XArmClient {
        &mut self.client
    }

    /// Records the gripper target the rig last sent (a reset may have placed it).
    pub fn set_gripper_command(&mut self, pulses: f32) {
        self.gripper_cmd = pulses;
    }

    /// Restarts the control schedule (after a reset, which takes its own time).
    pub fn restart_schedule(&mut self) {
        if let Schedule::Wall(pacer) = &mut self.schedule {
            *pacer = Pacer::new(self.cfg.fps * self.cfg.time_scale);
            pacer.wait();
        }
    }

    /// Reads pose, gripper and cameras, and judges the observation.
    pub fn observe(&mut self, clamped: bool, overrun: bool) -> Result<Transition, RigError> {
        let pose = self.client.position()?;
        self.observed = Some([pose[0], pose[1], pose[2]]);
        let opening = self.client.gripper_position()? as f32 * MM_PER_PULSE;
        let frames = self.cameras.next(CAMERA_TIMEOUT)?;
        let proprio = Proprio {
            ee: [pose[0], pose[1], pose[2]].map(Millimetres),
            rpy: [pose[3], pose[4], pose[5]].map(Radians),
            gripper_opening: Millimetres(opening),
            gripper_command: Millimetres(self.gripper_cmd * MM_PER_PULSE),
        };
        let mut observation = Observation::new(proprio, frames, &self.poses);
        let detection = self.detector.detect(&observation)?;
        observation.environment = Some(self.detector.environment(&observation)?);
        Ok(Transition {
            observation,
            detection,
            clamped,
            overrun,
        })
    }

    /// One control step.
    pub fn step(&mut self, action: &[f32]) -> Result<Transition, RigError> {
        if !self.actions.fits(action) {
            return Err(RigError::BadAction {
                action: action.to_vec(),
                dim: self.actions.dim(),
            });
        }
        let (delta, gripper) = self.actions.decode(action);
        let p = match self.observed {
            Some(p) => p,
            None => {
                let p = self.client.position()?;
                [p[0], p[1], p[2]]
            }
        };
        let r = self.cfg.rpy;
        let target = [
            p[0] + delta[0],
            p[1] + delta[1],
            p[2] + delta[2],
            r[0],
            r[1],
            r[2],
        ];
        let moving = delta.iter().any(|d| d.abs() > 1e-3);
        let clamps = if moving {
            self.client.line_to(target, self.cfg.speed, self.cfg.acc)?
        } else {
            Vec::new()
        };
        // The gripper is its own device on the tool bus: it moves while the arm does.
        if let Some(g) = gripper {
            if (g - self.gripper_cmd).abs() >= 1.0 {
                let checked = self.client.envelope().gripper(g.round() as i32)?;
                self.client.gripper_move(checked)?;
                self.gripper_cmd = g.round();
            }
        }
        let overrun = match &mut self.schedule {
            Schedule::Wall(pacer) => {
                if moving {
                    self.client.wait_until_idle()?;
                }
                pacer.wait().overrun
            }
            Schedule::Lockstep(clock) => {
                clock.run_for(Duration::from_secs_f64(1.0 / self.cfg.fps));
                let mut late = Duration::ZERO;
                // A move longer than its step runs on into the next slot, as on a wall clock.
                while moving && !self.client.is_idle()? {
                    if late >= LOCKSTEP_MOTION_TIMEOUT {
                        let _ = self.client.emergency_stop();
                        return Err(fowm_xarm::client::XarmError::MotionTimeout(late).into());
                    }
                    clock.run_for(LOCKSTEP_POLL);
                    late += LOCKSTEP_POLL;
                }
                !late.is_zero()
            }
        };
        self.observe(!clamps.is_empty(), overrun)
    }

    /// Reports received since the last call.
    pub fn drain_reports(&mut self) -> Vec<TimedReport> {
        self.reports
            .as_ref()
            .map(|rx| rx.try_iter().collect())
            .unwrap_or_default()
    }

    /// Camera frames dropped so far, all cameras.
    pub fn dropped_frames(&self) -> u64 {
        self.cameras.dropped()
    }

    /// Camera frames dropped so far, per camera.
    pub fn camera_drops(&self) -> Vec<(String, u64)> {
        self.cameras.drops()
    }

    /// Stops the arm.
    pub fn stop(&mut self) {
        let _ = self.client.emergency_stop();
    }
}
