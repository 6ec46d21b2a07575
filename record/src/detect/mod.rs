//! Success detectors: the sparse rewards of the paper's tasks computed from observations, as the
//! real robot computes them (the paper uses hand-designed detectors), never from the sim's ground
//! truth. Each detector reads an [`Observation`] and returns a [`Detection`]: the reward level,
//! success, a confidence, and its own name and version so a catalogued label says what made it.
//!
//! - reach ([`reach::ReachDetector`]): the blue target found in the front image and placed on the
//!   table plane; the held red object found in colour and depth below the gripper, its axis fitted;
//!   success when the axis is over the target square.
//! - pick ([`pick::PickDetector`]): the gripper opening says something is held; the colour between
//!   the fingers says it is the task's object; its bottom edge in depth says how high it is.
//! - kitchen ([`kitchen::KitchenDetector`]): the pot's top face found in the top camera's colour and
//!   depth: in the sink when its centre is over the sink and it sits below the table top; grasped
//!   when the gripper holds something and the pot hangs where its handle puts it.
//!
//! Each also estimates the environment state, where the task's objects are
//! ([`environment::EnvironmentState`]), which is recorded beside the verdict.
//!
//! Geometry the detectors are configured with (the table height, the sink's place, object sizes)
//! is what a person measures once on the real rig; [`DetectorConfig::for_task`] gives the sim's.

pub mod bench;
pub mod cloud;
pub mod colour;
pub mod environment;
pub mod kitchen;
pub mod pick;
pub mod reach;

pub use environment::EnvironmentState;

use crate::observation::Observation;
use fowm_sim::scene::Area;
use fowm_sim::task::{TaskKind, TaskSpec, Variant};

/// A detector's verdict on one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The reward level: 0, 0.5 or 1 (reach: 0 or 1).
    pub reward: f32,
    /// Whether this is the task's top level.
    pub success: bool,
    /// How sure the detector is, 0–1: 0.5 on a decision boundary, 1 well clear of it, lower
    /// still when what it looks for is hidden.
    pub confidence: f32,
    /// The detector's name.
    pub detector: &'static str,
    /// The detector's version: bumped whenever its verdicts can change.
    pub version: u32,
}

/// Why a detector could not run at all.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DetectError {
    /// The observation lacks a camera or stream the detector needs.
    #[error("detector {detector} needs the {stream} stream of camera {camera:?}, which the observation lacks")]
    MissingStream {
        /// The detector.
        detector: &'static str,
        /// The camera.
        camera: &'static str,
        /// `color` or `depth`.
        stream: &'static str,
    },
}

/// A success detector.
pub trait Detector: Send + Sync {
    /// Its name.
    fn name(&self) -> &'static str;
    /// Its version.
    fn version(&self) -> u32;
    /// Its verdict on `obs`.
    fn detect(&self, obs: &Observation) -> Result<Detection, DetectError>;
    /// Where the task's objects are in `obs` ([`EnvironmentState`]).
    fn environment(&self, obs: &Observation) -> Result<EnvironmentState, DetectError>;
}

/// The measured geometry of a rig that detectors rely on.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    /// Height of the table top, mm.
    pub table_z: f32,
    /// Half side of the reach target square, mm.
    pub target_half: f32,
    /// Height of the reach target's surface (a sheet on the table), mm.
    pub target_z: f32,
    /// Radius of the held object's body (reach: for the axis fit), mm.
    pub held_radius: f32,
    /// Lift above the table that counts as lifted (pick), mm.
    pub lift_mm: f32,
    /// Colour of the object the task is about (pick).
    pub object_colour: colour::ColourClass,
    /// The sink (kitchen).
    pub sink: Option<Area>,
    /// Height of the pot (kitchen), mm.
    pub pot_height: f32,
    /// Where the pot's centre is relative to the end-effector when held by its handle, mm.
    pub handle_offset: [f32; 2],
    /// Gripper openings between these two mean the fingers stopped on something, mm.
    pub holding_range: (f32, f32),
}

impl DetectorConfig {
    /// The sim rig's geometry for `spec`.
    pub fn for_task(spec: TaskSpec) -> Self {
        let z = fowm_sim::scene::TABLE_Z;
        DetectorConfig {
            table_z: z,
            target_half: 30.0,
            target_z: z + 0.5,
            // The bottle's body is round (20 mm). The prism's faces lie between its inner
            // (21.65 mm) and outer (25 mm) radius; a point on a face is on average 22.85 mm
            // from the axis.
            held_radius: if spec.variant == Variant::Shape {
                20.0
            } else {
                22.85
            },
            lift_mm: fowm_sim::task::LIFT_MM,
            object_colour: if spec.kind == TaskKind::Pick && spec.variant == Variant::Colour {
                colour::ColourClass::Green
            } else {
                colour::ColourClass::Red
            },
            sink: (spec.kind == TaskKind::Kitchen).then_some(Area {
                centre: [420.0, 80.0],
                half: [70.0, 60.0],
                z: z - 80.0,
            }),
            pot_height: 50.0,
            handle_offset: [80.0, 0.0],
            holding_range: (8.0, 75.0),
        }
    }
}

/// The detector for a task.
pub fn for_task(spec: TaskSpec) -> Box<dyn Detector> {
    let cfg = DetectorConfig::for_task(spec);
    match spec.kind {
        TaskKind::Reach => Box::new(reach::ReachDetector::new(cfg)),
        TaskKind::Pick => Box::new(pick::PickDetector::new(cfg)),
        TaskKind::Kitchen => Box::new(kitchen::KitchenDetector::new(cfg)),
    }
}

impl EnvironmentState {
    /// `detector`'s estimate: `values` for the task's `names`.
    pub fn of(detector: &dyn Detector, names: &'static [&'static str], values: Vec<f32>) -> Self {
        debug_assert_eq!(names.len(), values.len());
        EnvironmentState {
            detector: detector.name(),
            version: detector.version(),
            names,
            values,
        }
    }
}

impl Detection {
    /// `detector`'s verdict of `reward` (success is the top level, 1).
    pub fn of(detector: &dyn Detector, reward: f32, confidence: f32) -> Self {
        Detection {
            reward,
            success: reward >= 1.0,
            confidence,
            detector: detector.name(),
            version: detector.version(),
        }
    }
}

/// Camera `camera`'s view in `obs`, which must carry depth as well as colour.
pub(crate) fn rgbd_view<'a>(
    obs: &'a Observation,
    detector: &'static str,
    camera: &'static str,
) -> Result<&'a crate::observation::CameraView, DetectError> {
    let missing = |stream| DetectError::MissingStream {
        detector,
        camera,
        stream,
    };
    let view = obs.view(camera).ok_or(missing("color"))?;
    if view.depth.is_none() {
        return Err(missing("depth"));
    }
    Ok(view)
}

/// Whether the gripper's fingers stopped on something while closing.
pub(crate) fn holding(obs: &Observation, cfg: &DetectorConfig) -> bool {
    let p = &obs.proprio;
    let open = p.gripper_opening.get();
    open > cfg.holding_range.0 && open < cfg.holding_range.1 && p.gripper_command.get() < open - 2.0
}

/// Confidence from a signed margin to a decision boundary: 0.5 on it, 1 at `scale` or more away.
pub(crate) fn margin_confidence(margin: f32, scale: f32) -> f32 {
    (0.5 + 0.5 * (margin.abs() / scale)).min(1.0)
}
