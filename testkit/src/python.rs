//! The project's Python environments, set up by `scripts/setup`: the test readers' venv (Python
//! `mcap`, pyarrow, jsonschema, the vendor's xArm SDK) and LeRobot 0.6's.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The test readers' Python: `FOWM_TEST_PYTHON`, or `.venv/bin/python` in the workspace.
///
/// Panics, saying how to make it, when it is missing.
pub fn test_python() -> PathBuf {
    find("FOWM_TEST_PYTHON", ".venv/bin/python")
}

/// LeRobot's Python: `FOWM_LEROBOT_PYTHON`, or `.venv-lerobot/bin/python` in the workspace.
///
/// Panics, saying how to make it, when it is missing.
pub fn lerobot_python() -> PathBuf {
    find("FOWM_LEROBOT_PYTHON", ".venv-lerobot/bin/python")
}

fn find(var: &str, default: &str) -> PathBuf {
    let p = std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| crate::workspace_root().join(default));
    assert!(
        p.exists(),
        "{} not found: run scripts/setup (or scripts/test)",
        p.display()
    );
    p
}

/// Runs LeRobot's Python with `args`, offline and away from the user's Hugging Face caches (a
/// throw-away cache folder for this run).
pub fn run_lerobot_python(args: &[&OsStr]) -> Output {
    let cache = tempfile::tempdir().expect("a temporary cache folder");
    Command::new(lerobot_python())
        .args(args)
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_DATASETS_OFFLINE", "1")
        .env("HF_DATASETS_CACHE", cache.path().join("datasets"))
        .env("HF_LEROBOT_HOME", cache.path().join("lerobot"))
        .env("HF_HOME", cache.path().join("hf"))
        .env_remove("LEROBOT_HOME")
        .output()
        .expect("LeRobot's Python runs")
}

/// What the independent MCAP reader (`record/tests/python/check_episode.py`, on Python's `mcap`)
/// finds in each of `files`, read in `mode` (`seekable`: through the summary, or `stream`: in file order): one JSON object per file.
/// Panics with the reader's message when it fails.
pub fn check_episodes(mode: &str, files: &[&Path]) -> Vec<serde_json::Value> {
    let out = Command::new(test_python())
        .arg(crate::workspace_root().join("record/tests/python/check_episode.py"))
        .arg(mode)
        .args(files)
        .output()
        .expect("the test Python runs");
    assert!(
        out.status.success(),
        "check_episode.py {mode}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    match serde_json::from_slice(&out.stdout) {
        Ok(serde_json::Value::Array(found)) => found,
        other => panic!("check_episode.py {mode}: not a JSON list: {other:?}"),
    }
}
