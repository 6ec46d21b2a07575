//! Episode files: one MCAP file per episode (docs/episode-files.md). Cameras as
//! `foxglove.CompressedImage` (JPEG, protobuf) with a latched `foxglove.CameraCalibration`; robot
//! state at the report rate, actions, proprioception and detections at the control rate, and
//! episode events, each a JSON channel with a JSON Schema; the episode metadata in an MCAP
//! Metadata record named `episode` (written at the start and again at the end: readers take the
//! last); the task configuration as an attachment. zstd chunks are closed at least once a second,
//! so a crash loses at most the last second. `log_time` is one host clock (ns since the Unix
//! epoch) for every channel; device time goes in `publish_time` and in the messages.

pub mod bench;
pub mod reader;
pub mod records;
pub mod recover;
pub mod robustness;
pub mod schema;
pub mod sheet;
pub mod timeline;
pub mod writer;

pub use reader::{EpisodeSummary, MessageCount};
pub use recover::{recover_file, RecoveryReport};
pub use timeline::Timeline;
pub use writer::EpisodeWriter;

/// The name of the MCAP Metadata record holding the episode metadata.
pub const META_RECORD: &str = "episode";
/// The key in that record whose value is the metadata as JSON.
pub const META_KEY: &str = "meta_json";

/// What can go wrong with an episode file.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// Reading or writing the file failed (a full disk shows up here).
    #[error("episode file {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP layer failed.
    #[error("episode file {path}: {source}")]
    Mcap {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// The file is not an MCAP file at all.
    #[error("{path} is not an MCAP episode file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The file.
        path: std::path::PathBuf,
    },
    /// The file holds no usable episode metadata record.
    #[error("episode file {path} has no episode metadata record ({why})")]
    NoMetadata {
        /// The file.
        path: std::path::PathBuf,
        /// What is missing.
        why: String,
    },
    /// A message cannot be decoded as its channel's schema says.
    #[error("episode file {path}: a {topic} message cannot be decoded: {why}")]
    BadMessage {
        /// The file.
        path: std::path::PathBuf,
        /// The message's topic.
        topic: String,
        /// The decoder's message.
        why: String,
    },
    /// Encoding a camera frame failed.
    #[error("episode file {path}: encoding a frame of camera {camera}: {why}")]
    Encode {
        /// The file.
        path: std::path::PathBuf,
        /// The camera.
        camera: String,
        /// Why.
        why: String,
    },
}

impl EpisodeError {
    /// The episode file the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            EpisodeError::Io { path, .. }
            | EpisodeError::Mcap { path, .. }
            | EpisodeError::NotMcap { path }
            | EpisodeError::NoMetadata { path, .. }
            | EpisodeError::BadMessage { path, .. }
            | EpisodeError::Encode { path, .. } => path,
        }
    }
}

/// The bytes of the episode file at `path`, refusing anything that is not MCAP.
pub fn read_mcap(path: &std::path::Path) -> Result<Vec<u8>, EpisodeError> {
    let bytes = std::fs::read(path).map_err(|source| EpisodeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    check_mcap(path, &bytes)?;
    Ok(bytes)
}

/// Refuses `bytes` (the file at `path`) unless they start with the MCAP magic.
pub fn check_mcap(path: &std::path::Path, bytes: &[u8]) -> Result<(), EpisodeError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(EpisodeError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

/// Every record of `bytes` (the file at `path`) in file order, chunks unpacked, finished or not:
/// a cut-off or damaged file ends with an error item where reading stopped. Every length is
/// checked before it is used (see [`records`](mod@records)), so no file can make the reader
/// allocate more than it holds or panic.
pub fn records<'a>(
    path: &std::path::Path,
    bytes: &'a [u8],
) -> Result<records::Records<'a>, EpisodeError> {
    check_mcap(path, bytes)?;
    Ok(records::Records::new(bytes))
}

/// Syncs the folder holding `path`, so a new or renamed entry there survives a power loss.
pub(crate) fn sync_parent(path: &std::path::Path) {
    if let Some(dir) = path.parent() {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
}

/// Nanoseconds since the Unix epoch, now.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// `{sec, nsec}` of a time in ns, as Foxglove's JSON schemas have it.
pub fn json_time(ns: u64) -> serde_json::Value {
    serde_json::json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}
