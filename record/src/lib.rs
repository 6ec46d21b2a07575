//! Devices and the recorder: the xArm TCP client and its safety envelope, cameras (synthetic, and
//! RealSense behind the off-by-default `realsense` feature), the simulated rig (a simulated xArm
//! controller speaking the real protocol, a scene, a renderer, the paper's tasks), success
//! detectors, teleoperation inputs, scripted policies, the MCAP episode writer and crash recovery.
//! Episodes it records are catalogued through `fowm-catalog`.
//!
//! So far it holds [`xarm`]'s wire protocol (frames, status, registers, codes, versions,
//! reports); the client, the simulated controller, cameras, detectors and the recorder follow.

pub mod cli;
pub mod sim;
pub mod xarm;
