//! Pulling a subset's episode files from the lab's storage to a training machine: each frozen
//! member is copied, verified against the hash the subset froze, to the same relative path under
//! the destination, so a catalog whose episodes folder points there reads the pulled copies.
//! Files already there with the right bytes are kept; a cut pull run again finishes the rest.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::backend::Db;
use crate::transfer::{clear_stale, copy_verified, Copied};
use crate::{params, Catalog, CatalogError, Result};

/// What a pull did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PullReport {
    /// The subset.
    pub subset: String,
    /// Members.
    pub episodes: usize,
    /// Files copied.
    pub files_copied: usize,
    /// Bytes copied.
    pub bytes_copied: u64,
    /// Files already at the destination with the right bytes.
    pub files_already_there: usize,
    /// The destination folder.
    pub files: PathBuf,
}

impl Catalog {
    /// Copies the files of subset `name` into `dest`, checking every hash against the one the
    /// subset froze. A member the catalog no longer has, or whose file changed since the subset
    /// was frozen, is an error naming it; nothing wrong is ever left under a real name.
    pub fn pull_subset(
        &self,
        name: &str,
        dest: &Path,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<PullReport> {
        let members = self.subset_members(name)?;
        clear_stale(dest)?;
        let mut report = PullReport {
            subset: name.to_string(),
            episodes: members.len(),
            files: dest.to_path_buf(),
            ..PullReport::default()
        };
        // Every member is looked up in one query and checked before any file is copied, so a
        // subset that cannot be pulled whole is refused before it half arrives.
        let catalogued: std::collections::HashMap<String, (String, Option<String>)> = self
            .conn()
            .rows(
                "SELECT e.id, e.file, e.content_hash FROM subset_members m \
                 JOIN episodes e ON e.id = m.episode_id WHERE m.subset = ?1",
                params![name],
            )?
            .iter()
            .map(|r| Ok((r.get(0)?, (r.get(1)?, r.get(2)?))))
            .collect::<Result<_>>()?;
        let mut plan = Vec::with_capacity(members.len());
        for (id, frozen) in &members {
            let (stored, now) = catalogued.get(id).cloned().ok_or_else(|| {
                CatalogError::Transfer(format!(
                    "subset {name} holds episode {id}, which the catalog no longer has"
                ))
            })?;
            let Some(frozen) = frozen else {
                return Err(CatalogError::Transfer(format!(
                    "subset {name} froze episode {id} without a hash: it cannot be checked"
                )));
            };
            if now.as_ref() != Some(frozen) {
                return Err(CatalogError::Transfer(format!(
                    "episode {id} of subset {name} was frozen as {frozen} but is catalogued as {} \
                     now; refresh the subset or restore the file",
                    now.as_deref().unwrap_or("unhashed")
                )));
            }
            if Path::new(&stored).is_absolute() {
                return Err(CatalogError::Transfer(format!(
                    "episode {id} of subset {name} is an external file ({stored}) outside the \
                     catalog's storage; pull copies storage files only"
                )));
            }
            plan.push((stored, frozen));
        }
        for (i, (stored, frozen)) in plan.into_iter().enumerate() {
            let src = self.resolve_path(&stored);
            match copy_verified(&src, &dest.join(&stored), frozen)? {
                Copied::AlreadyThere => report.files_already_there += 1,
                Copied::Bytes(n) => {
                    report.files_copied += 1;
                    report.bytes_copied += n;
                }
            }
            progress(i + 1, members.len());
        }
        Ok(report)
    }
}
