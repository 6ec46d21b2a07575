//! Pushing a station's episodes to the lab: every episode of the station's own catalog that the
//! lab catalog lacks is copied, verified, into the lab's storage and then catalogued there,
//! with its tags and the station's name.
//!
//! A push may be cut at any point (a lost network, SIGKILL, a full disk) and run again: files are
//! copied under a temporary name and renamed only once verified ([`crate::transfer`]), and rows
//! are written only after their files are in place, in transactions of one batch each. Every
//! step is skipped when its result is already there, so a second push duplicates nothing and a
//! cut one loses nothing. An episode the lab holds with other bytes under the same id is refused
//! before anything is copied, naming both.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use fowm_schemas::{EpisodeStatus, Timestamp};

use crate::backend::Db;
use crate::ingest::{write_batch, Prepared};
use crate::record::parse_meta;
use crate::tag::check_name;
use crate::transfer::{clear_stale, copy_verified, Copied};
use crate::{params, Catalog, CatalogError, Result};

/// Episodes written to the lab per transaction.
pub const DEFAULT_BATCH: usize = 500;

/// How to push.
#[derive(Debug, Clone)]
pub struct PushOptions {
    /// The station's name, recorded with every episode it pushes; its files go under
    /// `FILES/STATION/`.
    pub station: String,
    /// The lab's storage: the folder relative paths of the lab catalog are read under.
    pub files: PathBuf,
    /// Episodes per lab transaction.
    pub batch_size: usize,
}

/// What a push did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PushReport {
    /// The station.
    pub station: String,
    /// Ids newly catalogued in the lab, in catalog order.
    pub pushed: Vec<String>,
    /// Episodes the lab already had with the same bytes.
    pub already: usize,
    /// Files copied and their total size.
    pub files_copied: usize,
    /// Bytes copied.
    pub bytes_copied: u64,
    /// Files already in the lab's storage with the right bytes (from a push that was cut).
    pub files_already_there: usize,
    /// Episodes left for a later push because they are still being recorded.
    pub recording: Vec<String>,
    /// Episodes left out because the station catalogued them without a hash (file missing).
    pub unhashed: Vec<String>,
    /// Seconds spent writing the lab's rows (the rest of a push is copying files).
    pub rows_s: f64,
}

struct Local {
    id: String,
    file: String,
    hash: Option<String>,
    status: String,
    meta_json: String,
}

/// Where the lab keeps a station's file: under the station's folder, at the path the station
/// stored (files it keeps outside its home go under `external/`, prefixed by their id).
pub fn lab_path(station: &str, id: &str, stored: &str) -> String {
    if Path::new(stored).is_absolute() {
        let name = Path::new(stored)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        format!("{station}/external/{id}-{name}")
    } else {
        format!("{station}/{stored}")
    }
}

