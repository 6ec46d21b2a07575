//! The one trait every camera implements, so the recorder and the rig read RealSense, the sim's
//! renderer or a replayed episode through the same code.

use std::time::Duration;

use crate::frame::FrameSet;

/// What can go wrong reading a camera.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// No frame arrived in time.
    #[error("camera {camera}: no frame within {timeout:?}")]
    Timeout {
        /// The camera.
        camera: String,
        /// How long we waited.
        timeout: Duration,
    },
    /// The device went away (unplugged, USB reset) or the stream ended.
    #[error("camera {camera} disconnected: {reason}")]
    Disconnected {
        /// The camera.
        camera: String,
        /// What the driver said.
        reason: String,
    },
    /// The device cannot give the configuration asked for.
    #[error("camera {camera}: cannot configure {what}: {reason}")]
    Configuration {
        /// The camera.
        camera: String,
        /// What was asked for.
        what: String,
        /// Why not.
        reason: String,
    },
    /// The driver gave a frame we cannot use (wrong format, short buffer).
    #[error("camera {camera}: bad frame: {reason}")]
    BadFrame {
        /// The camera.
        camera: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A source of frame sets: one call, one capture instant.
pub trait FrameSource: Send {
    /// The camera names this source delivers, in the order of each set's frames.
    fn cameras(&self) -> Vec<String>;

    /// The next frame set, waiting at most `timeout`. Frames are owned: the driver's buffers are
    /// released before this returns.
    fn next(&mut self, timeout: Duration) -> Result<FrameSet, CameraError>;

    /// Frames the device skipped so far (frame-number gaps), per the source's own counting.
    fn dropped(&self) -> u64;

    /// Frames skipped so far, per camera.
    fn drops(&self) -> Vec<(String, u64)> {
        let cams = self.cameras();
        let n = self.dropped();
        // A single-camera source owns all its drops; a multi-camera one overrides this.
        cams.into_iter()
            .enumerate()
            .map(|(i, c)| (c, if i == 0 { n } else { 0 }))
            .collect()
    }
}
