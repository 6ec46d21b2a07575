//! The reach detector: is the held red object over the blue target?
//!
//! The target is found by colour in the front image and placed on the table plane (it is flat on
//! the table, so no depth is needed; pixels are weighted by the table area they cover, so the far
//! side of the square does not count more than the near side). The held object is the red that
//! depth puts below the gripper and above anything standing on the table; its vertical axis is
//! fitted to the lower half of those points, so an object held off its axis (the bottle, held by
//! its neck) is judged by where its bottom is, not where the gripper is.

use crate::detect::cloud::{centroid, fit_axis, on_plane, points};
use crate::detect::colour::ColourClass;
use crate::detect::environment::{self, seen};
use crate::detect::{
    holding, margin_confidence, rgbd_view, DetectError, Detection, Detector, DetectorConfig,
    EnvironmentState,
};
use crate::observation::{CameraView, Observation};

/// Objects standing on the table are lower than this above it, mm; a held object hangs higher.
const STANDING_MAX: f32 = 65.0;
/// How far from the gripper a held object's points can be, horizontally, mm.
const HELD_REACH: f32 = 100.0;
/// How much of the held object's height (from its bottom) the axis fit uses, mm.
const FIT_BAND: f32 = 30.0;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct ReachDetector {
    cfg: DetectorConfig,
}

impl ReachDetector {
    /// A detector for a rig measured as `cfg`.
    pub fn new(cfg: DetectorConfig) -> Self {
        ReachDetector { cfg }
    }

    fn verdict(&self, over: bool, confidence: f32) -> Detection {
        Detection::of(self, if over { 1.0 } else { 0.0 }, confidence)
    }

    /// The held object's axis (x, y), if it is seen.
    pub fn held_axis(&self, obs: &Observation) -> Result<Option<[f32; 2]>, DetectError> {
        let view = rgbd_view(obs, self.name(), "front")?;
        let ee = obs.proprio.ee_mm();
        let floor = self.cfg.table_z + STANDING_MAX;
        let pts = points(view, ColourClass::Red, |p| {
            p[2] > floor && p[2] < ee[2] + 40.0 && (p[0] - ee[0]).hypot(p[1] - ee[1]) < HELD_REACH
        });
        if pts.len() < 12 {
            return Ok(None);
        }
        let bottom = pts.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
        let low: Vec<[f32; 3]> = pts
            .into_iter()
            .filter(|p| p[2] < bottom + FIT_BAND)
            .collect();
        // Start behind the visible surface, away from the camera.
        let n = low.len() as f32;
        let mean = [
            low.iter().map(|p| p[0]).sum::<f32>() / n,
            low.iter().map(|p| p[1]).sum::<f32>() / n,
        ];
        let eye = view.model.pose.eye;
        let away = [mean[0] - eye[0], mean[1] - eye[1]];
        let l = away[0].hypot(away[1]).max(1e-3);
        let r = self.cfg.held_radius;
        let start = [
            mean[0] + away[0] / l * r * 0.7,
            mean[1] + away[1] / l * r * 0.7,
        ];
        Ok(Some(fit_axis(&low, r, start)))
    }
}

impl ReachDetector {
    /// The target's centre (x, y) and the area of it seen or hidden behind something (mm²).
    ///
    /// Something standing in front of the target hides part of it and would pull a plain
    /// centroid away from the hidden side; so pixels whose depth shows an occluder above the
    /// table, and whose ray meets the table inside the square as estimated so far, count as
    /// target too, and the estimate is refined a few times.
    pub fn target(&self, view: &CameraView) -> Option<([f32; 2], f32)> {
        let (mut centre, _) = on_plane(view, ColourClass::Blue, self.cfg.target_z)?;
        let depth = view.depth.as_ref()?;
        let c = &view.color;
        let z = self.cfg.target_z;
        let half = self.cfg.target_half;
        let mut blue = Vec::new();
        let mut hidden = Vec::new();
        for y in 0..c.height {
            for x in 0..c.width {
                let Some((p, a)) = view.model.on_plane(x, y, z) else {
                    continue;
                };
                if ColourClass::Blue.matches(c.rgb(x, y)) {
                    blue.push((p, a));
                } else if let Some(d) = depth.depth_mm(x, y) {
                    if view.model.point(x, y, d)[2] > z + 3.0 {
                        hidden.push((p, a));
                    }
                }
            }
        }
        let mut area = 0.0;
        for _ in 0..4 {
            let inside =
                |p: &[f32; 3]| (p[0] - centre[0]).abs() <= half && (p[1] - centre[1]).abs() <= half;
            let (mut sx, mut sy, mut sa) = (0.0f64, 0.0f64, 0.0f64);
            for (p, a) in blue.iter().chain(hidden.iter().filter(|(p, _)| inside(p))) {
                sx += (p[0] * a) as f64;
                sy += (p[1] * a) as f64;
                sa += *a as f64;
            }
            if sa <= 0.0 {
                return None;
            }
            centre = [(sx / sa) as f32, (sy / sa) as f32];
            area = sa as f32;
        }
        Some((centre, area))
    }
}

impl Detector for ReachDetector {
    fn name(&self) -> &'static str {
        "reach-object-over-target"
    }

    fn version(&self) -> u32 {
        1
    }

    fn environment(&self, obs: &Observation) -> Result<EnvironmentState, DetectError> {
        let axis = self.held_axis(obs)?;
        let view = rgbd_view(obs, self.name(), "front")?;
        // Not held (or hidden under the gripper): where the red body is, seen at all.
        let object = axis
            .or_else(|| centroid(&points(view, ColourClass::Red, |_| true)).map(|c| [c[0], c[1]]));
        let target = self.target(view).map(|(c, _)| c);
        let values = seen(object).chain(seen(target)).collect();
        Ok(EnvironmentState::of(self, environment::REACH, values))
    }

    fn detect(&self, obs: &Observation) -> Result<Detection, DetectError> {
        let axis = self.held_axis(obs)?;
        if !holding(obs, &self.cfg) {
            return Ok(self.verdict(false, 1.0));
        }
        let view = rgbd_view(obs, self.name(), "front")?;
        let half = self.cfg.target_half;
        let target = self.target(view);
        let (Some(axis), Some((centre, area))) = (axis, target) else {
            // The object or the target is hidden (under the arm, out of view): not a success,
            // and not a confident "no" either.
            return Ok(self.verdict(false, 0.3));
        };
        let full = 4.0 * half * half;
        if area < 0.25 * full {
            return Ok(self.verdict(false, 0.3));
        }
        let margin = (half - (axis[0] - centre[0]).abs()).min(half - (axis[1] - centre[1]).abs());
        let seen = (area / full).min(1.0);
        Ok(self.verdict(
            margin >= 0.0,
            margin_confidence(margin, 4.0) * seen.max(0.5),
        ))
    }
}
