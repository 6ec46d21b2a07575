//! What a conversion reads: a named subset or a query, resolved against the catalog into episode
//! files with the hashes they must have, plus the content hash that identifies exactly this data.

use std::path::PathBuf;

use fowm_catalog::hash::{bytes_hash, members_hash};
use fowm_catalog::ownership;
use fowm_catalog::{Catalog, Query};
use fowm_schemas::{EpisodeMeta, EpisodeStatus};

use crate::steps::{steps_from_bytes, EpisodeSteps, StepOptions};
use crate::ConvertError;

/// Which episodes to convert.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Selection {
    /// A named subset: its frozen members, in frozen order.
    Subset(String),
    /// A catalog query, evaluated now (oldest first).
    Query(String),
}

impl std::fmt::Display for Selection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Selection::Subset(n) => write!(f, "subset {n}"),
            Selection::Query(q) => write!(f, "query {q:?}"),
        }
    }
}

/// One episode of a resolved selection.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// Episode id.
    pub id: String,
    /// Its catalogued metadata.
    pub meta: EpisodeMeta,
    /// Its file, resolved against the episodes folder.
    pub path: PathBuf,
    /// The file hash the selection froze (a subset) or the catalog holds (a query).
    pub expected_hash: Option<String>,
}

impl Member {
    /// Reads the file once, refuses it if its hash is not the one frozen, and reads it as
    /// control steps. An episode still `recording` is refused without reading its file.
    pub fn read_steps(&self, opts: &StepOptions) -> Result<EpisodeSteps, ConvertError> {
        if self.meta.status == EpisodeStatus::Recording {
            return Err(ConvertError::Recording {
                id: self.id.clone(),
                path: self.path.clone(),
                live: ownership::is_live(&self.path).unwrap_or(false),
            });
        }
        let bytes = std::fs::read(&self.path).map_err(|e| ConvertError::Damaged {
            id: self.id.clone(),
            path: self.path.clone(),
            why: e.to_string(),
        })?;
        if let Some(expected) = &self.expected_hash {
            let found = bytes_hash(&bytes);
            if &found != expected {
                return Err(ConvertError::Changed {
                    id: self.id.clone(),
                    path: self.path.clone(),
                    expected: expected.clone(),
                    found,
                });
            }
        }
        steps_from_bytes(&self.id, &self.path, &bytes, self.meta.fps, opts)
    }
}

/// A selection resolved against the catalog.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    /// What was asked for.
    pub selection: Selection,
    /// `sha256:` over the ordered (id, file hash) pairs: equal hashes mean the same data.
    pub content_hash: String,
    /// The episodes, in order.
    pub members: Vec<Member>,
}

impl Selection {
    /// Looks the episodes up. An empty result, or a subset member that has left the catalog, is
    /// an error: converting "nothing" is never what was meant.
    pub fn resolve(&self, catalog: &Catalog) -> Result<Resolved, ConvertError> {
        let (pairs, content_hash) = match self {
            Selection::Subset(name) => {
                let detail = catalog.subset(name)?;
                if !detail.missing.is_empty() {
                    return Err(ConvertError::Mismatch(format!(
                        "subset {name} names episodes no longer in the catalog: {}",
                        detail.missing.join(", ")
                    )));
                }
                (
                    catalog.subset_members(name)?,
                    detail.subset.content_hash.clone(),
                )
            }
            Selection::Query(text) => {
                let q = Query::parse(text)?;
                let mut pairs = Vec::new();
                for id in catalog.query_ids(&q)? {
                    let rec = catalog.get(&id)?;
                    pairs.push((id, rec.meta.content_hash.clone()));
                }
                let h = members_hash(pairs.iter().map(|(i, h)| (i.as_str(), h.as_deref())));
                (pairs, h)
            }
        };
        if pairs.is_empty() {
            return Err(ConvertError::Options(format!(
                "{self} selects no episodes; check it with `fowm catalog query`"
            )));
        }
        let mut members = Vec::with_capacity(pairs.len());
        for (id, hash) in pairs {
            let rec = catalog.get(&id)?;
            let path = catalog.resolve_path(&rec.meta.file);
            members.push(Member {
                id,
                meta: rec.meta,
                path,
                expected_hash: hash,
            });
        }
        Ok(Resolved {
            selection: self.clone(),
            content_hash,
            members,
        })
    }
}

/// Runs `work` on `members` on `threads` worker threads and hands each result to `consume` in
/// member order on the calling thread, so output files come out in order while decoding runs in
/// parallel with writing. At most `2 × threads` results wait to be consumed (bounding memory).
/// Stops at the first error `consume` returns.
pub fn in_order<T: Send>(
    members: &[Member],
    threads: usize,
    work: &(dyn Fn(&Member) -> T + Sync),
    consume: &mut dyn FnMut(&Member, T) -> Result<(), ConvertError>,
) -> Result<(), ConvertError> {
    use std::collections::BTreeMap;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::{mpsc, Condvar, Mutex};

    let n = members.len();
    let threads = threads.clamp(1, n.max(1));
    let window = 2 * threads;
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let consumed = (Mutex::new(0usize), Condvar::new());
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::channel::<(usize, T)>();
        for _ in 0..threads {
            let tx = tx.clone();
            let (next, stop, consumed) = (&next, &stop, &consumed);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                {
                    let (m, cv) = consumed;
                    let mut done = m.lock().expect("no panics while held");
                    while i >= *done + window && !stop.load(Ordering::SeqCst) {
                        done = cv.wait(done).expect("no panics while held");
                    }
                }
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                if tx.send((i, work(&members[i]))).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        let mut pending = BTreeMap::new();
        let mut want = 0;
        let mut result = Ok(());
        for (i, r) in rx.iter() {
            pending.insert(i, r);
            while let Some(r) = pending.remove(&want) {
                result = consume(&members[want], r);
                want += 1;
                let (m, cv) = &consumed;
                *m.lock().expect("no panics while held") = want;
                cv.notify_all();
                if result.is_err() {
                    break;
                }
            }
            if result.is_err() {
                stop.store(true, Ordering::SeqCst);
                consumed.1.notify_all();
                break;
            }
        }
        result
    })
}
