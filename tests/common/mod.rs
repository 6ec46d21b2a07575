//! What every test of the `fowm` command needs: the command pointed at a home, running it
//! (expecting success, or keeping whatever it returns), and counting what a catalog holds. The
//! helpers every crate's tests share (Python, sqlite3, fixtures, mounts) are in `fowm-testkit`.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

use fowm_catalog::{Catalog, Home, Query};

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

/// Runs and returns whatever the command returned.
pub fn run(cmd: &mut Command) -> Output {
    cmd.output().unwrap()
}

/// How many episodes of the catalog in `home` match `q` (0 when there is no catalog yet).
pub fn count(home: &Path, q: &str) -> u64 {
    match Catalog::open(&Home::new(home)) {
        Ok(c) => c.count(&Query::parse(q).unwrap()).unwrap_or(0),
        Err(_) => 0,
    }
}
