//! Salvaging a file whose recorder died (SIGKILL, power loss): every record of every closed chunk
//! is copied, in order, into a new valid file, with a final metadata record saying it was
//! recovered and how much was kept. The original bytes are kept (moved into a folder the caller
//! names), so nothing is lost even if the salvage is wrong.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fowm_schemas::{EpisodeMeta, EpisodeStatus, Timestamp};

use crate::episode::reader::meta_of;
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
/// original to `keep_dir/<name>.crashed`. `fallback` is used when the file holds no metadata
/// record.
pub fn recover_file(
    path: &Path,
    fallback: Option<EpisodeMeta>,
    keep_dir: &Path,
) -> Result<RecoveryReport, EpisodeError> {
    let io = |p: &Path, source| EpisodeError::Io {
        path: p.to_path_buf(),
        source,
    };
    let mcap_err = |source| EpisodeError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    let bytes = read_mcap(path)?;
    let tmp = path.with_extension("mcap.recovering");
    let _ = std::fs::remove_file(&tmp);
    let file = std::fs::File::options()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| io(&tmp, e))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(format!("fowm/{} (recovered)", env!("CARGO_PKG_VERSION")))
        .create(std::io::BufWriter::new(file))
        .map_err(mcap_err)?;
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut meta = fallback;
    let mut messages = 0u64;
    let mut last = None;
    let mut consumed = 8u64; // the leading magic
    let reader = mcap::read::LinearReader::new_with_options(
        &bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(mcap_err)?;
    // Walk top-level records to know how many bytes were readable; open chunks record by record.
    for rec in reader {
        let Ok(rec) = rec else { break };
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
                }
                Record::Message { header, data } => {
                    if let Some(&id) = channels.get(&header.channel_id) {
                        let h = mcap::records::MessageHeader {
                            channel_id: id,
                            ..header
                        };
                        w.write_to_known_channel(&h, &data).map_err(mcap_err)?;
                        messages += 1;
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
                let size = data.len() as u64;
                let inner = mcap::read::ChunkReader::new(header, &data).map_err(mcap_err)?;
                let recs: Vec<_> = inner.collect();
                if recs.iter().any(|r| r.is_err()) {
                    break;
                }
                for r in recs.into_iter().flatten() {
                    handle(r, &mut w)?;
                }
                consumed += size;
            }
            other => {
                handle(other, &mut w)?;
            }
        }
    }
    let mut meta = meta.ok_or_else(|| EpisodeError::NoMetadata {
        path: path.to_path_buf(),
        why: "nothing readable before the crash".into(),
    })?;
    let bytes_lost = (bytes.len() as u64).saturating_sub(consumed);
    meta.status = EpisodeStatus::Recovered;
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
    let file = w
        .into_inner()
        .into_inner()
        .map_err(|e| io(&tmp, e.into_error()))?;
    file.sync_all().map_err(|e| io(&tmp, e))?;
    std::fs::create_dir_all(keep_dir).map_err(|e| io(keep_dir, e))?;
    let name = path.file_name().map_or_else(
        || "episode.mcap".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    let original = keep_dir.join(format!("{name}.crashed"));
    std::fs::rename(path, &original).map_err(|e| io(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))?;
    sync_parent(path);
    Ok(RecoveryReport {
        path: path.to_path_buf(),
        original,
        messages,
        bytes_lost,
        last_log_time: last,
        meta,
    })
}
