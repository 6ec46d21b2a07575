//! The sim's cameras as a [`FrameSource`]: each call renders the scene as it is now (colour, and
//! depth when asked for) from every camera of the task, at the configured size. The pixels
//! depend only on the scene, so a seed gives the same frames every run.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::render::{render_rgbd, Camera};
use crate::scene::Scene;
use fowm_camera::frame::{Frame, FrameSet, PixelFormat, StreamKind, TimeDomain};
use fowm_camera::source::{CameraError, FrameSource};

/// Where the sim cameras get the scene from (the simulated controller's world, or a scene the
/// caller owns). `None` means the scene is gone (the controller shut down).
pub type SceneFeed = Box<dyn FnMut() -> Option<Scene> + Send>;

/// Rendered cameras over a live scene.
pub struct SimCameras {
    cameras: Vec<Camera>,
    depth: bool,
    feed: SceneFeed,
    frame_number: u64,
}

impl SimCameras {
    /// Cameras named `names` (`front`, `top`) at `size` × `size`, with depth if `depth`, reading
    /// the scene from `feed`.
    pub fn new(names: &[&str], size: usize, depth: bool, feed: SceneFeed) -> Self {
        SimCameras {
            cameras: Camera::for_names(names, size),
            depth,
            feed,
            frame_number: 0,
        }
    }

    /// The cameras, with their calibration.
    pub fn cameras_used(&self) -> &[Camera] {
        &self.cameras
    }

    /// Renders `scene` from every camera into a frame set numbered `frame_number`.
    pub fn capture(&self, scene: &Scene, frame_number: u64) -> FrameSet {
        let host_time_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let mut frames = Vec::new();
        for cam in &self.cameras {
            let (rgb, depth) = render_rgbd(scene, cam);
            let model = cam.model();
            let base = Frame {
                camera: cam.name.to_string(),
                kind: StreamKind::Color,
                format: PixelFormat::Rgb8,
                width: rgb.width,
                height: rgb.height,
                stride: rgb.width * 3,
                data: rgb.rgb,
                frame_number,
                device_time_ms: host_time_ns as f64 / 1e6,
                domain: TimeDomain::Simulated,
                host_time_ns,
                intrinsics: model.intrinsics,
                depth_units: 0.001,
            };
            if self.depth {
                let data = depth.mm.iter().flat_map(|d| d.to_le_bytes()).collect();
                let d = Frame {
                    kind: StreamKind::Depth,
                    format: PixelFormat::Z16,
                    stride: depth.width * 2,
                    data,
                    ..base.clone()
                };
                frames.push(base);
                frames.push(d);
            } else {
                frames.push(base);
            }
        }
        FrameSet { frames }
    }
}

impl FrameSource for SimCameras {
    fn cameras(&self) -> Vec<String> {
        self.cameras.iter().map(|c| c.name.to_string()).collect()
    }

    fn next(&mut self, _timeout: Duration) -> Result<FrameSet, CameraError> {
        let scene = (self.feed)().ok_or_else(|| CameraError::Disconnected {
            camera: self.cameras().join("+"),
            reason: "the simulated scene is gone".into(),
        })?;
        self.frame_number += 1;
        Ok(self.capture(&scene, self.frame_number))
    }

    fn dropped(&self) -> u64 {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::TaskSpec;

    #[test]
    fn renders_every_camera_with_depth_deterministically() {
        let spec = TaskSpec::parse("kitchen", "base").unwrap();
        let scene = spec.start(3);
        let s = scene.clone();
        let mut cams = SimCameras::new(spec.cameras(), 84, true, Box::new(move || Some(s.clone())));
        let a = cams.next(Duration::from_secs(1)).unwrap();
        let b = cams.next(Duration::from_secs(1)).unwrap();
        assert_eq!(a.frames.len(), 4, "front + top, colour + depth");
        let (fa, fb) = (
            a.get("top", StreamKind::Color).unwrap(),
            b.get("top", StreamKind::Color).unwrap(),
        );
        assert_eq!(fa.data, fb.data, "same scene, same pixels");
        assert_eq!((fa.frame_number, fb.frame_number), (1, 2));
        let d = a.get("top", StreamKind::Depth).unwrap();
        // The top camera is 1000 mm above the table's centre.
        let centre = d.depth_mm(42, 42).unwrap();
        assert!((990.0..=1010.0).contains(&centre), "{centre}");
        // A scene that is gone is a disconnect, not a hang.
        let mut gone = SimCameras::new(&["front"], 84, false, Box::new(|| None));
        assert!(matches!(
            gone.next(Duration::from_millis(10)),
            Err(CameraError::Disconnected { .. })
        ));
    }
}
