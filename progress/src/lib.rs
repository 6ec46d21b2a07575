//! The progress line of fowm's long jobs (pretraining, finetuning and cloning, LeRobot exports
//! and imports, replay-buffer builds, multi-episode recording, catalog verify, push and pull):
//! done/total, a bar, a detail (the latest loss, say), the rate and the time left. On a terminal it redraws one line;
//! otherwise (CI logs, files, pipes) it prints a plain line at every tenth and at the end, and
//! never writes a carriage return.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// A progress line on stderr.
#[derive(Debug)]
pub struct ProgressBar {
    label: String,
    total: u64,
    started: Instant,
    start_at: u64,
    tty: bool,
    last_tenth: u64,
    quiet: bool,
}

impl ProgressBar {
    /// A bar for `total` units named `label`, starting at `done` (a resumed run).
    pub fn new(label: &str, done: u64, total: u64, quiet: bool) -> Self {
        ProgressBar {
            label: label.to_string(),
            total: total.max(1),
            started: Instant::now(),
            start_at: done,
            tty: std::io::stderr().is_terminal(),
            last_tenth: done * 10 / total.max(1),
            quiet,
        }
    }

    /// Units per second since the bar started.
    pub fn rate(&self, done: u64) -> f64 {
        (done.saturating_sub(self.start_at)) as f64 / self.started.elapsed().as_secs_f64().max(1e-9)
    }

    /// Shows `done` with `detail` (the latest loss, say).
    pub fn update(&mut self, done: u64, detail: &str) {
        if self.quiet {
            return;
        }
        let rate = self.rate(done);
        let eta = if rate > 0.0 {
            (self.total.saturating_sub(done)) as f64 / rate
        } else {
            f64::NAN
        };
        let frac = done as f64 / self.total as f64;
        let filled = (frac * 24.0).round() as usize;
        // Slow items (finetuning trials) read better as seconds each.
        let pace = if rate > 0.0 && rate < 1.0 {
            format!("{:.1} s each", 1.0 / rate)
        } else {
            format!("{rate:.1}/s")
        };
        let line = format!(
            "{} [{}{}] {done}/{} {detail} {pace} ETA {}",
            self.label,
            "#".repeat(filled.min(24)),
            ".".repeat(24 - filled.min(24)),
            self.total,
            fmt_secs(eta)
        );
        let tenth = done * 10 / self.total;
        if self.tty {
            eprint!("\r\x1b[2K{line}");
            let _ = std::io::stderr().flush();
        } else if tenth > self.last_tenth || done == self.total {
            eprintln!("{line}");
        }
        self.last_tenth = tenth;
    }

    /// Prints a message on its own line without breaking the bar.
    pub fn note(&self, msg: &str) {
        if self.tty && !self.quiet {
            eprint!("\r\x1b[2K");
        }
        eprintln!("{msg}");
    }

    /// Ends the bar's line.
    pub fn finish(&self) {
        if self.tty && !self.quiet {
            eprintln!();
        }
    }
}

fn fmt_secs(s: f64) -> String {
    if !s.is_finite() {
        return "--".into();
    }
    let s = s.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

/// A [`ProgressBar`] for a job that learns its total only when it reports the first time (the
/// callbacks of exports, verify, push and pull pass `(done, total)` each time).
#[derive(Debug)]
pub struct Progress {
    label: String,
    quiet: bool,
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A line named `label`; `quiet` shows nothing (`-q`).
    pub fn new(label: &str, quiet: bool) -> Self {
        Progress {
            label: label.to_string(),
            quiet,
            bar: None,
        }
    }

    /// Shows `done` of `total` with `detail` (a unit, say).
    pub fn update(&mut self, done: u64, total: u64, detail: &str) {
        let (label, quiet) = (&self.label, self.quiet);
        self.bar
            .get_or_insert_with(|| ProgressBar::new(label, 0, total, quiet))
            .update(done, detail);
    }

    /// Prints a message on its own line without breaking the bar.
    pub fn note(&self, msg: &str) {
        match &self.bar {
            Some(bar) => bar.note(msg),
            None => eprintln!("{msg}"),
        }
    }

    /// Ends the line, if one was shown.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fmt_secs;

    #[test]
    fn times_left_read_as_minutes_or_hours() {
        assert_eq!(fmt_secs(59.4), "0m59s");
        assert_eq!(fmt_secs(3725.0), "1h02m");
        assert_eq!(fmt_secs(f64::NAN), "--");
    }
}
