//! The `fowm` command's shell, shared by its two executables: argument types, one `run` per
//! subcommand group that calls the library crates and prints, the logger, and the hand-over to
//! the learner. `fowm` (src/main.rs) runs everything that needs no tensors; `fowm-learn`
//! (src/bin/fowm-learn/) links libtorch and runs the `learn` commands and recordings with a
//! learned policy (see [`learner`]). All behaviour lives in the library crates.

// First, so that its printing macros are in scope in the other modules.
#[macro_use]
pub mod output;

pub mod catalog_cmd;
pub mod cli;
pub mod convert_cmd;
pub mod episode_cmd;
pub mod learner;
pub mod logging;
pub mod record_cmd;
pub mod sim_cmd;

use std::process::ExitCode;

/// Prints a failed command's error and its causes; the exit status says it failed.
pub fn report(result: anyhow::Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(cli::EXIT_FAILED)
        }
    }
}
