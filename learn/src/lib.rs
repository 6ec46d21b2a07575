//! The learner of "Finetuning Offline World Models in the Real World": the TD-MPC world model with
//! IQL-style value learning, the uncertainty-regularised planner, replay with balanced
//! offline/online sampling, and the pretraining, finetuning, evaluation and cloning loops, on
//! libtorch through `tch`. This crate owns everything that touches tensors: the model (`model`),
//! the update's losses (`losses`) and step (`agent`, `optim`), the planner (`planner`), replay
//! (`replay`, `trainer`), configurations (`config`), checkpoints, a trained model acting on a rig
//! (`inputs`, `actor`, `evaluate`), the offline and online loops (`pretrain`, `finetune`),
//! behaviour cloning (`bc`), the run's metrics, plots and progress line, success tables
//! (`table`), the benchmark against PyTorch eager (`bench`), and the reproduction of the paper's
//! sim experiments with its report (`reproduce`, `results`).

pub mod actor;
pub mod agent;
pub mod bc;
pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod device;
pub mod error;
pub mod evaluate;
pub mod finetune;
pub mod flops;
pub mod inputs;
pub mod losses;
pub mod metrics;
pub mod model;
pub mod optim;
pub mod planner;
pub mod plot;
pub mod pretrain;
pub mod profile;
pub mod progress;
pub mod replay;
pub mod reproduce;
pub mod results;
pub mod runtime;
pub mod table;
pub mod trainer;

pub use device::{DeviceChoice, DeviceReport};
pub use error::LearnError;
pub use tch::Device;
