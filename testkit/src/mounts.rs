//! Private mount namespaces, where a test may mount a small tmpfs (a full disk) or a read-only
//! bind without touching the machine's mounts.

use std::process::{Command, Output};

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
