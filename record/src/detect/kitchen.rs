//! The kitchen detector, from the top camera: the pot is found by its colour (the teapot's
//! differs in hue, not just brightness), its top face by depth, its centre as that face's
//! centroid. In the sink (1) when the centre is over the sink and the top face is below where a
//! pot standing on the table has it; grasped (0.5) when the gripper holds something and the pot
//! hangs where its handle puts it relative to the fingers.

use crate::detect::cloud::points;
use crate::detect::colour::ColourClass;
use crate::detect::environment::{self, seen};
use crate::detect::{
    holding, margin_confidence, rgbd_view, DetectError, Detection, Detector, DetectorConfig,
    EnvironmentState,
};
use crate::observation::Observation;

/// Depth band below the highest pot point that counts as its top face, mm.
const TOP_BAND: f32 = 4.0;
/// How far the pot's centre may be from where its handle puts it, when held, mm.
const HANDLE_TOLERANCE: f32 = 20.0;
/// Top-view pot pixels below which the pot counts as hidden.
const MIN_PIXELS: usize = 30;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct KitchenDetector {
    cfg: DetectorConfig,
}

impl KitchenDetector {
    /// A detector for a rig measured as `cfg`.
    pub fn new(cfg: DetectorConfig) -> Self {
        KitchenDetector { cfg }
    }

    fn verdict(&self, reward: f32, confidence: f32) -> Detection {
        Detection::of(self, reward, confidence)
    }

    /// The pot's top-face centre (x, y) and height, if seen.
    pub fn pot(&self, obs: &Observation) -> Result<Option<([f32; 2], f32)>, DetectError> {
        let view = rgbd_view(obs, self.name(), "top")?;
        let pts = points(view, ColourClass::Pot, |_| true);
        if pts.len() < MIN_PIXELS {
            return Ok(None);
        }
        let top = pts.iter().map(|p| p[2]).fold(f32::NEG_INFINITY, f32::max);
        let face: Vec<&[f32; 3]> = pts.iter().filter(|p| p[2] > top - TOP_BAND).collect();
        let n = face.len() as f32;
        let c = [
            face.iter().map(|p| p[0]).sum::<f32>() / n,
            face.iter().map(|p| p[1]).sum::<f32>() / n,
        ];
        Ok(Some((c, top)))
    }
}

impl Detector for KitchenDetector {
    fn name(&self) -> &'static str {
        "kitchen-pot-in-sink"
    }

    fn version(&self) -> u32 {
        1
    }

    fn environment(&self, obs: &Observation) -> Result<EnvironmentState, DetectError> {
        let pot = self.pot(obs)?.map(|(c, top)| [c[0], c[1], top]);
        let sink = self.cfg.sink.map_or([0.0; 2], |a| a.centre);
        let values = seen(pot).chain(sink).collect();
        Ok(EnvironmentState::of(self, environment::KITCHEN, values))
    }

    fn detect(&self, obs: &Observation) -> Result<Detection, DetectError> {
        let Some((centre, top)) = self.pot(obs)? else {
            return Ok(self.verdict(0.0, 0.3));
        };
        // A pot standing on the table has its top at table + height; in the sink it is lower.
        let depth_margin = self.cfg.table_z + self.cfg.pot_height - 10.0 - top;
        if let Some(sink) = self.cfg.sink {
            let over = (sink.half[0] - (centre[0] - sink.centre[0]).abs())
                .min(sink.half[1] - (centre[1] - sink.centre[1]).abs());
            if over >= 0.0 && depth_margin > 0.0 {
                return Ok(self.verdict(1.0, margin_confidence(over.min(depth_margin), 5.0)));
            }
        }
        if holding(obs, &self.cfg) {
            let ee = obs.proprio.ee_mm();
            let want = [
                ee[0] + self.cfg.handle_offset[0],
                ee[1] + self.cfg.handle_offset[1],
            ];
            let off = (centre[0] - want[0]).hypot(centre[1] - want[1]);
            let margin = HANDLE_TOLERANCE - off;
            if margin >= 0.0 {
                return Ok(self.verdict(0.5, margin_confidence(margin, 10.0)));
            }
            return Ok(self.verdict(0.0, margin_confidence(margin, 10.0)));
        }
        Ok(self.verdict(0.0, 1.0))
    }
}
