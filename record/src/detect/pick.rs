//! The pick detector: grasped (0.5) when the gripper's fingers stopped on something and what is
//! between them has the task object's colour; lifted (1) when that object's bottom edge, seen in
//! depth below the gripper, is above the lift threshold. The end-effector height alone cannot say
//! this: the grasp height on the object varies from grasp to grasp.

use crate::detect::cloud::{centroid, points};
use crate::detect::environment::{self, seen};
use crate::detect::{
    holding, margin_confidence, rgbd_view, DetectError, Detection, Detector, DetectorConfig,
    EnvironmentState,
};
use crate::observation::Observation;

/// Horizontal radius around the fingers searched for the held object, mm.
const BETWEEN_FINGERS: f32 = 30.0;
/// Vertical half-band around the fingers, mm.
const FINGER_BAND: f32 = 15.0;
/// Colour pixels between the fingers that make it the task's object.
const MIN_PIXELS: usize = 10;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct PickDetector {
    cfg: DetectorConfig,
}

impl PickDetector {
    /// A detector for a rig measured as `cfg`.
    pub fn new(cfg: DetectorConfig) -> Self {
        PickDetector { cfg }
    }

    fn verdict(&self, reward: f32, confidence: f32) -> Detection {
        Detection::of(self, reward, confidence)
    }
}

impl Detector for PickDetector {
    fn name(&self) -> &'static str {
        "pick-grasp-lift"
    }

    fn version(&self) -> u32 {
        1
    }

    fn environment(&self, obs: &Observation) -> Result<EnvironmentState, DetectError> {
        let view = rgbd_view(obs, self.name(), "front")?;
        // The task object's colour only: distractors are other colours.
        let object = centroid(&points(view, self.cfg.object_colour, |_| true));
        Ok(EnvironmentState::of(
            self,
            environment::PICK,
            seen(object).collect(),
        ))
    }

    fn detect(&self, obs: &Observation) -> Result<Detection, DetectError> {
        let view = rgbd_view(obs, self.name(), "front")?;
        if !holding(obs, &self.cfg) {
            return Ok(self.verdict(0.0, 1.0));
        }
        let ee = obs.proprio.ee_mm();
        let class = self.cfg.object_colour;
        let near = |p: [f32; 3]| (p[0] - ee[0]).hypot(p[1] - ee[1]) < BETWEEN_FINGERS;
        let at_fingers = points(view, class, |p| {
            near(p) && (p[2] - ee[2]).abs() < FINGER_BAND
        });
        if at_fingers.len() < MIN_PIXELS {
            // Holding something else (a distractor), or nothing we can see.
            return Ok(self.verdict(0.0, if at_fingers.is_empty() { 0.9 } else { 0.6 }));
        }
        let below = points(view, class, |p| near(p) && p[2] < ee[2] + FINGER_BAND);
        let bottom = below.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
        let margin = bottom - self.cfg.table_z - self.cfg.lift_mm;
        let reward = if margin > 0.0 { 1.0 } else { 0.5 };
        Ok(self.verdict(reward, margin_confidence(margin, 5.0)))
    }
}
