//! Where a fowm installation keeps its data.

use std::path::{Path, PathBuf};

use crate::backend::Location;

/// The data folder: catalog at `DIR/catalog.sqlite`, episode files under `DIR/episodes/`. The
/// catalog may be put elsewhere on its own, as another SQLite file or a lab's PostgreSQL
/// database (then episode files are still read under the home).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Home {
    root: PathBuf,
    catalog: Location,
    episodes: Option<PathBuf>,
}

impl Home {
    /// The default layout under `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        let root = root.into();
        let catalog = Location::Sqlite(root.join("catalog.sqlite"));
        Home {
            root,
            catalog,
            episodes: None,
        }
    }

    /// The same home with the catalog in another SQLite file.
    pub fn with_catalog(mut self, catalog: impl Into<PathBuf>) -> Self {
        self.catalog = Location::Sqlite(catalog.into());
        self
    }

    /// The same home with its catalog at `location` (a SQLite file or a PostgreSQL database).
    pub fn with_location(mut self, location: Location) -> Self {
        self.catalog = location;
        self
    }

    /// The same home reading (and writing) episode files under `dir` instead of `DIR/episodes`:
    /// a lab's mounted storage, or the copies a pull brought to a training machine.
    pub fn with_episodes(mut self, dir: impl Into<PathBuf>) -> Self {
        self.episodes = Some(dir.into());
        self
    }

    /// The data folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Where the catalog lives.
    pub fn catalog(&self) -> &Location {
        &self.catalog
    }

    /// The catalog's SQLite file; `None` when the catalog is on PostgreSQL.
    pub fn catalog_path(&self) -> Option<&Path> {
        self.catalog.sqlite_path()
    }

    /// The folder episode files are written under; relative file paths in the catalog are read
    /// relative to it, so a home can be moved or copied whole.
    pub fn episodes_dir(&self) -> PathBuf {
        self.episodes
            .clone()
            .unwrap_or_else(|| self.root.join("episodes"))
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

/// Whether `path` lies inside the folder `dir` on disk, with both resolved through symlinks: a
/// link that points out of the folder is outside, and so is `..` that climbs out of it. A path
/// that does not exist yet is judged by its folder. A missing `dir` holds nothing.
pub fn is_within(dir: &Path, path: &Path) -> bool {
    let Ok(dir) = dir.canonicalize() else {
        return false;
    };
    let resolved = match path.canonicalize() {
        Ok(p) => p,
        Err(_) => {
            // Not there (or a dangling link, which canonicalize cannot follow: outside).
            if std::fs::symlink_metadata(path).is_ok() {
                return false;
            }
            let (Some(parent), Some(name)) = (path.parent(), path.file_name()) else {
                return false;
            };
            let parent = if parent.as_os_str().is_empty() {
                Path::new(".")
            } else {
                parent
            };
            match parent.canonicalize() {
                Ok(p) => p.join(name),
                Err(_) => return false,
            }
        }
    };
    resolved != dir && resolved.starts_with(&dir)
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

    #[test]
    fn within_follows_links_and_dots_out_of_the_folder() {
        let d = tempfile::tempdir().unwrap();
        let eps = d.path().join("episodes");
        std::fs::create_dir_all(eps.join("sub")).unwrap();
        std::fs::write(eps.join("a.mcap"), b"x").unwrap();
        std::fs::write(d.path().join("outside.mcap"), b"x").unwrap();
        std::os::unix::fs::symlink(d.path().join("outside.mcap"), eps.join("link.mcap")).unwrap();
        std::os::unix::fs::symlink(d.path(), eps.join("up")).unwrap();
        assert!(is_within(&eps, &eps.join("a.mcap")));
        assert!(is_within(&eps, &eps.join("sub/new.mcap")));
        assert!(!is_within(&eps, &eps.join("link.mcap")));
        assert!(!is_within(&eps, &eps.join("up/outside.mcap")));
        assert!(!is_within(&eps, &eps.join("../outside.mcap")));
        assert!(!is_within(&eps, Path::new("/etc/shadow")));
        assert!(!is_within(&eps, &eps));
    }
}
