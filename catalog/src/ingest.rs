//! Adding episode metadata to the catalog (insert or update).

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use fowm_schemas::{EpisodeId, EpisodeMeta, EpisodeStatus, Timestamp};

use crate::backend::{Db, Dialect, ToValue, Tx, Value};
use crate::hash::file_hash;
use crate::{params, Catalog, CatalogError, Result};

/// What to do when metadata names a file that is not there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissingFiles {
    /// Refuse the whole batch (the default): a row without its file is a broken promise.
    Error,
    /// Catalogue the row without a hash; `verify` will report it as missing.
    Allow,
}

/// How [`Catalog::add`] treats the files behind the metadata.
#[derive(Debug, Clone)]
pub struct IngestOptions {
    /// Missing files: refuse or allow. Episodes still `recording` are neither checked nor hashed.
    pub missing: MissingFiles,
    /// Read every file to compute (and check) its hash. Off only for generated benchmark data
    /// whose files do not exist.
    pub hash_files: bool,
    /// Rows per transaction; smaller batches let other writers in between.
    pub batch_size: usize,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            missing: MissingFiles::Error,
            hash_files: true,
            batch_size: usize::MAX,
        }
    }
}

impl IngestOptions {
    /// Takes the metadata as given without looking at files (benchmarks, generated data).
    pub fn trusted() -> Self {
        IngestOptions {
            missing: MissingFiles::Allow,
            hash_files: false,
            batch_size: usize::MAX,
        }
    }
}

/// One piece of metadata to add, with where it came from (for error messages).
#[derive(Debug, Clone)]
pub struct IngestItem {
    /// File and position the metadata was read from, e.g. `meta/ep1.json` or `all.jsonl:12`.
    pub origin: String,
    /// The metadata; a relative `file` is read relative to the episodes folder.
    pub meta: EpisodeMeta,
}

/// What [`Catalog::add`] did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct AddReport {
    /// Rows that were new.
    pub inserted: usize,
    /// Rows that replaced an existing row with the same id (or file).
    pub updated: usize,
    /// Every id written, in input order.
    pub ids: Vec<String>,
    /// Files outside the home's episodes folder, catalogued by absolute path as external:
    /// recovery and rebuild never move or rewrite them, and `verify` only hashes them.
    pub external: Vec<String>,
}

/// Metadata checked and ready to write: its origin (for messages) and the file as stored.
#[derive(Debug, Clone)]
pub(crate) struct Prepared {
    pub(crate) origin: String,
    pub(crate) meta: EpisodeMeta,
    pub(crate) stored_file: String,
}

impl Catalog {
    /// Inserts or updates one row per item. Every item is validated (and, by default, its file
    /// hashed and checked against any hash the metadata claims) before anything is written, so a
    /// bad item rejects the whole call and leaves the catalog unchanged.
    pub fn add(&mut self, items: Vec<IngestItem>, opts: &IngestOptions) -> Result<AddReport> {
        // One id twice in one call would leave only the last row, silently.
        let mut seen: std::collections::HashMap<&str, &str> = std::collections::HashMap::new();
        for item in &items {
            if let Some(id) = &item.meta.id {
                if let Some(first) = seen.insert(id.as_str(), &item.origin) {
                    return Err(CatalogError::DuplicateId {
                        id: id.to_string(),
                        first: first.to_string(),
                        second: item.origin.clone(),
                    });
                }
            }
        }
        let prepared = items
            .into_iter()
            .map(|item| self.prepare(item, opts))
            .collect::<Result<Vec<_>>>()?;
        let mut files: std::collections::HashMap<&str, &str> = std::collections::HashMap::new();
        for p in &prepared {
            if let Some(first) = files.insert(p.stored_file.as_str(), &p.origin) {
                return Err(CatalogError::DuplicateFile {
                    file: p.stored_file.clone(),
                    first: first.to_string(),
                    second: p.origin.clone(),
                });
            }
        }
        let mut report = AddReport {
            external: prepared
                .iter()
                .filter(|p| Path::new(&p.stored_file).is_absolute())
                .map(|p| p.stored_file.clone())
                .collect(),
            ..AddReport::default()
        };
        let now = Timestamp::now().to_string();
        for batch in prepared.chunks(opts.batch_size.max(1)) {
            let (ins, upd, ids) = self.write(|tx| write_batch(tx, batch, &now, None))?;
            report.inserted += ins;
            report.updated += upd;
            report.ids.extend(ids);
        }
        Ok(report)
    }

