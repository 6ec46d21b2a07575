//! Errors of the wire protocol layer: what a malformed, truncated or oversized frame is.

/// A byte sequence that is not a valid frame or message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// Fewer bytes than the frame or field needs.
    #[error("{what}: truncated, needs {needed} bytes, got {got}")]
    Truncated {
        /// What was being read.
        what: &'static str,
        /// Bytes required.
        needed: usize,
        /// Bytes available.
        got: usize,
    },
    /// A length field below the minimum its frame kind allows.
    #[error("{what}: length field {length} is below the minimum {min}")]
    BadLength {
        /// What was being read.
        what: &'static str,
        /// The length field's value.
        length: usize,
        /// The smallest valid value.
        min: usize,
    },
    /// A frame larger than any the protocol sends: garbage or a peer that is not an xArm.
    #[error("{what}: length {length} exceeds the limit {max}")]
    Oversized {
        /// What was being read.
        what: &'static str,
        /// The length announced.
        length: usize,
        /// The limit.
        max: usize,
    },
    /// A protocol id outside 0–3.
    #[error("unknown protocol id {0} (expected 2 or 3 for the private protocol)")]
    UnknownProtocol(u16),
    /// A field whose value is out of its documented range.
    #[error("{field} = {value} is out of range ({range})")]
    OutOfRange {
        /// Field name.
        field: &'static str,
        /// Value found.
        value: i64,
        /// The valid range, as text.
        range: &'static str,
    },
    /// A version string that does not follow `<axes>,<type>,<arm sn>,<box sn>,v<maj>.<min>.<rev>`.
    #[error("version string {0:?} does not look like 7,7,XI1303,AC1303,v2.6.0")]
    BadVersion(String),
}
