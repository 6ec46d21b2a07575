//! The learner of "Finetuning Offline World Models in the Real World": the TD-MPC world model with
//! IQL-style value learning, the uncertainty-regularised planner, replay with balanced
//! offline/online sampling, and the pretrain/finetune/evaluate loops, on libtorch through `tch`.
//! This crate owns everything that touches tensors; so far it holds the device layer and the
//! world model's architecture.

pub mod cli;
pub mod device;
pub mod losses;
pub mod model;
pub mod planner;

pub use device::{DeviceChoice, DeviceReport};
