//! Where a fowm installation keeps its data.

use std::path::{Path, PathBuf};

/// The data folder: catalog at `DIR/catalog.sqlite`, episode files under `DIR/episodes/`. The
/// catalog path may be overridden on its own (then episodes still live under the home).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Home {
    root: PathBuf,
    catalog: PathBuf,
}

impl Home {
    /// The default layout under `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        let root = root.into();
        let catalog = root.join("catalog.sqlite");
        Home { root, catalog }
    }

    /// The same home with the catalog file elsewhere.
    pub fn with_catalog(mut self, catalog: impl Into<PathBuf>) -> Self {
        self.catalog = catalog.into();
        self
    }

    /// The data folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The catalog database file.
    pub fn catalog_path(&self) -> &Path {
        &self.catalog
    }

    /// The folder episode files are written under; relative file paths in the catalog are read
    /// relative to it, so a home can be moved or copied whole.
    pub fn episodes_dir(&self) -> PathBuf {
        self.root.join("episodes")
    }
}

/// `path` made absolute against the current folder and with `.` and `..` folded away, without
/// touching the file system (the file may not exist yet, and symlinks are kept as the user named
/// them).
pub fn normalize(path: &Path) -> PathBuf {
    use std::path::Component;
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalize_folds_dots() {
        assert_eq!(
            normalize(Path::new("/a/b/../c/./d.mcap")),
            PathBuf::from("/a/c/d.mcap")
        );
        assert!(normalize(Path::new("rel/x")).is_absolute());
    }
}
