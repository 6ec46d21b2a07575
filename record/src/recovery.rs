//! The sweep over a home's `recording` rows that salvages what crashed recorders left behind,
//! and only that. Each row's file is probed for its recorder's lock
//! (`fowm_catalog::ownership`): a live recording is left alone; a file outside the home's
//! `episodes/` folder is never moved or rewritten; only a file whose owner is gone is recovered,
//! under our own lock, after reading the row again (another process may have finished it
//! meanwhile). Every row gets an outcome the caller can print; one that could not be recovered
//! stays `recording`, its bytes untouched, for the next try.

use std::path::PathBuf;

use fowm_catalog::ownership::{self, Owner};
use fowm_catalog::{Catalog, Home, IngestItem, IngestOptions, MissingFiles, Query};
use fowm_schemas::{EpisodeMeta, EpisodeStatus};

use crate::episode::recover::keep_original;
use crate::episode::{recover_file, EpisodeError, RecoveryReport};
use crate::error::RecordError;

/// What the sweep did with one `recording` row.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Recovery {
    /// Its recorder was gone; the closed chunks were salvaged and the row is `recovered`.
    Recovered {
        /// Episode id.
        id: String,
        /// What was kept.
        report: Box<RecoveryReport>,
    },
    /// Another process is writing it now: left alone.
    Live {
        /// Episode id.
        id: String,
        /// Its file.
        file: PathBuf,
    },
    /// The row names a file outside the home's episodes folder: not touched, row unchanged.
    Outside {
        /// Episode id.
        id: String,
        /// The file it names.
        file: PathBuf,
    },
    /// The file does not exist: the row is marked `aborted` with the reason.
    Missing {
        /// Episode id.
        id: String,
        /// The file it named.
        file: PathBuf,
    },
    /// Nothing readable was written: the bytes are kept under `.crashed/`, the row is `aborted`
    /// and points at them.
    Unreadable {
        /// Episode id.
        id: String,
        /// Where the bytes are.
        kept: PathBuf,
    },
    /// Recovery failed; the row stays `recording` and the file is as it was.
    Failed {
        /// Episode id.
        id: String,
        /// Its file.
        file: PathBuf,
        /// Why.
        error: String,
    },
}

impl Recovery {
    /// Whether this outcome needs a person: a file outside the home or a failed recovery.
    pub fn is_problem(&self) -> bool {
        matches!(self, Recovery::Outside { .. } | Recovery::Failed { .. })
    }

    /// One line for a person.
    pub fn describe(&self) -> String {
        match self {
            Recovery::Recovered { report: r, .. } => format!(
                "recovered {}: {} messages ({} steps) kept, {} bytes of an unfinished chunk lost; \
                 original kept as {}",
                r.path.display(),
                r.messages,
                r.meta.length,
                r.bytes_lost,
                r.original.display()
            ),
            Recovery::Live { id, file } => format!(
                "left alone {id}: {} is being recorded by another process",
                file.display()
            ),
            Recovery::Outside { id, file } => format!(
                "not recovered {id}: its file {} is outside this home's episodes folder, so it is \
                 never moved or rewritten; fix or remove the row",
                file.display()
            ),
            Recovery::Missing { id, file } => format!(
                "marked aborted {id}: its file {} does not exist",
                file.display()
            ),
            Recovery::Unreadable { id, kept } => format!(
                "marked aborted {id}: nothing readable was written; the bytes are kept as {}",
                kept.display()
            ),
            Recovery::Failed { id, file, error } => format!(
                "not recovered {id} ({}): {error}; the row stays recording and the file is \
                 untouched",
                file.display()
            ),
        }
    }
}

/// Recovers every episode in `catalog` still marked `recording` whose recorder is gone.
pub fn sweep(catalog: &mut Catalog, home: &Home) -> Result<Vec<Recovery>, RecordError> {
    let q = Query::parse("status=recording").expect("a valid query");
    let ids = catalog.query_ids(&q)?;
    let mut out = Vec::new();
    for id in ids {
        let rec = catalog.get(&id)?;
        let file = catalog.resolve_path(&rec.meta.file);
        if !catalog.within_episodes(&file) {
            out.push(Recovery::Outside { id, file });
            continue;
        }
        let lock = match ownership::probe(&file) {
            Ok(Owner::Live) => {
                out.push(Recovery::Live { id, file });
                continue;
            }
            Ok(Owner::Gone(lock)) => lock,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let mut meta = rec.meta.clone();
                meta.status = EpisodeStatus::Aborted;
                meta.extra.insert(
                    "abort_reason".into(),
                    "the recorder stopped before creating the file".into(),
                );
                write_row(catalog, &id, meta, MissingFiles::Allow)?;
                out.push(Recovery::Missing { id, file });
                continue;
            }
            Err(e) => {
                out.push(Recovery::Failed {
                    id,
                    file,
                    error: format!("cannot open it: {e}"),
                });
                continue;
            }
        };
        // Read the row again under the lock: a recorder that finished between our query and the
        // probe has marked it complete, and a second sweep may have recovered it already.
        let rec = catalog.get(&id)?;
        if rec.meta.status != EpisodeStatus::Recording {
            continue;
        }
        // Originals go in a hidden folder, which `catalog verify` does not count as orphans.
        let keep = home.episodes_dir().join(".crashed");
        match recover_file(&file, Some(rec.meta.clone()), &keep) {
            Ok((report, new_lock)) => {
                let mut meta = report.meta.clone();
                meta.file = rec.meta.file.clone();
                meta.content_hash = None;
                write_row(catalog, &id, meta, MissingFiles::Error)?;
                drop(new_lock);
                out.push(Recovery::Recovered {
                    id,
                    report: Box::new(report),
                });
            }
            Err(EpisodeError::NotMcap { .. }) | Err(EpisodeError::NoMetadata { .. }) => {
                // Nothing readable was written (the disk filled, or the process died, before the
                // first flush). Keep the bytes, point the row at them, say so.
                let kept = match keep_original(&file, &keep) {
                    Ok(k) => k,
                    Err(e) => {
                        out.push(Recovery::Failed {
                            id,
                            file,
                            error: e.to_string(),
                        });
                        continue;
                    }
                };
                let mut meta = rec.meta.clone();
                meta.status = EpisodeStatus::Aborted;
                meta.file = kept.to_string_lossy().into_owned();
                meta.extra.insert(
                    "abort_reason".into(),
                    "the recorder stopped before anything readable was written; the bytes it \
                     left are kept as this file"
                        .into(),
                );
                write_row(catalog, &id, meta, MissingFiles::Error)?;
                out.push(Recovery::Unreadable { id, kept });
            }
            Err(e) => out.push(Recovery::Failed {
                id,
                file,
                error: e.to_string(),
            }),
        }
        drop(lock);
    }
    Ok(out)
}

fn write_row(
    catalog: &mut Catalog,
    id: &str,
    meta: EpisodeMeta,
    missing: MissingFiles,
) -> Result<(), RecordError> {
    catalog.add(
        vec![IngestItem {
            origin: format!("recovery of {id}"),
            meta,
        }],
        &IngestOptions {
            missing,
            ..IngestOptions::default()
        },
    )?;
    Ok(())
}
