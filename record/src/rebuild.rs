//! Rebuilding a home's catalog from its episode files, the source of truth, without ever putting
//! the catalog at risk. Every `.mcap` file under `episodes/` (hidden names and anything that
//! resolves outside the folder skipped) is read through with the bounded reader; its last
//! episode metadata record becomes a row with the file's real path and hash (a file cut off by a
//! crash keeps its `recording` status, for `fowm record recover`; a finished one that is damaged
//! is skipped). The new catalog is built beside the old one; only when it is complete does it
//! replace the old one's contents, in one transaction, after a consistent backup. A file that cannot be read is skipped and listed.
//! Nothing runs while any episode of the home is being recorded.

use std::path::{Path, PathBuf};

use fowm_catalog::ownership;
use fowm_catalog::{Catalog, CatalogError, Home, IngestItem, IngestOptions};
use fowm_schemas::{EpisodeStatus, Timestamp};

/// What can stop a rebuild. In every case the catalog is as it was.
#[derive(Debug, thiserror::Error)]
pub enum RebuildError {
    /// The catalog exists and replacing it was not asked for.
    #[error("{0} exists; pass --replace to rebuild it (the old one is kept as a backup)")]
    Exists(PathBuf),
    /// An episode is being recorded now.
    #[error(
        "{0} is being recorded now by another process; rebuild when no recording is running \
         (the catalog is unchanged)"
    )]
    Live(PathBuf),
    /// Walking the episodes folder or placing the new catalog failed.
    #[error("{path}: {source}")]
    Io {
        /// The path at fault.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The catalog refused (building the new one, or the swap); the old one is unchanged.
    #[error("{0} (the catalog is unchanged)")]
    Catalog(#[from] CatalogError),
}

/// A file the rebuild did not catalogue, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Skipped {
    /// The file.
    pub file: PathBuf,
    /// Why.
    pub why: String,
}

/// What a rebuild did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RebuildReport {
    /// The catalog rebuilt.
    pub catalog: PathBuf,
    /// Episode files found.
    pub files: usize,
    /// Rows written.
    pub catalogued: usize,
    /// Files left out.
    pub skipped: Vec<Skipped>,
    /// Where the old catalog was copied first, when there was one.
    pub backup: Option<PathBuf>,
}

