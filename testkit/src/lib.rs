//! What the integration tests of every crate share, so that no test binary keeps its own copy:
//! the project's two Python environments (the test readers, and LeRobot's), the `sqlite3` shell
//! as an independent reader of catalogs, the episode files kept as fixtures, and private mount
//! namespaces for the full-disk and read-only tests, and a throw-away PostgreSQL server. It depends on no fowm crate, so any crate's
//! tests can use it.

pub mod fixtures;
pub mod mounts;
pub mod postgres;
pub mod python;
pub mod sqlite;

use std::path::{Path, PathBuf};

/// The workspace's root folder (where `scripts/setup` puts `.venv` and `.venv-lerobot`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("testkit sits one folder below the workspace root")
        .to_path_buf()
}
