//! Several cameras read as one source: each call takes the next frame set from every camera in
//! turn and merges them, so a rig with a front and a top camera sees both at each step.

use std::time::Duration;

use crate::frame::FrameSet;
use crate::source::{CameraError, FrameSource};

/// Cameras read together.
pub struct CameraSet {
    cameras: Vec<Box<dyn FrameSource>>,
}

impl CameraSet {
    /// The cameras, in the order their frames appear.
    pub fn new(cameras: Vec<Box<dyn FrameSource>>) -> Self {
        CameraSet { cameras }
    }
}

impl FrameSource for CameraSet {
    fn cameras(&self) -> Vec<String> {
        self.cameras.iter().flat_map(|c| c.cameras()).collect()
    }

    fn next(&mut self, timeout: Duration) -> Result<FrameSet, CameraError> {
        let mut out = FrameSet::default();
        for c in &mut self.cameras {
            out.frames.extend(c.next(timeout)?.frames);
        }
        Ok(out)
    }

    fn dropped(&self) -> u64 {
        self.cameras.iter().map(|c| c.dropped()).sum()
    }

    fn drops(&self) -> Vec<(String, u64)> {
        self.cameras.iter().flat_map(|c| c.drops()).collect()
    }
}