/// Rebuilds the catalog of `home` from its episode files; an existing catalog is replaced only
/// when `replace` is set.
pub fn rebuild(home: &Home, replace: bool) -> Result<RebuildReport, RebuildError> {
    let db = match home.catalog_path() {
        Some(p) => p.to_path_buf(),
        None => {
            return Err(RebuildError::Catalog(CatalogError::Unsupported {
                what: "rebuilding the catalog from episode files",
                location: home.catalog().to_string(),
            }))
        }
    };
    let exists = db.exists();
    if exists && !replace {
        return Err(RebuildError::Exists(db));
    }
    let episodes = home.episodes_dir();
    let mut files = Vec::new();
    collect_mcap(&episodes, &mut files)?;
    files.sort();
    let mut skipped = Vec::new();
    let (inside, outside): (Vec<PathBuf>, Vec<PathBuf>) = files
        .iter()
        .cloned()
        .partition(|f| fowm_catalog::home::is_within(&episodes, f));
    for f in outside {
        skipped.push(Skipped {
            file: f,
            why: "it resolves outside the episodes folder (a symlink?)".into(),
        });
    }
    // Refuse before touching anything if a recorder holds any of them (recorders write only
    // `episodes/<id>.mcap`, so the scan sees every live recording).
    for f in &inside {
        if ownership::is_live(f).map_err(|source| RebuildError::Io {
            path: f.clone(),
            source,
        })? {
            return Err(RebuildError::Live(f.clone()));
        }
    }

    let mut items: Vec<IngestItem> = Vec::new();
    let mut first_of: std::collections::HashMap<String, PathBuf> = Default::default();
    for f in &inside {
        match crate::episode::reader::read(f) {
            Ok(s) => match s.meta {
                // A damaged file would be catalogued as if whole (or, with the status it had when
                // it started, as a crash to salvage): list it instead. A file merely cut off by a
                // crash is catalogued `recording`, for `fowm record recover`.
                Some(_) if s.damaged || (s.stopped.is_some() && !recording(&s)) => {
                    skipped.push(Skipped {
                        file: f.clone(),
                        why: format!("it is damaged ({})", s.stopped.unwrap_or_default()),
                    })
                }
                Some(mut meta) => {
                    if let Some(id) = &meta.id {
                        if let Some(first) = first_of.get(id.as_str()) {
                            skipped.push(Skipped {
                                file: f.clone(),
                                why: format!(
                                    "it holds episode {id}, as {} does (a copy?)",
                                    first.display()
                                ),
                            });
                            continue;
                        }
                        first_of.insert(id.to_string(), f.clone());
                    }
                    meta.file = f.to_string_lossy().into_owned();
                    // The hash is recomputed from the bytes on disk.
                    meta.content_hash = None;
                    items.push(IngestItem {
                        origin: f.display().to_string(),
                        meta,
                    });
                }
                None => skipped.push(Skipped {
                    file: f.clone(),
                    why: match s.stopped {
                        Some(why) => format!("no episode metadata record before damage ({why})"),
                        None => "no episode metadata record".into(),
                    },
                }),
            },
            Err(e) => skipped.push(Skipped {
                file: f.clone(),
                why: e.to_string(),
            }),
        }
    }

    // Build beside the old catalog. A leftover from an interrupted rebuild is ours to remove.
    let building = sibling(&db, "rebuilding");
    remove_db(&building)?;
    let built = (|| -> Result<usize, RebuildError> {
        let mut fresh = Catalog::create(&home.clone().with_catalog(&building))?;
        // One row at a time: metadata the catalog refuses skips its file, not the rebuild.
        let mut n = 0;
        for item in items {
            let file = PathBuf::from(&item.meta.file);
            match fresh.add(vec![item], &IngestOptions::default()) {
                Ok(_) => n += 1,
                Err(e) => skipped.push(Skipped {
                    file,
                    why: e.to_string(),
                }),
            }
        }
        Ok(n)
    })();
    let catalogued = match built {
        Ok(n) => n,
        Err(e) => {
            let _ = remove_db(&building);
            return Err(e);
        }
    };

    let backup = if exists {
        let stamp = Timestamp::now().to_string().replace([':', '.'], "");
        let bak = sibling(&db, &format!("bak-{stamp}"));
        let swapped = (|| -> Result<(), RebuildError> {
            let mut old = Catalog::open(home)?;
            old.backup_into(&bak)?;
            old.replace_contents(&building)?;
            Ok(())
        })();
        let _ = remove_db(&building);
        swapped?;
        Some(bak)
    } else {
        // Nobody can have a catalog open that does not exist yet; a hard link does not replace
        // one that appeared meanwhile.
        let placed = std::fs::hard_link(&building, &db);
        let _ = remove_db(&building);
        placed.map_err(|source| RebuildError::Io {
            path: db.clone(),
            source,
        })?;
        None
    };
    Ok(RebuildReport {
        catalog: db,
        files: files.len(),
        catalogued,
        skipped,
        backup,
    })
}

fn recording(s: &crate::episode::EpisodeSummary) -> bool {
    s.meta
        .as_ref()
        .is_some_and(|m| m.status == EpisodeStatus::Recording)
}

/// `catalog.sqlite` → `catalog.sqlite.<suffix>`.
fn sibling(db: &Path, suffix: &str) -> PathBuf {
    let mut name = db.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{suffix}"));
    db.with_file_name(name)
}

/// Removes a database file and its WAL and shared-memory files, if there.
fn remove_db(db: &Path) -> Result<(), RebuildError> {
    for suffix in ["", "-wal", "-shm"] {
        let mut name = db.as_os_str().to_os_string();
        name.push(suffix);
        let p = PathBuf::from(name);
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(RebuildError::Io { path: p, source }),
        }
    }
    Ok(())
}

fn collect_mcap(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), RebuildError> {
    let io = |path: &Path, source| RebuildError::Io {
        path: path.to_path_buf(),
        source,
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io(dir, e)),
    };
    for e in entries {
        let e = e.map_err(|source| io(dir, source))?;
        let p = e.path();
        // Hidden names: kept crash originals, files being created, editor litter.
        if e.file_name().to_string_lossy().starts_with('.') {
            continue;
        }
        let ty = e.file_type().map_err(|source| io(&p, source))?;
        if ty.is_dir() {
            collect_mcap(&p, out)?;
        } else if p.extension().is_some_and(|x| x == "mcap") {
            out.push(p);
        }
    }
    Ok(())
}
