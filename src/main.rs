//! `fowm`: the one command. A thin shell: it parses arguments (each crate owns its own clap
//! types), calls the library crates, and prints. All behaviour lives in the crates.

// First, so that its printing macros are in scope in the other modules.
#[macro_use]
mod output;

mod catalog_cmd;
mod cli;
mod convert_cmd;
mod episode_cmd;
mod learn_cmd;
mod record_cmd;
mod sim_cmd;

use std::process::ExitCode;

use clap::Parser;

use cli::{Cli, Command};

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Allocator, OpenMP and thread settings for tensor work. Commands that run a model (learning,
    // or recording with a checkpoint's policy) re-execute once with OpenMP's settings; parsing
    // made no thread.
    let tensor_work = match &cli.command {
        Command::Learn(_) => true,
        Command::Record(_) => std::env::args().any(|a| a.contains("checkpoint:")),
        _ => false,
    };
    fowm_learn::runtime::prepare_process(tensor_work);
    let result = match &cli.command {
        Command::Catalog(args) => catalog_cmd::run(&cli, args),
        Command::Episode(args) => episode_cmd::run(&cli, args),
        Command::Learn(args) => learn_cmd::run(&cli, args),
        Command::Sim(args) => sim_cmd::run(&cli, args),
        Command::Record(args) => record_cmd::run(&cli, args),
        Command::Convert(args) => convert_cmd::run(&cli, args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(1)
        }
    }
}
