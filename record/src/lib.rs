//! Devices and the recorder: the xArm TCP client and its safety envelope, cameras (synthetic, and
//! RealSense behind the off-by-default `realsense` feature), the simulated rig (a simulated xArm
//! controller speaking the real protocol, a scene, a renderer, the paper's tasks), success
//! detectors, teleoperation inputs, scripted policies, the MCAP episode writer and crash recovery.
//! Episodes it records are catalogued through `fowm-catalog`.
//!
//! This crate is still empty: it arrives with the xArm/sim and recorder issues. Its place in the
//! workspace (and its dependencies on `fowm-schemas` and `fowm-catalog`) is fixed now so the
//! layering holds from the start.
