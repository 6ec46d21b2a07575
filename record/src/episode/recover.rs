//! Salvaging a file whose recorder died (SIGKILL, power loss): every record of every closed chunk
//! is copied, in order, into a new valid file, with a final metadata record saying it was
//! recovered and how much was kept. The original bytes are kept (moved into a folder the caller
//! names), so nothing is lost even if the salvage is wrong.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fowm_catalog::ownership::{self, EpisodeLock};
use fowm_schemas::{EpisodeMeta, EpisodeStatus, Timestamp};

use crate::episode::reader::meta_of;
use crate::episode::records::{chunk_records, TopLevel};
use crate::episode::{read_mcap, sync_parent, EpisodeError, META_KEY, META_RECORD};

/// What a recovery kept.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecoveryReport {
    /// The recovered file (at the original path).
    pub path: PathBuf,
    /// Where the original bytes were kept.
    pub original: PathBuf,
    /// Messages salvaged.
    pub messages: u64,
    /// Bytes of the original that could not be read (the open chunk).
    pub bytes_lost: u64,
    /// The last salvaged message's `log_time`, ns.
    pub last_log_time: Option<u64>,
    /// The metadata as rewritten (status `recovered`).
    pub meta: EpisodeMeta,
}

/// Recovers `path` in place: salvages its closed chunks into a new file at `path`, moving the
/// original to `keep_dir/<name>.crashed` (never over an earlier copy). `fallback` is used when the
/// file holds no metadata record. The new file is locked before it takes the original's place;
/// the caller holds the returned lock until the catalog row is updated. The caller must own the
/// original (hold its lock, see `fowm_catalog::ownership`).
pub fn recover_file(
    path: &Path,
    fallback: Option<EpisodeMeta>,
    keep_dir: &Path,
) -> Result<(RecoveryReport, EpisodeLock), EpisodeError> {
    let io = |p: &Path, source| EpisodeError::Io {
        path: p.to_path_buf(),
        source,
    };
    let bytes = read_mcap(path)?;
    let tmp = path.with_extension("mcap.recovering");
    let _ = std::fs::remove_file(&tmp);
    let (file, lock) = ownership::lock_new(&tmp).map_err(|e| io(&tmp, e))?;
    // Removes the half-written salvage if we return early with an error.
    let mut litter = Litter(Some(tmp.clone()));
    let buffered = std::io::BufWriter::new(file);
    let (salvaged, buffered) = salvage(path, &bytes, fallback, buffered)?;
    let file = buffered
        .into_inner()
        .map_err(|e| io(&tmp, e.into_error()))?;
    file.sync_all().map_err(|e| io(&tmp, e))?;
    // The original gets its second name first, so that whatever fails next, its bytes stay.
    let original = link_kept(path, keep_dir)?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))?;
    litter.0 = None;
    sync_parent(path);
    Ok((
        RecoveryReport {
            path: path.to_path_buf(),
            original,
            messages: salvaged.messages,
            bytes_lost: salvaged.bytes_lost,
            last_log_time: salvaged.last_log_time,
            meta: salvaged.meta,
        },
        lock,
    ))
}

/// What [`salvage`] kept.
pub struct Salvaged {
    /// Messages copied.
    pub messages: u64,
    /// Bytes of the original that could not be read.
    pub bytes_lost: u64,
    /// The last kept message's `log_time`, ns.
    pub last_log_time: Option<u64>,
    /// The metadata as written at the end (status `recovered`, steps counted).
    pub meta: EpisodeMeta,
}