impl Catalog {
    /// Pushes this catalog's episodes to `lab` (see the module docs). `progress(done, total)` is
    /// called after each file.
    pub fn push_to(
        &self,
        lab: &mut Catalog,
        opts: &PushOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<PushReport> {
        check_name("station name", &opts.station)?;
        let mut report = PushReport {
            station: opts.station.clone(),
            ..PushReport::default()
        };
        let local: Vec<Local> = self
            .conn()
            .rows(
                "SELECT e.id, e.file, e.content_hash, e.status, m.meta_json FROM episodes e \
                 JOIN episode_meta m ON m.seq = e.seq ORDER BY e.started_at, e.id",
                &[],
            )?
            .iter()
            .map(|r| {
                Ok(Local {
                    id: r.get(0)?,
                    file: r.get(1)?,
                    hash: r.get(2)?,
                    status: r.get(3)?,
                    meta_json: r.get(4)?,
                })
            })
            .collect::<Result<_>>()?;
        let mut tags: HashMap<String, Vec<String>> = HashMap::new();
        for r in self.conn().rows(
            "SELECT e.id, t.tag FROM tags t JOIN episodes e ON e.seq = t.seq ORDER BY t.tag",
            &[],
        )? {
            tags.entry(r.get(0)?).or_default().push(r.get(1)?);
        }
        let mut ready = Vec::new();
        for l in local {
            if l.status == EpisodeStatus::Recording.as_str() {
                report.recording.push(l.id);
            } else if l.hash.is_none() {
                report.unhashed.push(l.id);
            } else {
                ready.push(l);
            }
        }
        // What the lab has of these, and any that it holds with other bytes.
        let mut in_lab: HashMap<String, (Option<String>, String)> = HashMap::new();
        for chunk in ready.chunks(500) {
            let marks = vec!["?"; chunk.len()].join(", ");
            let ids: Vec<crate::backend::Value> = chunk
                .iter()
                .map(|l| crate::backend::Value::Text(l.id.clone()))
                .collect();
            for r in lab.conn().rows_for_values(
                &format!("SELECT id, content_hash, file FROM episodes WHERE id IN ({marks})"),
                &ids,
            )? {
                in_lab.insert(r.get(0)?, (r.get(1)?, r.get(2)?));
            }
        }
        let conflicts: Vec<String> = ready
            .iter()
            .filter_map(|l| {
                let (lab_hash, lab_file) = in_lab.get(&l.id)?;
                (lab_hash.as_ref() != l.hash.as_ref()).then(|| {
                    format!(
                        "episode {} is {} here ({}) but {} in the lab ({lab_file})",
                        l.id,
                        l.hash.as_deref().unwrap_or("unhashed"),
                        l.file,
                        lab_hash.as_deref().unwrap_or("unhashed"),
                    )
                })
            })
            .collect();
        if !conflicts.is_empty() {
            return Err(CatalogError::PushConflict {
                count: conflicts.len(),
                first: conflicts[0].clone(),
            });
        }
        clear_stale(&opts.files.join(&opts.station))?;
        let total = ready.len();
        let now = Timestamp::now().to_string();
        let mut batch: Vec<(Prepared, Vec<String>)> = Vec::new();
        // Tags of episodes the lab has already, sent a batch per transaction: a station pushes
        // its whole catalog each time, and a transaction each would be a commit (an fsync on
        // SQLite, a lock round on PostgreSQL) per tagged episode.
        let mut retag: Vec<(String, Vec<String>)> = Vec::new();
        let mut done = 0;
        for l in ready {
            let hash = l.hash.clone().expect("hashed");
            let episode_tags = tags.remove(&l.id).unwrap_or_default();
            if in_lab.contains_key(&l.id) {
                report.already += 1;
                // Tags added since the last push still travel.
                if !episode_tags.is_empty() {
                    retag.push((l.id.clone(), episode_tags));
                    if retag.len() >= opts.batch_size.max(1) {
                        lab.write(|tx| add_tags_of(tx, &retag))?;
                        retag.clear();
                    }
                }
                done += 1;
                progress(done, total);
                continue;
            }
            let rel = lab_path(&opts.station, &l.id, &l.file);
            let src = self.resolve_path(&l.file);
            match copy_verified(&src, &opts.files.join(&rel), &hash)? {
                Copied::AlreadyThere => report.files_already_there += 1,
                Copied::Bytes(n) => {
                    report.files_copied += 1;
                    report.bytes_copied += n;
                }
            }
            let mut meta = parse_meta(&l.id, &l.meta_json)?;
            meta.file = rel.clone();
            meta.content_hash = Some(hash);
            batch.push((
                Prepared {
                    origin: format!("episode {} of station {}", l.id, opts.station),
                    meta,
                    stored_file: rel,
                },
                episode_tags,
            ));
            if batch.len() >= opts.batch_size.max(1) {
                let t = std::time::Instant::now();
                report
                    .pushed
                    .extend(write_pushed(lab, &batch, &now, &opts.station)?);
                report.rows_s += t.elapsed().as_secs_f64();
                batch.clear();
            }
            done += 1;
            progress(done, total);
        }
        if !retag.is_empty() {
            lab.write(|tx| add_tags_of(tx, &retag))?;
        }
        if !batch.is_empty() {
            let t = std::time::Instant::now();
            report
                .pushed
                .extend(write_pushed(lab, &batch, &now, &opts.station)?);
            report.rows_s += t.elapsed().as_secs_f64();
        }
        Ok(report)
    }
}

fn add_tags(db: &impl Db, id: &str, tags: &[String]) -> Result<()> {
    for t in tags {
        db.execute(
            "INSERT INTO tags (tag, seq) SELECT ?1, seq FROM episodes WHERE id = ?2 \
             ON CONFLICT DO NOTHING",
            params![t, id],
        )?;
    }
    Ok(())
}

fn add_tags_of(db: &impl Db, episodes: &[(String, Vec<String>)]) -> Result<()> {
    for (id, tags) in episodes {
        add_tags(db, id, tags)?;
    }
    Ok(())
}

/// One batch of rows, their tags and their station, in one transaction.
fn write_pushed(
    lab: &mut Catalog,
    batch: &[(Prepared, Vec<String>)],
    now: &str,
    station: &str,
) -> Result<Vec<String>> {
    let rows: Vec<Prepared> = batch.iter().map(|(p, _)| p.clone()).collect();
    lab.write(|tx| {
        let (_, _, ids) = write_batch(tx, &rows, now, Some(station))?;
        for (id, (_, tags)) in ids.iter().zip(batch) {
            add_tags(tx, id, tags)?;
        }
        Ok(ids)
    })
}
