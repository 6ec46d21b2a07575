//! The learner of "Finetuning Offline World Models in the Real World": the TD-MPC world model with
//! IQL-style value learning, the uncertainty-regularised planner, replay with balanced
//! offline/online sampling, and the pretraining, finetuning, evaluation and cloning loops, on
//! libtorch through `tch`. This crate owns everything that touches tensors, in five groups that
//! import only downwards: [`model`] (the networks, losses, update step, optimiser, planner),
//! [`data`] (the held-out split, replay, batches, model inputs), [`diagnosis`] (the model report's
//! measurements), [`runs`] (pretraining, finetuning, cloning,
//! checkpoints, acting and evaluation, metrics) and [`experiments`] (the paper's reproduction,
//! its tables and report). Beside them: configurations ([`config`]), devices ([`device`]), the
//! process-wide runtime settings ([`runtime`]), the benchmark against PyTorch eager ([`bench`]),
//! the per-part profile ([`profile`]) and the FLOP count ([`flops`]).

pub mod bench;
pub mod cli;
pub mod config;
pub mod data;
pub mod device;
pub mod diagnosis;
pub mod error;
pub mod experiments;
pub mod flops;
pub mod model;
pub mod profile;
pub mod runs;
pub mod runtime;

pub use device::{DeviceChoice, DeviceReport};
pub use error::LearnError;
pub use tch::Device;
