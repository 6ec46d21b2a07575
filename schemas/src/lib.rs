//! The shared vocabulary of fowm: what an episode *is* (its identity, where it came from, how it
//! ended, who labelled it), and the types other crates exchange about it. This crate owns the
//! episode metadata record that the recorder writes into every episode file and the catalog
//! indexes, together with its generated JSON Schema. It does no I/O beyond serde.

pub mod episode;
pub mod error;
pub mod id;
pub mod time;
pub mod units;

pub use episode::{
    episode_metadata_schema, CameraSpec, EpisodeMeta, EpisodeStatus, LabelProvenance, Source,
};
pub use error::SchemaError;
pub use id::EpisodeId;
pub use time::Timestamp;
pub use units::{Millimetres, MillimetresPerSecond, MillimetresPerSecond2, Radians};

/// The version of the fowm software (the workspace's version; the one place it is read).
pub const SOFTWARE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The software that wrote an episode, as its metadata's `software_version` records it.
pub const SOFTWARE: &str = concat!("fowm ", env!("CARGO_PKG_VERSION"));
