//! The recorder and what it records with: success detectors, rigs (the simulated one and a real
//! xArm with RealSense cameras), teleoperation inputs, scripted and exploration policies, the MCAP
//! episode format with crash salvage, and the sweep that recovers crashed recordings. Episodes it
//! records are catalogued through `fowm-catalog`. The xArm protocol and client live in
//! `fowm-xarm`, cameras in `fowm-camera`, the simulator in `fowm-sim`.
//!
//! Modules: [`observation`], [`detect`] (the success detectors), [`rig`] (sim and real rigs,
//! opened from a spec), [`policy`] (scripted, exploration, teleoperation), [`episode`] (MCAP files,
//! salvage), [`recorder`] (one episode), [`session`] (several, as the `record` commands run them),
//! [`recovery`] (the sweep over crashed recordings) and [`acting`] (the claim a paced episode
//! holds so that pretraining on the same machine gives way to it).

pub mod acting;
pub mod cli;
pub mod detect;
pub mod episode;
pub mod error;
pub mod live;
pub mod observation;
pub mod policy;
pub mod rebuild;
pub mod recorder;
pub mod recovery;
pub mod rig;
pub mod session;
