//! The integrity check: does every row's file exist with the hash the catalog recorded, and is
//! every file under the episodes folder catalogued?

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::Serialize;

use fowm_schemas::EpisodeStatus;

use crate::backend::Db;
use crate::hash::file_hash;
use crate::home::normalize;
use crate::ownership;
use crate::{Catalog, CatalogError, Result};

/// One row whose file is not as catalogued.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FileProblem {
    /// Episode id.
    pub id: String,
    /// The file the row names.
    pub file: PathBuf,
    /// Hash the catalog recorded.
    pub expected: Option<String>,
    /// Hash of the bytes on disk, when the file exists.
    pub actual: Option<String>,
}

/// The outcome of [`Catalog::verify`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct VerifyReport {
    /// Rows checked.
    pub checked: u64,
    /// Rows whose file exists with the recorded hash.
    pub ok: u64,
    /// Rows whose file is gone.
    pub missing: Vec<FileProblem>,
    /// Rows whose file has different bytes than when catalogued.
    pub changed: Vec<FileProblem>,
    /// Rows without a recorded hash whose file exists (not `recording`): not checkable.
    pub unhashed: Vec<FileProblem>,
    /// Rows still `recording` whose recorder is alive (holds the file's lock): fine for now.
    pub recording: Vec<FileProblem>,
    /// Rows still `recording` whose recorder is gone: a crash nobody has recovered yet
    /// (`fowm record recover`).
    pub stale: Vec<FileProblem>,
    /// Files under the episodes folder that no row names.
    pub orphans: Vec<PathBuf>,
}

impl VerifyReport {
    /// True when nothing is missing, changed, orphaned or left recording by a crash.
    pub fn is_clean(&self) -> bool {
        self.missing.is_empty()
            && self.changed.is_empty()
            && self.orphans.is_empty()
            && self.stale.is_empty()
    }
}

impl Catalog {
    /// Hashes every catalogued file and walks the episodes folder. `progress(done, total)` is
    /// called after each row so a caller can show how far it got.
    pub fn verify(&self, progress: &mut dyn FnMut(u64, u64)) -> Result<VerifyReport> {
        let rows: Vec<(String, String, Option<String>, String)> = self
            .conn()
            .rows(
                "SELECT id, file, content_hash, status FROM episodes ORDER BY started_at, id",
                &[],
            )?
            .iter()
            .map(|r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
            .collect::<Result<_>>()?;
        let total = rows.len() as u64;
        let mut report = VerifyReport::default();
        let mut referenced = HashSet::new();
        for (i, (id, stored, expected, status)) in rows.into_iter().enumerate() {
            let file = self.resolve_path(&stored);
            referenced.insert(normalize(&file));
            report.checked += 1;
            let problem = |actual| FileProblem {
                id: id.clone(),
                file: file.clone(),
                expected: expected.clone(),
                actual,
            };
            if status == EpisodeStatus::Recording.as_str() {
                // Being written (no hash yet), or left by a crash: the file's lock tells which.
                if ownership::is_live(&file).unwrap_or(false) {
                    report.recording.push(problem(None));
                } else {
                    report.stale.push(problem(None));
                }
            } else if !file.is_file() {
                report.missing.push(problem(None));
            } else {
                let actual = file_hash(&file)?;
                match &expected {
                    None => report.unhashed.push(problem(Some(actual))),
                    Some(e) if *e == actual => report.ok += 1,
                    Some(_) => report.changed.push(problem(Some(actual))),
                }
            }
            progress(i as u64 + 1, total);
        }
        let root = self.episodes_dir().to_path_buf();
        if root.is_dir() {
            walk(&root, &mut |p| {
                if !referenced.contains(&normalize(p)) {
                    report.orphans.push(p.to_path_buf());
                }
            })?;
        }
        report.orphans.sort();
        Ok(report)
    }
}

/// Calls `f` for every regular file below `dir`, skipping hidden names (editor and sync-tool
/// litter such as `.DS_Store` is not an episode).
fn walk(dir: &Path, f: &mut dyn FnMut(&Path)) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| CatalogError::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| CatalogError::io(dir, e))?;
        if entry.file_name().to_string_lossy().starts_with('.') {
            continue;
        }
        let path = entry.path();
        let ty = entry.file_type().map_err(|e| CatalogError::io(&path, e))?;
        if ty.is_dir() {
            walk(&path, f)?;
        } else if ty.is_file() {
            f(&path);
        }
    }
    Ok(())
}