    fn prepare(&self, item: IngestItem, opts: &IngestOptions) -> Result<Prepared> {
        let IngestItem { origin, mut meta } = item;
        meta.validate().map_err(|source| CatalogError::Meta {
            origin: origin.clone(),
            source,
        })?;
        let stored_file = self.stored_path(Path::new(&meta.file));
        let file: PathBuf = self.resolve_path(&stored_file);
        if meta.status == EpisodeStatus::Recording {
            // Still being written: any hash would be stale at once. Recovery or the recorder's
            // clean finish hashes it.
            meta.content_hash = None;
        } else if opts.hash_files {
            match std::fs::metadata(&file) {
                Ok(m) if m.is_file() => {
                    let actual = file_hash(&file)?;
                    if let Some(claimed) = &meta.content_hash {
                        if claimed != &actual {
                            return Err(CatalogError::HashMismatch {
                                origin,
                                file,
                                claimed: claimed.clone(),
                                actual,
                            });
                        }
                    }
                    meta.content_hash = Some(actual);
                }
                Ok(_) => {
                    return Err(CatalogError::io(
                        &file,
                        std::io::Error::other("is not a regular file"),
                    ))
                }
                // A claimed hash is kept: verify checks it if the file turns up.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    if opts.missing == MissingFiles::Error {
                        return Err(CatalogError::MissingFile { origin, file });
                    }
                }
                Err(e) => return Err(CatalogError::io(&file, e)),
            }
        }
        meta.file = stored_file.clone();
        Ok(Prepared {
            origin,
            meta,
            stored_file,
        })
    }
}

// New rows and existing rows take separate plain statements: an upsert would make SQLite keep a
// statement journal for every row, which costs bulk ingest about a tenth of its time.
/// The columns [`row_params`] fills, in order.
const EPISODE_COLUMNS: &str = "id, task, source, variant, status, success, return, length, fps, \
    duration_s, operator, robot, started_at, ended_at, file, content_hash, added_at, run, \
    checkpoint, trial, station";

const INSERT_SQLITE: &str = "INSERT INTO episodes (id, task, source, variant, status, success, \
    return, length, fps, duration_s, operator, robot, started_at, ended_at, file, content_hash, \
    added_at, run, checkpoint, trial, station) \
    VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, \
    ?21)";

/// Updates the row with id `?1`; `station` stays when `?21` is null. A macro, so that the
/// PostgreSQL form can add `RETURNING` to the very same text.
macro_rules! update_episode {
    () => {
        "UPDATE episodes SET task = ?2, source = ?3, variant = ?4, status = ?5, success = ?6, \
         return = ?7, length = ?8, fps = ?9, duration_s = ?10, operator = ?11, robot = ?12, \
         started_at = ?13, ended_at = ?14, file = ?15, content_hash = ?16, added_at = ?17, \
         run = ?18, checkpoint = ?19, trial = ?20, station = coalesce(?21, station) WHERE id = ?1"
    };
}

const UPDATE_SQLITE: &str = update_episode!();

/// [`UPDATE_SQLITE`] returning the row's `seq`, for PostgreSQL.
const UPDATE_PG: &str = concat!(update_episode!(), " RETURNING seq");

const INSERT_META: &str = "INSERT INTO episode_meta (seq, meta_json) VALUES (?1, ?2)";

const UPDATE_META: &str = "UPDATE episode_meta SET meta_json = ?2 WHERE seq = ?1";

