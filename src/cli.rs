//! Top-level arguments: global options and the subcommand groups.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use fowm_catalog::cli::CatalogArgs;
use fowm_catalog::Home;
use fowm_convert::cli::ConvertArgs;
use fowm_learn::cli::LearnArgs;
use fowm_record::cli::{RecordArgs, SimArgs};

use crate::episode_cmd::EpisodeArgs;

/// Record robot episodes, curate them in a catalog, and learn world models from them.
#[derive(Debug, Parser)]
#[command(name = "fowm", version, about, propagate_version = true)]
pub struct Cli {
    /// Data folder: catalog at DIR/catalog.sqlite, episode files under DIR/episodes/.
    #[arg(
        long,
        global = true,
        env = "FOWM_HOME",
        default_value = "./fowm-data",
        value_name = "DIR"
    )]
    pub home: PathBuf,
    /// Catalog database file (default DIR/catalog.sqlite under --home).
    #[arg(long, global = true, env = "FOWM_CATALOG", value_name = "PATH")]
    pub catalog: Option<PathBuf>,
    /// Print machine-readable JSON instead of tables.
    #[arg(long, global = true)]
    pub json: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// The data folder layout these options name.
    pub fn home(&self) -> Home {
        let home = Home::new(&self.home);
        match &self.catalog {
            Some(c) => home.with_catalog(c),
            None => home,
        }
    }
}

/// The subcommand groups.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The simulated xArm rig: a controller speaking the real protocol, scenes, rendered cameras.
    Sim(SimArgs),
    /// Record teleoperation, policy and exploration episodes into MCAP files and the catalog.
    Record(RecordArgs),
    /// Look at episode files; print the episode metadata JSON Schema.
    Episode(EpisodeArgs),
    /// Curate episodes: add, list, query, tag, subsets, stats, verify.
    Catalog(CatalogArgs),
    /// Turn catalog subsets into LeRobot v3 datasets and replay buffers.
    Convert(ConvertArgs),
    /// The FOWM learner: offline pretraining, online finetuning, evaluation.
    Learn(LearnArgs),
}
