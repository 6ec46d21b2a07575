//! Top-level arguments: global options, the subcommand groups and what the exit status means.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use fowm_catalog::cli::CatalogArgs;
use fowm_catalog::Home;
use fowm_convert::cli::ConvertArgs;
use fowm_record::cli::{RecordArgs, SimArgs};

use crate::episode_cmd::EpisodeArgs;

/// Record robot episodes, curate them in a catalog, and learn world models from them.
#[derive(Debug, Parser)]
#[command(
    name = "fowm",
    version,
    about,
    propagate_version = true,
    after_help = EXIT_STATUS
)]
pub struct Cli {
    /// The options every subcommand takes.
    #[command(flatten)]
    pub globals: Globals,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The options every subcommand takes (also parsed by the learner executable, `fowm-learn`).
#[derive(Debug, Clone, Args)]
pub struct Globals {
    /// Data folder: catalog at DIR/catalog.sqlite, episode files under DIR/episodes/.
    #[arg(
        long,
        global = true,
        env = "FOWM_HOME",
        default_value = "./fowm-data",
        value_name = "DIR"
    )]
    pub home: PathBuf,
    /// Catalog: a SQLite file (default DIR/catalog.sqlite under --home), or a lab's PostgreSQL
    /// database as postgres://USER@HOST[:PORT]/DB[?sslmode=…&service=…]. The password comes
    /// from PGPASSWORD, ~/.pgpass or a service file, never from the URL.
    #[arg(long, global = true, env = "FOWM_CATALOG", value_name = "PATH|URL")]
    pub catalog: Option<String>,
    /// Folder episode files are read and written under (default DIR/episodes under --home): a
    /// lab's mounted storage, or the copies `catalog pull` brought here.
    #[arg(long, global = true, env = "FOWM_EPISODES_DIR", value_name = "DIR")]
    pub episodes_dir: Option<PathBuf>,
    /// Print machine-readable JSON instead of tables.
    #[arg(long, global = true)]
    pub json: bool,
    /// Report more on standard error: -v info (what each step does), -vv debug, -vvv trace.
    /// Warnings (safety-envelope clamps, camera drops, lost connections) show by default.
    /// RUST_LOG (e.g. `info,fowm_xarm=debug`) overrides both flags.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// Report less: -q errors only, -qq nothing.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub quiet: u8,
}

impl Globals {
    /// The data folder layout these options name. A catalog URL that carries a password is
    /// refused (without repeating it).
    pub fn home(&self) -> Result<Home, fowm_catalog::CatalogError> {
        let mut home = Home::new(&self.home);
        if let Some(dir) = &self.episodes_dir {
            home = home.with_episodes(dir);
        }
        Ok(match &self.catalog {
            Some(c) => home.with_location(fowm_catalog::Location::parse(c)?),
            None => home,
        })
    }
}

/// What the exit status means, for `--help` (and scripts).
pub const EXIT_STATUS: &str = "Exit status: 0 when the command did what was asked; 1 when a check \
ran and found problems (catalog verify, convert check, record recover); 2 when the command \
failed (bad arguments, a bad query, a damaged or unreadable file, a lost connection), with the \
reason on standard error.";

/// Exit status of a check that ran and found problems.
pub const EXIT_PROBLEMS: u8 = 1;

/// Exit status of a command that failed.
pub const EXIT_FAILED: u8 = 2;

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
    Learn(Forwarded),
    /// The catalog in a web browser: browse and curate episodes, subsets and runs.
    Serve(fowm_web::cli::ServeArgs),
    /// Print a shell completion script, e.g.
    /// `fowm completions bash > ~/.local/share/bash-completion/completions/fowm`.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
}

/// The arguments of a subcommand that the learner executable parses and runs (see
/// [`crate::learner`]): taken as they are, help flags included.
#[derive(Debug, Args)]
#[command(disable_help_flag = true)]
pub struct Forwarded {
    /// Everything after the subcommand's name.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    pub args: Vec<OsString>,
}