/// Copies every record of every whole chunk of `bytes` (the file at `path`) into a new MCAP file
/// written to `out`, ending with the metadata record marked `recovered`; returns what was kept and
/// `out`. Any bytes are safe to give it: reading stops at the first damage.
pub fn salvage<W: std::io::Write + std::io::Seek>(
    path: &Path,
    bytes: &[u8],
    fallback: Option<EpisodeMeta>,
    out: W,
) -> Result<(Salvaged, W), EpisodeError> {
    let mcap_err = |source| EpisodeError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(format!(
            "fowm/{} (recovered)",
            fowm_schemas::SOFTWARE_VERSION
        ))
        .create(out)
        .map_err(mcap_err)?;
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut meta = fallback;
    let mut messages = 0u64;
    let mut last = None;
    let mut steps = StepsKept::default();
    let mut consumed = mcap::MAGIC.len() as u64;
    // Walk top-level records to know how many bytes were readable; a chunk is kept only whole.
    let mut top = TopLevel::new(bytes);
    while let Some(Ok((offset, rec))) = top.next() {
        use mcap::records::Record;
        let mut handle = |rec: Record<'_>, w: &mut mcap::Writer<_>| -> Result<(), EpisodeError> {
            match rec {
                Record::Schema { header, data } => {
                    let id = w
                        .add_schema(&header.name, &header.encoding, &data)
                        .map_err(mcap_err)?;
                    schemas.insert(header.id, id);
                }
                Record::Channel(c) => {
                    let sid = schemas.get(&c.schema_id).copied().unwrap_or(0);
                    let id = w
                        .add_channel(sid, &c.topic, &c.message_encoding, &c.metadata)
                        .map_err(mcap_err)?;
                    channels.insert(c.id, id);
                    steps.channel(c.id, &c.topic);
                }
                Record::Message { header, data } => {
                    if let Some(&id) = channels.get(&header.channel_id) {
                        let h = mcap::records::MessageHeader {
                            channel_id: id,
                            ..header
                        };
                        w.write_to_known_channel(&h, &data).map_err(mcap_err)?;
                        messages += 1;
                        steps.message(header.channel_id, &data);
                        last = Some(last.map_or(header.log_time, |l: u64| l.max(header.log_time)));
                    }
                }
                Record::Metadata(m) => {
                    if let Some(m) = meta_of(path, &m)? {
                        meta = Some(m);
                    }
                }
                Record::Attachment { header, data, .. } => {
                    w.attach(&mcap::Attachment {
                        log_time: header.log_time,
                        create_time: header.create_time,
                        name: header.name.clone(),
                        media_type: header.media_type.clone(),
                        data,
                    })
                    .map_err(mcap_err)?;
                }
                _ => {}
            }
            Ok(())
        };
        match rec {
            Record::Chunk { header, data } => {
                let (recs, damaged) = chunk_records(offset, &header, &data);
                if damaged.is_some() {
                    break;
                }
                for r in recs {
                    handle(r, &mut w)?;
                }
            }
            other => handle(other, &mut w)?,
        }
        consumed = top.consumed();
    }
    let mut meta = meta.ok_or_else(|| EpisodeError::NoMetadata {
        path: path.to_path_buf(),
        why: "nothing readable before the crash".into(),
    })?;
    let bytes_lost = (bytes.len() as u64).saturating_sub(consumed);
    meta.status = EpisodeStatus::Recovered;
    steps.apply(&mut meta);
    if let Some(t) = last {
        meta.ended_at = Timestamp::from_unix_micros((t / 1000) as i64);
    }
    meta.extra.insert(
        "recovery".into(),
        serde_json::json!({"messages_kept": messages, "original_bytes": bytes.len(),
            "last_log_time_ns": last}),
    );
    let mut m = BTreeMap::new();
    m.insert(
        META_KEY.to_string(),
        serde_json::to_string(&meta).expect("metadata serialises"),
    );
    m.insert("status".into(), "recovered".into());
    w.write_metadata(&mcap::records::Metadata {
        name: META_RECORD.into(),
        metadata: m,
    })
    .map_err(mcap_err)?;
    w.finish().map_err(mcap_err)?;
    let out = w.into_inner();
    Ok((
        Salvaged {
            messages,
            bytes_lost,
            last_log_time: last,
            meta,
        },
        out,
    ))
}

struct Litter(Option<PathBuf>);

