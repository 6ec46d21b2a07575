//! The error a recording returns ([`RecordError`]): the catalog, the episode file, the rig or
//! the policy, with a test for the one condition the recorder treats apart (a full disk). Its own
//! module so that the recorder and the recovery sweep, which both return it, do not import each
//! other.

use fowm_catalog::CatalogError;

use crate::episode::EpisodeError;
use crate::policy::PolicyError;
use crate::rig::RigError;

/// What can stop a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The catalog.
    #[error(transparent)]
    Catalog(#[from] CatalogError),
    /// The episode file.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    /// The rig, before the episode could start.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The policy.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The id asked for names an episode the catalog already holds.
    #[error("episode {0} is already in the catalog: an id names one episode")]
    IdTaken(String),
}

impl RecordError {
    /// Whether the disk ran out of space (anywhere in the chain of causes).
    pub fn is_disk_full(&self) -> bool {
        let mut e: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(err) = e {
            if let Some(io) = err.downcast_ref::<std::io::Error>() {
                if io.kind() == std::io::ErrorKind::StorageFull {
                    return true;
                }
            }
            e = err.source();
        }
        false
    }
}
