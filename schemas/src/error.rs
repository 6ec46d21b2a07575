//! Errors raised while validating schema values.

/// A value that does not fit the shared vocabulary.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SchemaError {
    /// An episode id that is neither a ULID nor a UUID.
    #[error("episode id {0:?} is neither a ULID (26 Crockford base-32 characters) nor a UUID")]
    BadEpisodeId(String),
    /// A source name outside the known set.
    #[error("unknown episode source {0:?}; expected one of teleop, bc, rl, online, scripted")]
    BadSource(String),
    /// A status name outside the known set.
    #[error(
        "unknown episode status {0:?}; expected one of recording, complete, aborted, recovered"
    )]
    BadStatus(String),
    /// A timestamp that could not be read.
    #[error("timestamp {0:?} is not RFC 3339 (e.g. 2026-01-31T12:00:00Z) or a date (2026-01-31)")]
    BadTimestamp(String),
    /// A metadata record whose fields contradict each other or break a rule.
    #[error("invalid episode metadata: {0}")]
    Invalid(String),
}
