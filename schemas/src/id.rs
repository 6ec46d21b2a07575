//! Episode identity.

use std::fmt;
use std::str::FromStr;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::SchemaError;

/// The identity of one episode: a ULID (what fowm generates, sortable by creation time) or a UUID
/// (accepted from other tools). Stored in canonical form: ULIDs upper-case, UUIDs lower-case and
/// hyphenated, so the same id always compares equal.
#[derive(
    Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[serde(try_from = "String", into = "String")]
#[schemars(
    with = "String",
    description = "ULID (26 characters, Crockford base 32) or UUID (hyphenated)"
)]
pub struct EpisodeId(String);

impl EpisodeId {
    /// A fresh ULID-based id; ids made later sort after ids made earlier (millisecond resolution).
    pub fn generate() -> Self {
        EpisodeId(ulid::Ulid::new().to_string())
    }

    /// A name-based id (a version 8 UUID from SHA-256 of the name): the same name always gives
    /// the same id. For episodes that a plan records again from the same seeds on another
    /// machine (`fowm learn reproduce`), so that what is keyed by id — subsets, the held-out
    /// split, a carried run's record — names the same episodes there.
    pub fn derived(name: &str) -> Self {
        use sha2::Digest;
        let digest = sha2::Sha256::new()
            .chain_update(b"fowm episode id v1\0")
            .chain_update(name.as_bytes())
            .finalize();
        let mut bytes = [0u8; 16];
        bytes.copy_from_slice(&digest[..16]);
        let u = uuid::Builder::from_custom_bytes(bytes).into_uuid();
        EpisodeId(u.hyphenated().to_string())
    }

    /// The canonical text form.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl FromStr for EpisodeId {
    type Err = SchemaError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        if t.len() == 26 {
            if let Ok(u) = ulid::Ulid::from_string(t) {
                return Ok(EpisodeId(u.to_string()));
            }
        }
        if t.len() == 36 || t.len() == 32 {
            if let Ok(u) = uuid::Uuid::parse_str(t) {
                return Ok(EpisodeId(u.hyphenated().to_string()));
            }
        }
        Err(SchemaError::BadEpisodeId(s.to_string()))
    }
}

impl TryFrom<String> for EpisodeId {
    type Error = SchemaError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<EpisodeId> for String {
    fn from(id: EpisodeId) -> String {
        id.0
    }
}

impl fmt::Display for EpisodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ulid_and_uuid_are_canonicalised() {
        let u: EpisodeId = "01arz3ndektsv4rrffq69g5fav".parse().unwrap();
        assert_eq!(u.as_str(), "01ARZ3NDEKTSV4RRFFQ69G5FAV");
        let v: EpisodeId = "67E55044-10B1-426F-9247-BB680E5FE0C8".parse().unwrap();
        assert_eq!(v.as_str(), "67e55044-10b1-426f-9247-bb680e5fe0c8");
        let w: EpisodeId = "67e5504410b1426f9247bb680e5fe0c8".parse().unwrap();
        assert_eq!(v, w);
    }

    #[test]
    fn junk_is_refused() {
        for bad in [
            "",
            "episode-1",
            "01ARZ3NDEKTSV4RRFFQ69G5FA!",
            "'; DROP TABLE episodes; --",
        ] {
            assert!(bad.parse::<EpisodeId>().is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn derived_ids_are_stable_distinct_and_canonical() {
        let a = EpisodeId::derived("repro-reach-bc-a/10000");
        assert_eq!(a, EpisodeId::derived("repro-reach-bc-a/10000"));
        assert_ne!(a, EpisodeId::derived("repro-reach-bc-a/10001"));
        // A version 8 UUID that parses back to itself.
        assert_eq!(a.as_str().as_bytes()[14], b'8');
        assert_eq!(a.as_str().parse::<EpisodeId>().unwrap(), a);
    }

    #[test]
    fn generated_ids_sort_by_time() {
        let a = EpisodeId::generate();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = EpisodeId::generate();
        assert!(a < b);
    }
}