impl Drop for Litter {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Moves the file at `path` into `keep_dir` (see [`link_kept`]) and returns where it went.
pub fn keep_original(path: &Path, keep_dir: &Path) -> Result<PathBuf, EpisodeError> {
    let kept = link_kept(path, keep_dir)?;
    std::fs::remove_file(path).map_err(|source| EpisodeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(kept)
}

/// Gives the file at `path` a second name in `keep_dir`: `<name>.crashed`, or `<name>.crashed.2`,
/// `.3`, … when an earlier copy is there (a kept original is never overwritten).
pub fn link_kept(path: &Path, keep_dir: &Path) -> Result<PathBuf, EpisodeError> {
    let io = |p: &Path, source| EpisodeError::Io {
        path: p.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(keep_dir).map_err(|e| io(keep_dir, e))?;
    let name = path.file_name().map_or_else(
        || "episode.mcap".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    for n in 1u32.. {
        let kept = if n == 1 {
            keep_dir.join(format!("{name}.crashed"))
        } else {
            keep_dir.join(format!("{name}.crashed.{n}"))
        };
        // A hard link never replaces an existing file, as a rename would.
        match std::fs::hard_link(path, &kept) {
            Ok(()) => {
                sync_parent(&kept);
                return Ok(kept);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io(&kept, e)),
        }
    }
    unreachable!("some .crashed.N name is free")
}

/// The control steps a salvaged file holds: action `k` counts once the detection of step `k + 1`
/// (its outcome) was kept too, as the recorder counts a step only after observing its result.
#[derive(Default)]
struct StepsKept {
    action: Option<u16>,
    detection: Option<u16>,
    actions: std::collections::BTreeSet<u64>,
    /// step -> (reward, success, detector, version)
    detections: BTreeMap<u64, (f64, bool, Option<String>, Option<String>)>,
}

impl StepsKept {
    fn channel(&mut self, id: u16, topic: &str) {
        match topic {
            "/robot/action" => self.action = Some(id),
            "/detection" => self.detection = Some(id),
            _ => {}
        }
    }

    fn message(&mut self, channel: u16, data: &[u8]) {
        let of = Some(channel);
        if of != self.action && of != self.detection {
            return;
        }
        let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) else {
            return;
        };
        let Some(step) = v["step"].as_u64() else {
            return;
        };
        if of == self.action {
            self.actions.insert(step);
        } else {
            self.detections.insert(
                step,
                (
                    v["reward"].as_f64().unwrap_or(0.0),
                    v["success"].as_bool().unwrap_or(false),
                    v["detector"].as_str().map(str::to_string),
                    v["version"].as_u64().map(|n| n.to_string()),
                ),
            );
        }
    }

    /// Sets the length, return and (from the last kept outcome) success of `meta`.
    fn apply(&self, meta: &mut EpisodeMeta) {
        let kept: Vec<u64> = self
            .actions
            .iter()
            .copied()
            .filter(|k| self.detections.contains_key(&(k + 1)))
            .collect();
        meta.length = kept.len() as u64;
        if kept.is_empty() {
            return;
        }
        meta.return_ = Some(kept.iter().map(|k| self.detections[&(k + 1)].0).sum());
        let last = kept[kept.len() - 1] + 1;
        let (_, success, detector, version) = &self.detections[&last];
        meta.success = Some(*success);
        if let (Some(name), Some(version)) = (detector, version) {
            meta.label = Some(fowm_schemas::LabelProvenance::Detector {
                name: name.clone(),
                version: version.clone(),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second recovery of a file with the same name keeps both originals (each retry used to
    /// overwrite the one saved copy).
    #[test]
    fn a_kept_original_is_never_overwritten() {
        let d = tempfile::tempdir().unwrap();
        let keep = d.path().join(".crashed");
        let f = d.path().join("ep.mcap");
        std::fs::write(&f, b"first").unwrap();
        let a = keep_original(&f, &keep).unwrap();
        std::fs::write(&f, b"second").unwrap();
        let b = link_kept(&f, &keep).unwrap();
        assert_eq!(a, keep.join("ep.mcap.crashed"));
        assert_eq!(b, keep.join("ep.mcap.crashed.2"));
        assert_eq!(std::fs::read(&a).unwrap(), b"first");
        assert_eq!(std::fs::read(&b).unwrap(), b"second");
        assert_eq!(
            std::fs::read(&f).unwrap(),
            b"second",
            "linking leaves the file"
        );
    }
}
