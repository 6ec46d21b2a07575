//! The learner of "Finetuning Offline World Models in the Real World": the TD-MPC world model with
//! IQL-style value learning, the uncertainty-regularised planner, replay with balanced
//! offline/online sampling, and the pretrain/finetune/evaluate loops, on libtorch through `tch`.
//! This crate owns everything that touches tensors. So far: the device layer, the world model
//! (`model`), the update's losses (`losses`) and step (`agent`), the planner (`planner`) and
//! prioritised, balanced replay (`replay`); the training loops and commands follow.

pub mod agent;
pub mod cli;
pub mod config;
pub mod device;
pub mod losses;
pub mod model;
pub mod optim;
pub mod planner;
pub mod replay;

pub use device::{DeviceChoice, DeviceReport};