/// Writes one batch inside `tx`: (rows inserted, rows updated, ids in order). A `station` is
/// recorded on each row (a row updated without one keeps the station it had).
pub(crate) fn write_batch(
    tx: &Tx<'_>,
    batch: &[Prepared],
    now: &str,
    station: Option<&str>,
) -> Result<(usize, usize, Vec<String>)> {
    if tx.dialect() == Dialect::Postgres {
        return write_batch_pg(tx, batch, now, station);
    }
    let (mut inserted, mut updated) = (0, 0);
    let mut ids = Vec::with_capacity(batch.len());
    for p in batch {
        let mut meta = p.meta.clone();
        let owner: Option<String> = tx
            .column(
                "SELECT id FROM episodes WHERE file = ?1",
                params![p.stored_file],
            )?
            .into_iter()
            .next();
        let (id, existed) = resolve(p, owner, |id| {
            Ok(tx
                .row("SELECT 1 FROM episodes WHERE id = ?1", params![id])?
                .is_some())
        })?;
        meta.id = Some(id.clone());
        if existed {
            updated += 1;
        } else {
            inserted += 1;
        }
        let json = serde_json::to_string(&meta).expect("metadata serialises");
        let row = row_params(&meta, p, now, station);
        // No RETURNING here: SQLite runs it as a trigger, and a statement with a trigger keeps a
        // statement journal, which took a third of bulk ingest. `seq` is the rowid.
        let seq = if existed {
            tx.execute(UPDATE_SQLITE, &row)?;
            tx.scalar::<i64>(
                "SELECT seq FROM episodes WHERE id = ?1",
                params![id.as_str()],
            )?
        } else {
            tx.execute(INSERT_SQLITE, &row)?;
            let Tx::Sqlite(c) = tx else {
                unreachable!("SQLite dialect")
            };
            c.last_insert_rowid()
        };
        tx.execute(
            if existed { UPDATE_META } else { INSERT_META },
            params![seq, json],
        )?;
        ids.push(id.to_string());
    }
    Ok((inserted, updated, ids))
}

/// The id an item is written under and whether a row with that id exists already: its own id,
/// else the id of the row already naming its file, else a new one. A file another episode owns
/// is refused.
fn resolve(
    p: &Prepared,
    owner: Option<String>,
    exists: impl FnOnce(&str) -> Result<bool>,
) -> Result<(EpisodeId, bool)> {
    Ok(match (&p.meta.id, owner) {
        (Some(id), Some(owner)) if owner != id.as_str() => {
            return Err(CatalogError::FileTaken {
                origin: p.origin.clone(),
                file: p.stored_file.clone(),
                existing: owner,
            })
        }
        (Some(id), Some(_)) => (id.clone(), true),
        // The episode may be catalogued with its file elsewhere (moved).
        (Some(id), None) => (id.clone(), exists(id.as_str())?),
        (None, Some(owner)) => {
            let id = owner
                .parse::<EpisodeId>()
                .map_err(|source| CatalogError::Meta {
                    origin: format!("catalogued episode {owner}"),
                    source,
                })?;
            (id, true)
        }
        (None, None) => (EpisodeId::generate(), false),
    })
}

/// The 21 parameters of [`INSERT_SQLITE`] and the updates, in their order (`meta.id` assigned).
fn row_params(meta: &EpisodeMeta, p: &Prepared, now: &str, station: Option<&str>) -> Vec<Value> {
    params![
        meta.id.as_ref().map(|i| i.as_str()),
        meta.task,
        meta.source.as_str(),
        meta.variant,
        meta.status.as_str(),
        meta.success.map(i64::from),
        meta.return_,
        meta.length as i64,
        meta.fps,
        meta.duration_s(),
        meta.operator,
        meta.robot,
        meta.started_at.to_string(),
        meta.ended_at.map(|t| t.to_string()),
        p.stored_file,
        meta.content_hash,
        now,
        meta.run,
        meta.checkpoint,
        meta.trial,
        station,
    ]
    .to_vec()
}

