//! Cameras: the owned [`Frame`] every source emits, the [`FrameSource`] trait the recorder and rig
//! read through, camera calibration ([`CameraModel`]), the centre-crop-and-resize step that turns
//! a 640×480 capture into the pipeline's square images (with its intrinsics rescaled), frame-number
//! drop counting, and, behind the off-by-default `realsense` feature, Intel RealSense through
//! librealsense. The simulator's rendered cameras implement [`FrameSource`] in `fowm-sim`.

pub mod calibration;
pub mod crop;
pub mod drops;
pub mod frame;
#[cfg(feature = "realsense")]
pub mod realsense;
pub mod set;
pub mod source;

pub use calibration::{CameraModel, CameraPose, Intrinsics};
pub use crop::SquareCrop;
pub use drops::FrameCounter;
pub use frame::{Frame, FrameSet, PixelFormat, StreamKind, TimeDomain};
pub use set::CameraSet;
pub use source::{CameraError, FrameSource};
