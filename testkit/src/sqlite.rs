//! The `sqlite3` shell (Debian's package), a reader of our catalogs that we did not write.

use std::path::Path;
use std::process::Command;

/// Runs `statements` on the database at `db` with the `sqlite3` shell and returns its output
/// rows, columns joined by `|`. Panics with the shell's message when it fails.
pub fn sqlite3(db: &Path, statements: &str) -> Vec<String> {
    let out = Command::new("sqlite3")
        .arg(db)
        .arg(statements)
        .output()
        .expect("the sqlite3 shell runs (scripts/setup installs it)");
    assert!(
        out.status.success(),
        "sqlite3 {}: {}",
        db.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(String::from)
        .collect()
}
