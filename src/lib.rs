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
pub mod serve_cmd;
pub mod sim_cmd;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Context;

/// Ctrl-C sets the returned flag, which the running command checks to finish the episode or
/// step in progress cleanly (checkpointing where it learns); a second Ctrl-C exits at once.
pub fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || {
        if s.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    })
    .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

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
