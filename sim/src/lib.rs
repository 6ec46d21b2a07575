//! The simulated rig: the simulated xArm controller, which speaks the real protocol on loopback so
//! that the client that drives a real arm is the code under test, the scene and tasks it acts in,
//! the renderer, and the simulated cameras that render the scene into [`fowm_camera::Frame`]s.

pub mod arm;
pub mod bench;
pub mod camera;
pub mod controller;
pub mod fault;
pub mod render;
pub mod scene;
pub mod task;

pub use controller::{ControllerConfig, SimClockHandle, SimController};
pub use fault::Faults;
