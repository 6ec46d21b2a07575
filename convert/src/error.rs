//! What can go wrong converting episodes, each error naming the episode, file or feature at fault.

use std::path::PathBuf;

/// A conversion error.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The catalog refused (unknown subset, bad query, database trouble).
    #[error(transparent)]
    Catalog(#[from] fowm_catalog::CatalogError),
    /// An episode file could not be read at all (missing, not MCAP, damaged records).
    #[error("episode {id}: {source}")]
    Episode {
        /// The episode.
        id: String,
        /// The cause, naming the file.
        source: fowm_record::episode::EpisodeError,
    },
    /// An episode file ends early or holds records that cannot be decoded.
    #[error("episode {id} ({path}) is damaged: {why}")]
    Damaged {
        /// The episode.
        id: String,
        /// Its file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The episode is still `recording`: live (its recorder holds the file's lock) or cut off by a
    /// crash and not recovered yet. Its file is not read, so a partial recording never passes
    /// for a whole one.
    #[error("episode {id} ({path}) {}", if *live {
        "is being recorded now by another process; convert it once the recording has ended"
    } else {
        "was cut off while recording and is not recovered yet; run `fowm record recover`"
    })]
    Recording {
        /// The episode.
        id: String,
        /// Its file.
        path: PathBuf,
        /// Whether its recorder is alive.
        live: bool,
    },
    /// The file on disk is not the one the catalog (or the subset) froze.
    #[error(
        "episode {id} ({path}) changed on disk: its hash is {found}, the catalog froze {expected}; \
         run `fowm catalog verify` and refresh or recreate the subset"
    )]
    Changed {
        /// The episode.
        id: String,
        /// Its file.
        path: PathBuf,
        /// The hash frozen.
        expected: String,
        /// The hash now.
        found: String,
    },
    /// A state or action value is NaN or infinite.
    #[error("episode {id}: {what} at step {step} (t = {time_s:.3} s) holds {value}, refusing non-finite values")]
    NonFinite {
        /// The episode.
        id: String,
        /// `observation.state` or `action`.
        what: String,
        /// The control step.
        step: usize,
        /// Seconds since the episode's first observation.
        time_s: f64,
        /// The offending value.
        value: f32,
    },
    /// Episodes of one selection disagree on cameras, sizes or rates.
    #[error("the episodes do not match: {0}")]
    Mismatch(String),
    /// Bad options (an unknown camera, an unsupported size).
    #[error("{0}")]
    Options(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A parquet file could not be written or read.
    #[error("{path}: {why}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// What failed.
        why: String,
    },
    /// A LeRobot dataset is not one we can read.
    #[error("LeRobot dataset {path}: {why}")]
    Dataset {
        /// The dataset folder or file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// A video file could not be encoded, probed or decoded.
    #[error("video {path}: {why}")]
    Video {
        /// The MP4 file.
        path: PathBuf,
        /// What failed (the tool's own message where it gave one).
        why: String,
    },
    /// A program the conversion runs (ffmpeg, ffprobe) is missing or failed to start.
    #[error("{tool}: {why}")]
    Tool {
        /// The program.
        tool: String,
        /// What is wrong, and how to install it.
        why: String,
    },
    /// Recording the benchmark's sim episodes failed.
    #[error("recording benchmark episodes: {0}")]
    Record(String),
    /// A replay-buffer cache file is unreadable.
    #[error("buffer cache {path}: {why}")]
    Cache {
        /// The cache file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

impl ConvertError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ConvertError::Io {
            path: path.into(),
            source,
        }
    }

    /// A parquet error on `path`.
    pub fn parquet(path: impl Into<PathBuf>, why: impl std::fmt::Display) -> Self {
        ConvertError::Parquet {
            path: path.into(),
            why: why.to_string(),
        }
    }

    /// A video error on `path`.
    pub fn video(path: impl Into<PathBuf>, why: impl Into<String>) -> Self {
        ConvertError::Video {
            path: path.into(),
            why: why.into(),
        }
    }

    /// A dataset error on `path`.
    pub fn dataset(path: impl Into<PathBuf>, why: impl Into<String>) -> Self {
        ConvertError::Dataset {
            path: path.into(),
            why: why.into(),
        }
    }

    /// Whether this error is about one bad episode (so `--skip-bad` may pass over it) rather
    /// than about the whole selection.
    pub fn is_bad_episode(&self) -> bool {
        matches!(
            self,
            ConvertError::Episode { .. }
                | ConvertError::Damaged { .. }
                | ConvertError::Changed { .. }
                | ConvertError::NonFinite { .. }
                | ConvertError::Recording { .. }
        )
    }
}
