//! Serving files from the catalog's episode folder and from nowhere else. A requested path is
//! refused when it is absolute, holds a `..` or `.` component, an empty component or a NUL, or
//! when, after every symbolic link is resolved, it lies outside the folder (a link out of it) or
//! is not a plain file. The path arrives percent-decoded once by the router; it is never decoded
//! again, so `%2e%2e` sent encoded twice stays a literal file name.

use std::path::{Component, Path, PathBuf};

/// Why a file request is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FileRefusal {
    /// The path tries to leave the folder, or is malformed.
    #[error("{0:?} is not a path inside the episodes folder")]
    Outside(String),
    /// Nothing is there (or it is not a plain file).
    #[error("no file {0:?} in the episodes folder")]
    Missing(String),
}

/// The file `requested` names inside `root`, resolved (symbolic links followed), if it is a
/// plain file that really lies inside `root`.
pub fn confine(root: &Path, requested: &str) -> Result<PathBuf, FileRefusal> {
    let outside = || FileRefusal::Outside(requested.to_string());
    if requested.is_empty() || requested.contains('\0') || requested.starts_with('/') {
        return Err(outside());
    }
    let rel = Path::new(requested);
    for part in requested.split('/') {
        if part.is_empty() || part == "." || part == ".." {
            return Err(outside());
        }
    }
    if !rel.components().all(|c| matches!(c, Component::Normal(_))) {
        return Err(outside());
    }
    let root = root
        .canonicalize()
        .map_err(|_| FileRefusal::Missing(requested.to_string()))?;
    let full = root
        .join(rel)
        .canonicalize()
        .map_err(|_| FileRefusal::Missing(requested.to_string()))?;
    if !full.starts_with(&root) {
        return Err(outside());
    }
    if !full.is_file() {
        return Err(FileRefusal::Missing(requested.to_string()));
    }
    Ok(full)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_files_inside_the_folder() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("episodes");
        std::fs::create_dir_all(root.join("station")).unwrap();
        std::fs::write(root.join("station/a.mcap"), b"x").unwrap();
        std::fs::write(d.path().join("secret"), b"s").unwrap();
        std::os::unix::fs::symlink(d.path().join("secret"), root.join("link")).unwrap();
        std::os::unix::fs::symlink(root.join("station/a.mcap"), root.join("inner")).unwrap();
        assert!(confine(&root, "station/a.mcap").is_ok());
        assert!(
            confine(&root, "inner").is_ok(),
            "a link that stays inside is fine"
        );
        for bad in [
            "../secret",
            "station/../../secret",
            "/etc/passwd",
            "./station/a.mcap",
            "station//a.mcap",
            "",
            "a\0b",
        ] {
            assert_eq!(
                confine(&root, bad),
                Err(FileRefusal::Outside(bad.into())),
                "{bad:?}"
            );
        }
        assert_eq!(
            confine(&root, "link"),
            Err(FileRefusal::Outside("link".into()))
        );
        assert_eq!(
            confine(&root, "station"),
            Err(FileRefusal::Missing("station".into()))
        );
        assert_eq!(
            confine(&root, "%2e%2e/secret"),
            Err(FileRefusal::Missing("%2e%2e/secret".into()))
        );
    }
}
