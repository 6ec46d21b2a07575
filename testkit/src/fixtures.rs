//! The episode files kept as fixtures in `record/tests/fixtures`: a real six-step reach episode
//! and the inputs that once crashed a reader.

use std::path::PathBuf;

/// The fixtures folder.
pub fn folder() -> PathBuf {
    crate::workspace_root().join("record/tests/fixtures")
}

/// The fixture called `name`.
pub fn fixture(name: &str) -> PathBuf {
    folder().join(name)
}

/// Every kept crashing input, sorted by name (at least five are kept).
pub fn corrupt() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(fixture("corrupt"))
        .expect("record/tests/fixtures/corrupt")
        .map(|e| e.expect("a fixture entry").path())
        .collect();
    v.sort();
    assert!(v.len() >= 5, "the crashing inputs are kept");
    v
}
