//! What every test of the `fowm` command needs: the command pointed at a home, running it
//! expecting success, and the project's test Python.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// `fowm` with `home` as its data folder (and no catalog override from the environment).
pub fn fowm(home: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fowm"));
    c.env("FOWM_HOME", home).env_remove("FOWM_CATALOG");
    c
}

/// Runs and expects success; returns stdout.
pub fn ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs with `--json` and expects success; returns the parsed output.
pub fn json_of(cmd: &mut Command) -> Value {
    let text = ok(cmd.arg("--json"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{cmd:?}: not JSON ({e}): {text}"))
}

/// The project's test Python (set up by scripts/setup).
pub fn python() -> PathBuf {
    let p = std::env::var_os("FOWM_TEST_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/setup (or scripts/test)",
        p.display()
    );
    p
}

/// Runs `script` in a private mount namespace, where a test may mount a small tmpfs or a
/// read-only bind (root only: `None`, after saying so, where `unshare --mount` is refused).
pub fn in_private_mounts(script: &str) -> Option<Output> {
    let probe = Command::new("unshare").args(["--mount", "true"]).output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: a private mount namespace needs root (unshare --mount)");
        return None;
    }
    Some(
        Command::new("unshare")
            .args(["--mount", "sh", "-c", script])
            .output()
            .unwrap(),
    )
}
