//! `fowm`: the one command. It parses arguments, hands commands that run a model to the learner
//! executable (`fowm-learn`, which links libtorch), and runs the rest through the library crates.

use std::process::ExitCode;

use clap::Parser;

use fowm_cli::cli::{Cli, Command, EXIT_FAILED};
use fowm_cli::{
    catalog_cmd, convert_cmd, episode_cmd, learner, logging, record_cmd, serve_cmd, sim_cmd,
};

fn main() -> ExitCode {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    if learner::asks_help_for_learn(&args) {
        return handed_over(&args);
    }
    let cli = Cli::parse_from(&args);
    if learner::runs(&cli) {
        return handed_over(&args);
    }
    logging::init(cli.globals.verbose, cli.globals.quiet);
    let g = &cli.globals;
    fowm_cli::report(match &cli.command {
        Command::Catalog(a) => catalog_cmd::run(g, a),
        Command::Episode(a) => episode_cmd::run(g, a),
        Command::Sim(a) => sim_cmd::run(g, a),
        Command::Record(a) => record_cmd::run(g, a, None),
        Command::Convert(a) => convert_cmd::run(g, a),
        Command::Serve(a) => serve_cmd::run(g, a),
        Command::Learn(_) | Command::Completions { .. } => {
            unreachable!("the learner runs learn commands and completions")
        }
    })
}

/// Runs the learner in this process's place; returns only if it cannot.
fn handed_over(args: &[std::ffi::OsString]) -> ExitCode {
    let why = learner::exec(args);
    eprintln!("error: {why}");
    ExitCode::from(EXIT_FAILED)
}
