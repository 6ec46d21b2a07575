//! Devices and the recorder: the xArm TCP client and its safety envelope, cameras (synthetic, and
//! RealSense behind the off-by-default `realsense` feature), the simulated rig (a simulated xArm
//! controller speaking the real protocol, a scene, a renderer, the paper's tasks), success
//! detectors, teleoperation inputs, scripted policies, the MCAP episode writer and crash recovery.
//! Episodes it records are catalogued through `fowm-catalog`.
//!
//! Modules: [`xarm`] (wire protocol, safety envelope, client), [`sim`] (the simulated controller,
//! scenes, tasks, renderer), [`camera`] (frames, sources, calibration, crop; RealSense behind the
//! feature), [`observation`], [`detect`] (the success detectors), [`rig`] (sim and real rigs),
//! [`policy`] (scripted, exploration, teleoperation), [`episode`] (MCAP files, salvage),
//! [`recorder`] and [`recovery`] (the sweep over crashed recordings).

pub mod camera;
pub mod cli;
pub mod detect;
pub mod episode;
pub mod observation;
pub mod policy;
pub mod rebuild;
pub mod recorder;
pub mod recovery;
pub mod rig;
pub mod sim;
pub mod xarm;
