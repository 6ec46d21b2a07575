//! `fowm-learn`: the part of the `fowm` command that runs models, in its own executable because
//! it links libtorch (loading it costs about a second and 500 MB, which no other command should
//! pay). `fowm` hands it the `learn` commands and recordings with a `checkpoint:` policy, with
//! the arguments unchanged; it parses them as `fowm` does, so help and errors read the same.

mod learn_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use fowm_cli::cli::{Globals, EXIT_STATUS};
use fowm_cli::{logging, record_cmd};
use fowm_learn::cli::LearnArgs;
use fowm_record::cli::RecordArgs;

/// Record robot episodes, curate them in a catalog, and learn world models from them.
#[derive(Debug, Parser)]
#[command(
    name = "fowm",
    bin_name = "fowm",
    version,
    about,
    propagate_version = true,
    after_help = EXIT_STATUS
)]
struct LearnerCli {
    #[command(flatten)]
    globals: Globals,
    #[command(subcommand)]
    command: LearnerCommand,
}

/// What `fowm` hands over.
#[derive(Debug, Subcommand)]
enum LearnerCommand {
    /// Record teleoperation, policy and exploration episodes into MCAP files and the catalog.
    Record(RecordArgs),
    /// The FOWM learner: offline pretraining, online finetuning, evaluation.
    Learn(LearnArgs),
    /// Print a shell completion script.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
}

/// The whole command tree as a user types it, `learn` included: `fowm` hands learn commands to
/// this executable unparsed, so its own tree holds only a placeholder there.
fn full_command() -> clap::Command {
    use clap::{Args as _, CommandFactory as _};
    fowm_cli::cli::Cli::command().mut_subcommand("learn", |placeholder| {
        let learn = LearnArgs::augment_args(clap::Command::new("learn"));
        match placeholder.get_about().cloned() {
            Some(about) => learn.about(about),
            None => learn,
        }
    })
}

fn main() -> ExitCode {
    let cli = LearnerCli::parse();
    // Allocator, OpenMP and thread settings for tensor work; the first start re-executes once
    // with OpenMP's settings (parsing made no thread).
    fowm_learn::runtime::prepare_process(true);
    logging::init(cli.globals.verbose, cli.globals.quiet);
    let g = &cli.globals;
    fowm_cli::report(match &cli.command {
        LearnerCommand::Learn(a) => learn_cmd::run(g, a),
        LearnerCommand::Record(a) => record_cmd::run(g, a, Some(&learn_cmd::checkpoint_policy)),
        LearnerCommand::Completions { shell } => {
            // Made in memory first: the generator panics on a write error, and a closed pipe
            // (`fowm completions bash | head`) must end quietly like every other listing.
            let mut script = Vec::new();
            clap_complete::generate(*shell, &mut full_command(), "fowm", &mut script);
            fowm_cli::out!("{}", String::from_utf8_lossy(&script));
            Ok(ExitCode::SUCCESS)
        }
    })
}
