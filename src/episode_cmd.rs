//! `fowm episode ...`

use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::cli::Cli;

/// `fowm episode ...`
#[derive(Debug, Args)]
pub struct EpisodeArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: EpisodeCommand,
}

/// The episode subcommands.
#[derive(Debug, Subcommand)]
pub enum EpisodeCommand {
    /// Print the JSON Schema of episode metadata (the record in every episode file and the input
    /// of `fowm catalog add`).
    Schema,
}

pub fn run(_cli: &Cli, args: &EpisodeArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        EpisodeCommand::Schema => {
            let schema = fowm_schemas::episode_metadata_schema();
            println!("{}", serde_json::to_string_pretty(&schema)?);
        }
    }
    Ok(ExitCode::SUCCESS)
}
