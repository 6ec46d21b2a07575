//! The episode catalog: one SQLite file (or, for a lab that shares it, a PostgreSQL database
//! behind the same interface, see [`backend`]) that indexes every recorded episode by task, source,
//! variant, status, success, operator, run and tags; freezes named subsets (ordered episode ids plus
//! a content hash) so a training run can name exactly what it used; records runs and checkpoints for
//! lineage; checks itself against the episode files; and compiles the small query language
//! (`task=reach source=bc,teleop success=true since=2026-01-01`) into parameterised SQL. The
//! episode files are the source of truth: everything here can be rebuilt from them.

pub mod backend;
pub mod bench;
pub mod cli;
pub mod curate;
pub mod demo;
pub mod error;
pub mod hash;
pub mod holdout;
pub mod home;
pub mod ingest;
pub mod lineage;
pub mod metadata_file;
pub mod migration;
pub mod ownership;
pub mod pull;
pub mod push;
pub mod query;
pub mod record;
pub mod replace;
pub mod run;
pub mod sql;
pub mod stats;
pub mod store;
pub mod subset;
pub mod tag;
pub mod transfer;
pub mod verify;

pub use backend::{Location, PgTarget};
pub use curate::{Change, CurationEntry, DISCARDED_TAG};
pub use error::CatalogError;
pub use holdout::Holdout;
pub use home::Home;
pub use ingest::{AddReport, IngestItem, IngestOptions, MissingFiles};
pub use lineage::{EpisodeLink, Lineage, RunLink};
pub use pull::PullReport;
pub use push::{PushOptions, PushReport};
pub use query::{Query, QUERY_KEYS};
pub use record::{EpisodeRecord, EpisodeRow};
pub use run::{Checkpoint, Run, RunKind};
pub use stats::{GroupKey, StatsRow};
pub use store::Catalog;
pub use subset::{Subset, SubsetDiff, SubsetRefresh};
pub use verify::VerifyReport;

/// Result type of this crate.
pub type Result<T, E = CatalogError> = std::result::Result<T, E>;
