//! The process's logger: what the library crates report through `log` (the safety envelope's
//! clamps, camera drops, connection losses, recoveries) goes to standard error, one line each.
//!
//! The level comes from `-v`/`-q` (warnings by default; `-v` info, `-vv` debug, `-vvv` trace;
//! `-q` errors only, `-qq` nothing), unless `RUST_LOG` is set: a comma-separated list of
//! `LEVEL` or `TARGET=LEVEL` directives (`RUST_LOG=info,fowm_xarm=debug`), where the
//! longest matching target prefix wins. Printing stays out of the libraries.

use std::io::Write;

use log::{Level, LevelFilter, Log, Metadata, Record};

/// Filters by target prefix; the first directive without a target is the default.
struct Logger {
    default: LevelFilter,
    targets: Vec<(String, LevelFilter)>,
}

impl Logger {
    /// Everything at `level`, with no per-target directives.
    fn at(level: LevelFilter) -> Self {
        Logger {
            default: level,
            targets: Vec::new(),
        }
    }

    fn level_for(&self, target: &str) -> LevelFilter {
        // A directive names a whole module path: `a::b` covers `a::b` and `a::b::c`, not `a::bc`.
        let covers = |t: &str| {
            target
                .strip_prefix(t)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with("::"))
        };
        self.targets
            .iter()
            .filter(|(t, _)| covers(t))
            .max_by_key(|(t, _)| t.len())
            .map_or(self.default, |(_, l)| *l)
    }

    fn max_level(&self) -> LevelFilter {
        self.targets
            .iter()
            .map(|(_, l)| *l)
            .fold(self.default, |a, b| a.max(b))
    }
}

impl Log for Logger {
    fn enabled(&self, m: &Metadata) -> bool {
        m.level() <= self.level_for(m.target())
    }

    fn log(&self, r: &Record) {
        if !self.enabled(r.metadata()) {
            return;
        }
        let level = match r.level() {
            Level::Error => "error",
            Level::Warn => "warning",
            Level::Info => "info",
            Level::Debug => "debug",
            Level::Trace => "trace",
        };
        // One write per line, so lines from several threads do not interleave; a closed stderr
        // has nowhere to report to.
        let line = if r.level() <= Level::Info {
            format!("{level}: {}\n", r.args())
        } else {
            format!("{level} [{}]: {}\n", r.target(), r.args())
        };
        let _ = std::io::stderr().lock().write_all(line.as_bytes());
    }

    fn flush(&self) {
        let _ = std::io::stderr().flush();
    }
}

/// The level `-v` given `verbose` times and `-q` given `quiet` times select.
pub fn level_from_flags(verbose: u8, quiet: u8) -> LevelFilter {
    match i16::from(verbose) - i16::from(quiet) {
        i16::MIN..=-2 => LevelFilter::Off,
        -1 => LevelFilter::Error,
        0 => LevelFilter::Warn,
        1 => LevelFilter::Info,
        2 => LevelFilter::Debug,
        _ => LevelFilter::Trace,
    }
}

/// Parses a `RUST_LOG` value; an unreadable directive is an error naming it.
fn parse(spec: &str, fallback: LevelFilter) -> Result<Logger, String> {
    let mut logger = Logger::at(fallback);
    for d in spec.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        let (target, level) = match d.split_once('=') {
            Some((t, l)) => (Some(t.trim()), l.trim()),
            None => (None, d),
        };
        let level: LevelFilter = level
            .parse()
            .map_err(|_| format!("RUST_LOG directive {d:?}: {level:?} is not a log level (off, error, warn, info, debug, trace)"))?;
        match target {
            Some(t) => logger.targets.push((t.replace('-', "_"), level)),
            None => logger.default = level,
        }
    }
    Ok(logger)
}

/// Installs the logger: `RUST_LOG` when set (a bad value is reported and the flags' level used),
/// otherwise the level from the flags.
pub fn init(verbose: u8, quiet: u8) {
    let flags = level_from_flags(verbose, quiet);
    let logger = match std::env::var("RUST_LOG") {
        Ok(spec) if !spec.trim().is_empty() => parse(&spec, flags).unwrap_or_else(|e| {
            eprintln!("warning: {e}; using the level of -v/-q");
            Logger::at(flags)
        }),
        _ => Logger::at(flags),
    };
    log::set_max_level(logger.max_level());
    // Only fails if a logger is already set, which nothing else in this process does.
    let _ = log::set_logger(Box::leak(Box::new(logger)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_pick_the_level() {
        assert_eq!(level_from_flags(0, 0), LevelFilter::Warn);
        assert_eq!(level_from_flags(1, 0), LevelFilter::Info);
        assert_eq!(level_from_flags(3, 0), LevelFilter::Trace);
        assert_eq!(level_from_flags(9, 0), LevelFilter::Trace);
        assert_eq!(level_from_flags(0, 1), LevelFilter::Error);
        assert_eq!(level_from_flags(0, 2), LevelFilter::Off);
        assert_eq!(level_from_flags(1, 1), LevelFilter::Warn);
    }

    #[test]
    fn rust_log_directives_choose_by_longest_target() {
        let l = parse("info,fowm_record=warn,fowm_xarm=debug", LevelFilter::Warn).unwrap();
        assert_eq!(l.level_for("fowm_learn::runs::pretrain"), LevelFilter::Info);
        assert_eq!(l.level_for("fowm_record::recorder"), LevelFilter::Warn);
        assert_eq!(l.level_for("fowm_xarm::envelope"), LevelFilter::Debug);
        // A prefix that is not a whole path segment does not match.
        assert_eq!(l.level_for("fowm_recorder"), LevelFilter::Info);
        assert_eq!(l.max_level(), LevelFilter::Debug);
        // Crate names may be written with dashes, as in Cargo.toml.
        let l = parse("fowm-record=trace", LevelFilter::Warn).unwrap();
        assert_eq!(l.level_for("fowm_record::episode"), LevelFilter::Trace);
        assert_eq!(l.level_for("fowm_learn"), LevelFilter::Warn);
        let e = parse("info,fowm_record=loud", LevelFilter::Warn)
            .err()
            .unwrap();
        assert!(e.contains("fowm_record=loud") && e.contains("loud"), "{e}");
    }
}
