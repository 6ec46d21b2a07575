//! Command-line arguments of `fowm learn`, parsed here and executed by the `fowm` binary.

use clap::{Args, Subcommand};

/// `fowm learn ...`
#[derive(Debug, Args)]
#[command(about = "The FOWM learner: offline pretraining, online finetuning, evaluation")]
pub struct LearnArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: LearnCommand,
}

/// The learn subcommands.
#[derive(Debug, Subcommand)]
pub enum LearnCommand {
    /// Show what libtorch finds here: CUDA devices, cuDNN, CPU threads, and where --device auto runs.
    Devices,
}
