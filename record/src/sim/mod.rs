//! The simulated rig. So far: the simulated xArm controller, which speaks the real protocol on
//! loopback so that the client that drives a real arm is the code under test.

pub mod arm;
pub mod bench;
pub mod controller;
pub mod fault;
pub mod render;
pub mod scene;
pub mod task;

pub use controller::{ControllerConfig, SimController};
pub use fault::Faults;
