//! Handing a command to the learner executable.
//!
//! Everything that runs a model (the `learn` commands, and recording with a `checkpoint:`
//! policy) lives in `fowm-learn`, the executable that links libtorch. `fowm` itself does not link
//! it, so catalog, conversion, episode and recording commands start without loading libtorch
//! (about a second and 500 MB of memory on every start before). For those commands `fowm`
//! replaces itself with `fowm-learn`, found beside it, with the same arguments: same process id,
//! terminal, signals and exit status, as if it had run the command itself.

use std::ffi::OsString;
use std::path::PathBuf;

use fowm_record::cli::RecordCommand;

use crate::cli::{Cli, Command};

/// The learner executable's file name; it is installed beside `fowm`.
pub const LEARNER: &str = "fowm-learn";

/// Whether `cli` is a command that the learner runs.
pub fn runs(cli: &Cli) -> bool {
    match &cli.command {
        // Completions need the learner's own command tree, which only it links.
        Command::Learn(_) | Command::Completions { .. } => true,
        Command::Record(r) => match &r.command {
            RecordCommand::Policy { policy, .. } => policy.starts_with("checkpoint:"),
            _ => false,
        },
        _ => false,
    }
}

/// Whether the raw arguments ask for `fowm help learn ...`, which clap would otherwise answer
/// with the forwarding stub's help instead of the learner's.
pub fn asks_help_for_learn(args: &[OsString]) -> bool {
    let mut words = Vec::new();
    let mut it = args.iter().skip(1).filter_map(|a| a.to_str());
    while let Some(a) = it.next() {
        match a {
            // The global options that take a value in the next argument.
            "--home" | "--catalog" => {
                it.next();
            }
            _ if a.starts_with('-') => {}
            _ => words.push(a),
        }
        if words.len() == 2 {
            break;
        }
    }
    words == ["help", "learn"]
}

/// Where the learner executable is: beside this one.
pub fn path() -> Result<PathBuf, String> {
    let me = std::env::current_exe().map_err(|e| format!("cannot find this executable: {e}"))?;
    let learner = me.with_file_name(LEARNER);
    if learner.is_file() {
        Ok(learner)
    } else {
        Err(format!(
            "this command runs the learner, {LEARNER}, which is not beside {} (looked for {}); \
             `cargo build --release` builds both executables, and an installation needs both",
            me.display(),
            learner.display()
        ))
    }
}

/// Replaces this process with the learner, passing `args` (this process's arguments, the
/// program name first). Returns only if that is impossible, with the reason.
pub fn exec(args: &[OsString]) -> String {
    let learner = match path() {
        Ok(p) => p,
        Err(e) => return e,
    };
    let mut cmd = std::process::Command::new(&learner);
    cmd.args(args.iter().skip(1));
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        // `exec` only returns on failure.
        let e = cmd.exec();
        format!("cannot run {}: {e}", learner.display())
    }
    #[cfg(not(unix))]
    {
        match cmd.status() {
            Ok(s) => std::process::exit(s.code().unwrap_or(crate::cli::EXIT_FAILED as i32)),
            Err(e) => format!("cannot run {}: {e}", learner.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn args(a: &[&str]) -> Vec<OsString> {
        a.iter().map(OsString::from).collect()
    }

    #[test]
    fn learning_and_checkpoint_policies_go_to_the_learner() {
        let parse = |a: &[&str]| Cli::try_parse_from(args(a)).unwrap();
        assert!(runs(&parse(&["fowm", "learn", "devices"])));
        assert!(runs(&parse(&[
            "fowm", "--json", "learn", "pretrain", "--help"
        ])));
        assert!(runs(&parse(&[
            "fowm",
            "record",
            "policy",
            "--task",
            "reach",
            "--policy",
            "checkpoint:runs/a",
        ])));
        assert!(!runs(&parse(&[
            "fowm", "record", "policy", "--task", "reach", "--policy", "scripted",
        ])));
        assert!(!runs(&parse(&["fowm", "catalog", "ls"])));
        assert!(asks_help_for_learn(&args(&[
            "fowm", "help", "learn", "pretrain"
        ])));
        assert!(asks_help_for_learn(&args(&[
            "fowm", "--json", "help", "learn"
        ])));
        assert!(asks_help_for_learn(&args(&[
            "fowm", "--home", "h", "help", "learn"
        ])));
        assert!(!asks_help_for_learn(&args(&["fowm", "help", "catalog"])));
    }
}
