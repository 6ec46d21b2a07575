//! Rigs: what a recorder or learner acts on. A rig resets to a start state, takes one action per
//! control step, and returns what it then observes with the success detector's verdict. The real
//! rig is an xArm client, cameras and the detector; the sim rig is the same client over TCP to
//! the simulated controller started in-process, with rendered cameras and the same detector. The
//! learner never knows which one it drives.

pub mod action;
pub mod arm;
pub mod open;
pub mod real;
pub mod sim;

use fowm_schemas::CameraSpec;

use crate::detect::{DetectError, Detection};
use crate::observation::Observation;
use fowm_camera::CameraError;
use fowm_sim::task::TaskSpec;
use fowm_xarm::client::XarmError;
use fowm_xarm::envelope::EnvelopeError;

pub use action::ActionSpace;
pub use arm::{ArmRig, ArmRigConfig};
pub use open::{open, OpenError};
pub use real::{RealRig, RealRigConfig};
pub use sim::{SimRig, SimRigConfig};

/// Where an episode starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// A start state drawn from a seed (the sim), or wherever the operator put things (real).
    Seed(u64),
    /// One of the task's fixed evaluation starts, by index.
    Eval(usize),
}

/// What one step gives back.
#[derive(Debug, Clone)]
pub struct Transition {
    /// What the rig observes after the step.
    pub observation: Observation,
    /// The detector's verdict on that observation.
    pub detection: Detection,
    /// Whether the safety envelope had to clamp the commanded motion.
    pub clamped: bool,
    /// Whether the step ran past its slot in the control schedule.
    pub overrun: bool,
}

/// What can stop a rig.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The robot (controller error, lost connection, timeout); the arm has been stopped.
    #[error("robot: {0}")]
    Robot(#[from] XarmError),
    /// The safety envelope refused a command.
    #[error("safety envelope: {0}")]
    Envelope(#[from] EnvelopeError),
    /// A camera stopped delivering or failed.
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
    /// The detector could not run on the observation.
    #[error("detector: {0}")]
    Detector(#[from] DetectError),
    /// An action of the wrong size or with a non-finite value.
    #[error("action {action:?} does not fit the task's {dim}-dimensional action space")]
    BadAction {
        /// The action given.
        action: Vec<f32>,
        /// The task's action size.
        dim: usize,
    },
    /// A start the rig cannot take.
    #[error("cannot start at {0}")]
    BadStart(String),
    /// The simulated controller could not be started.
    #[error("starting the simulated controller: {0}")]
    Sim(std::io::Error),
}

/// A rig.
pub trait Rig: Send {
    /// The task and variant it is set up for.
    fn spec(&self) -> TaskSpec;
    /// A description of the robot for episode metadata (`sim-xarm7`, `xarm7@192.168.1.222`).
    fn robot(&self) -> String;
    /// The cameras, for episode metadata.
    fn cameras(&self) -> Vec<CameraSpec>;
    /// Control steps per second of rig time.
    fn fps(&self) -> f64;
    /// Resets to `start` and returns the first observation.
    fn reset(&mut self, start: Start) -> Result<Transition, RigError>;
    /// Takes one action and returns what follows.
    fn step(&mut self, action: &[f32]) -> Result<Transition, RigError>;
    /// Real-time robot state reports received since the last call (for recording at the
    /// report rate), each with its host arrival time in ns since the Unix epoch.
    fn drain_reports(&mut self) -> Vec<(fowm_xarm::report::RealReport, u64)>;
    /// Camera frames dropped so far (frame-number gaps), all cameras together.
    fn dropped_frames(&self) -> u64;
    /// The same per camera.
    fn camera_drops(&self) -> Vec<(String, u64)>;
    /// Stops the arm (an episode ended early, or the program is quitting).
    fn stop(&mut self);
    /// Whether its control steps are paced by the wall clock, so that a step whose computation
    /// takes longer than its slot overruns: a real arm always, the sim unless in lockstep. An
    /// episode on a paced rig claims the machine from batch work ([`crate::acting`]).
    fn paced(&self) -> bool;
}
