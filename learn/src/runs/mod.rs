//! Runs: what a user starts with `fowm learn pretrain|finetune|bc` and what they leave behind.
//! The offline loop ([`pretrain`]), the online one ([`finetune`]), behaviour cloning ([`bc`]),
//! what all three are made of ([`scaffold`]: run directory, buffer, agent, checkpoints, the
//! catalog run), checkpoints on disk ([`checkpoint`]), a trained model acting on a rig
//! ([`actor`]) and evaluated at the fixed starts ([`evaluate`]), its model report on disk
//! ([`diagnose`]), and the run's metrics and plots ([`metrics`], [`plot`]); the progress line
//! is `fowm_progress`, shared with the rest of fowm.

pub mod actor;
pub mod bc;
pub mod checkpoint;
pub mod diagnose;
pub mod evaluate;
pub mod finetune;
pub mod metrics;
pub mod plot;
pub mod pretrain;
pub mod scaffold;
