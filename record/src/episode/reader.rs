//! Reading an episode file from start to end, finished or not: the metadata (the last `episode`
//! record), message counts per channel, the time span, and the detections. A file cut short by a
//! crash reads up to its last closed chunk; where reading stopped is reported, not hidden.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fowm_schemas::EpisodeMeta;

use crate::episode::{read_mcap, records, EpisodeError, META_KEY, META_RECORD};

/// Messages on one channel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MessageCount {
    /// The topic.
    pub topic: String,
    /// Its schema's name.
    pub schema: String,
    /// Its message encoding.
    pub encoding: String,
    /// Messages read.
    pub messages: u64,
}

/// One detection read back.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectionPoint {
    /// Control step.
    pub step: u64,
    /// Host time, ns.
    pub log_time: u64,
    /// Reward level.
    pub reward: f64,
    /// Success.
    pub success: bool,
}

/// What a file holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EpisodeSummary {
    /// The file.
    pub path: PathBuf,
    /// The episode metadata (the last record), if one was read.
    pub meta: Option<EpisodeMeta>,
    /// Channels in the order they appear.
    pub channels: Vec<MessageCount>,
    /// All messages read.
    pub messages: u64,
    /// Earliest and latest `log_time`, ns.
    pub span: Option<(u64, u64)>,
    /// The detections, in order.
    pub detections: Vec<DetectionPoint>,
    /// Whether the file ends properly (footer and end magic).
    pub complete: bool,
    /// Why reading stopped early, for a cut-off or damaged file.
    pub stopped: Option<String>,
    /// Reading stopped on damage (a bad CRC, a chunk that does not decompress, a record that does
    /// not parse), not merely where a crash cut the file off.
    pub damaged: bool,
}

impl EpisodeSummary {
    /// Duration from the first to the last message, seconds.
    pub fn duration_s(&self) -> f64 {
        self.span.map_or(0.0, |(a, b)| (b - a) as f64 / 1e9)
    }
}

/// The episode metadata in an MCAP metadata record, if the record is an episode record.
pub fn meta_of(
    path: &Path,
    m: &mcap::records::Metadata,
) -> Result<Option<EpisodeMeta>, EpisodeError> {
    if m.name != META_RECORD {
        return Ok(None);
    }
    let json = m
        .metadata
        .get(META_KEY)
        .ok_or_else(|| EpisodeError::NoMetadata {
            path: path.to_path_buf(),
            why: format!("the {META_RECORD} record has no {META_KEY} key"),
        })?;
    serde_json::from_str(json)
        .map(Some)
        .map_err(|e| EpisodeError::NoMetadata {
            path: path.to_path_buf(),
            why: format!("its {META_KEY} is not episode metadata: {e}"),
        })
}

/// Reads `path` through.
pub fn read(path: &Path) -> Result<EpisodeSummary, EpisodeError> {
    let bytes = read_mcap(path)?;
    summarize(path, &bytes)
}

/// [`read`] on the bytes of the file at `path`, already read. Any bytes are safe to give it: a
/// damaged file reads up to the damage, and where it stopped is in [`EpisodeSummary::stopped`].
pub fn summarize(path: &Path, bytes: &[u8]) -> Result<EpisodeSummary, EpisodeError> {
    let mut s = EpisodeSummary {
        path: path.to_path_buf(),
        meta: None,
        channels: Vec::new(),
        messages: 0,
        span: None,
        detections: Vec::new(),
        complete: false,
        stopped: None,
        damaged: false,
    };
    let reader = records(path, bytes)?;
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut index: BTreeMap<u16, usize> = BTreeMap::new();
    let mut detection_channel = None;
    for rec in reader {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                s.stopped = Some(e.to_string());
                s.damaged = !e.truncated;
                break;
            }
        };
        use mcap::records::Record;
        match rec {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(c) => {
                if let std::collections::btree_map::Entry::Vacant(e) = index.entry(c.id) {
                    e.insert(s.channels.len());
                    if c.topic == "/detection" {
                        detection_channel = Some(c.id);
                    }
                    s.channels.push(MessageCount {
                        topic: c.topic.clone(),
                        schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                        encoding: c.message_encoding.clone(),
                        messages: 0,
                    });
                }
            }
            Record::Message { header, data } => {
                if let Some(&i) = index.get(&header.channel_id) {
                    s.channels[i].messages += 1;
                }
                s.messages += 1;
                let t = header.log_time;
                s.span = Some(s.span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
                if Some(header.channel_id) == detection_channel {
                    if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&data) {
                        s.detections.push(DetectionPoint {
                            step: v["step"].as_u64().unwrap_or(0),
                            log_time: t,
                            reward: v["reward"].as_f64().unwrap_or(0.0),
                            success: v["success"].as_bool().unwrap_or(false),
                        });
                    }
                }
            }
            Record::Metadata(m) => {
                if let Some(meta) = meta_of(path, &m)? {
                    s.meta = Some(meta);
                }
            }
            Record::Footer(_) => s.complete = true,
            _ => {}
        }
    }
    // A footer without the end magic is not a finished file either.
    s.complete = s.complete && bytes.ends_with(mcap::MAGIC);
    Ok(s)
}