/// Files or ids per lookup statement on PostgreSQL, well under the protocol's 65,535 parameters.
const PG_KEYS_PER_LOOKUP: usize = 500;

/// [`write_batch`] on PostgreSQL, where every statement is a round trip to the server: the
/// existing rows of the whole batch are looked up in two queries per chunk, and new rows go in by
/// binary `COPY`, instead of several statements per row. Same checks, same outcome.
fn write_batch_pg(
    tx: &Tx<'_>,
    batch: &[Prepared],
    now: &str,
    station: Option<&str>,
) -> Result<(usize, usize, Vec<String>)> {
    let mut by_file: HashMap<String, String> = HashMap::new();
    let mut known: HashSet<String> = HashSet::new();
    for chunk in batch.chunks(PG_KEYS_PER_LOOKUP) {
        let files: Vec<Value> = chunk.iter().map(|p| p.stored_file.to_value()).collect();
        let ids: Vec<Value> = chunk
            .iter()
            .filter_map(|p| p.meta.id.as_ref().map(|i| i.as_str().to_value()))
            .collect();
        // Two lookups, each answered by its unique index (an OR of both lists would scan).
        let by_files = format!(
            "SELECT id, file FROM episodes WHERE file IN ({})",
            marks(files.len())
        );
        for r in tx.rows_for_values(&by_files, &files)? {
            let (id, file): (String, String) = (r.get(0)?, r.get(1)?);
            known.insert(id.clone());
            by_file.insert(file, id);
        }
        if !ids.is_empty() {
            let by_ids = format!("SELECT id FROM episodes WHERE id IN ({})", marks(ids.len()));
            for r in tx.rows_for_values(&by_ids, &ids)? {
                known.insert(r.get(0)?);
            }
        }
    }
    let (mut inserted, mut updated) = (0, 0);
    let mut ids = Vec::with_capacity(batch.len());
    let mut fresh: Vec<(EpisodeMeta, &Prepared)> = Vec::new();
    for p in batch {
        let mut meta = p.meta.clone();
        let owner = by_file.get(&p.stored_file).cloned();
        let (id, existed) = resolve(p, owner, |id| Ok(known.contains(id)))?;
        meta.id = Some(id.clone());
        ids.push(id.to_string());
        if existed {
            updated += 1;
            let json = serde_json::to_string(&meta).expect("metadata serialises");
            let seq: i64 = tx.scalar(UPDATE_PG, &row_params(&meta, p, now, station))?;
            tx.execute(UPDATE_META, params![seq, json])?;
        } else {
            inserted += 1;
            fresh.push((meta, p));
        }
    }
    if !fresh.is_empty() {
        let Tx::Postgres(pg) = tx else {
            unreachable!("PostgreSQL dialect")
        };
        // Seqs are taken from the column's own sequence first, in input order as SQLite assigns
        // them, so both tables go in by COPY, without a round trip per row or per statement.
        let mut seqs: Vec<i64> = tx.column(
            "SELECT nextval(pg_get_serial_sequence('episodes', 'seq')) \
             FROM generate_series(1, ?1)",
            params![fresh.len() as i64],
        )?;
        seqs.sort_unstable();
        let rows = fresh.iter().zip(&seqs).map(|((meta, p), seq)| {
            let mut row = Vec::with_capacity(22);
            row.push(Value::Integer(*seq));
            row.extend(row_params(meta, p, now, station));
            row
        });
        pg.copy_in("episodes", &format!("seq, {EPISODE_COLUMNS}"), rows)?;
        let metas = fresh.iter().zip(&seqs).map(|((meta, _), seq)| {
            vec![
                Value::Integer(*seq),
                Value::Text(serde_json::to_string(meta).expect("metadata serialises")),
            ]
        });
        pg.copy_in("episode_meta", "seq, meta_json", metas)?;
    }
    Ok((inserted, updated, ids))
}

fn marks(n: usize) -> String {
    vec!["?"; n].join(", ")
}
