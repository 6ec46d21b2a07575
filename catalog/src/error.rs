//! Errors of the catalog, each naming the thing at fault.

use std::path::PathBuf;

/// Everything that can go wrong in the catalog.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    /// SQLite refused an operation.
    #[error("catalog database error: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// PostgreSQL refused an operation.
    #[error("lab catalog {target}: {message}")]
    Postgres {
        /// The catalog (URL without password).
        target: String,
        /// The SQLSTATE code, when the server sent one (`42501`: not permitted).
        code: Option<String>,
        /// What the server said.
        message: String,
    },
    /// The lab catalog cannot be reached, or the connection settings are wrong.
    #[error("{0}")]
    Connection(String),
    /// A stored value is not of the kind the catalog expects.
    #[error("catalog value: {0}")]
    Value(String),
    /// A PostgreSQL database without fowm's tables.
    #[error("{0} holds no fowm catalog (schema fowm is missing or incomplete); create one with `fowm catalog init --catalog {0}`")]
    NoPgCatalog(String),
    /// Copying an episode file between a station, the lab's storage and a training machine
    /// failed its checks; nothing wrong was left under the file's name.
    #[error("{0}")]
    Transfer(String),
    /// The lab holds episodes of this station's ids with other bytes.
    #[error("push refused, nothing was copied: {first}{}", if *count > 1 { format!(" (and {} more such episodes)", count - 1) } else { String::new() })]
    PushConflict {
        /// How many episodes conflict.
        count: usize,
        /// The first, naming both sides.
        first: String,
    },
    /// An operation one backend cannot do.
    #[error("{what} works on a SQLite catalog only, not on {location}")]
    Unsupported {
        /// What was asked.
        what: &'static str,
        /// The catalog it was asked of.
        location: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file at fault.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The catalog's folder (or the catalog file) cannot be written: SQLite needs to write beside
    /// the catalog even to read it (its WAL and shared-memory files).
    #[error("the catalog {path} is on a read-only file system or folder ({why}); fowm needs to write there, even to read the catalog (SQLite keeps its WAL beside it): remount it read-write, or copy the home somewhere writable")]
    ReadOnlyHome {
        /// The catalog file.
        path: PathBuf,
        /// What the OS said when we tried to write there.
        why: String,
    },
    /// No catalog exists where one was expected.
    #[error("no catalog at {0} (create one with `fowm catalog init`, or point --home/--catalog at an existing one)")]
    NotFound(PathBuf),
    /// The file is a SQLite database but not a fowm catalog.
    #[error("{0} is not a fowm catalog (its SQLite application id is {1:#x})")]
    NotACatalog(PathBuf, i32),
    /// The catalog was written by a newer fowm.
    #[error("catalog {path} has schema version {found}, newer than this fowm understands ({supported}); upgrade fowm rather than open it with this one")]
    TooNew {
        /// The catalog file.
        path: PathBuf,
        /// Version found in the file.
        found: u32,
        /// Newest version this build knows.
        supported: u32,
    },
    /// A migration step failed; the catalog was left at its old version.
    #[error("upgrading catalog {path} from schema version {from} to {to} failed (nothing was changed): {source}")]
    Migration {
        /// The catalog file.
        path: PathBuf,
        /// Version before the step.
        from: u32,
        /// Version the step aimed at.
        to: u32,
        /// Why it failed.
        source: Box<CatalogError>,
    },
    /// A query term that cannot be understood.
    #[error("{0}")]
    Query(String),
    /// Metadata that breaks the schema rules.
    #[error("{origin}: {source}")]
    Meta {
        /// Which input (file, line, or episode) carried it.
        origin: String,
        /// The rule broken.
        source: fowm_schemas::SchemaError,
    },
    /// A metadata file (or one of its lines or entries) that is not JSON episode metadata.
    #[error("{origin}: {why}")]
    MetadataFile {
        /// The file, with its line (`FILE:N`) or entry (`FILE[N]`).
        origin: String,
        /// What is wrong.
        why: String,
    },
    /// An episode file named by metadata does not exist.
    #[error("{origin}: episode file {file} does not exist")]
    MissingFile {
        /// Which input carried the metadata.
        origin: String,
        /// The missing file.
        file: PathBuf,
    },
    /// An episode file does not have the hash its metadata claims.
    #[error("{origin}: episode file {file} has hash {actual}, but its metadata says {claimed}")]
    HashMismatch {
        /// Which input carried the metadata.
        origin: String,
        /// The file.
        file: PathBuf,
        /// Hash the metadata gives.
        claimed: String,
        /// Hash of the bytes on disk.
        actual: String,
    },
    /// A file is already catalogued under another id.
    #[error("{origin}: file {file} is already catalogued as episode {existing}")]
    FileTaken {
        /// Which input carried the metadata.
        origin: String,
        /// The file.
        file: String,
        /// The id already pointing at it.
        existing: String,
    },
    /// No episode matches an id or id prefix.
    #[error("no episode with id {0:?}")]
    NoSuchEpisode(String),
    /// An id prefix matches several episodes.
    #[error("episode id prefix {prefix:?} is ambiguous: it matches {count} episodes")]
    AmbiguousId {
        /// The prefix given.
        prefix: String,
        /// How many ids start with it.
        count: usize,
    },
    /// No subset of that name.
    #[error("no subset named {0:?}")]
    NoSuchSubset(String),
    /// A subset of that name exists already.
    #[error("a subset named {0:?} exists already (use `subset refresh` to update it, or delete it first)")]
    SubsetExists(String),
    /// No run of that name.
    #[error("no run named {0:?}")]
    NoSuchRun(String),
    /// Neither a run's name nor an episode's id.
    #[error(
        "{0:?} is neither a run nor an episode id in this catalog (see `fowm catalog runs` and \
         `fowm catalog ls`)"
    )]
    NoSuchTarget(String),
    /// A run of that name exists already.
    #[error("a run named {0:?} exists already")]
    RunExists(String),
    /// A run that cannot be deleted: episodes it recorded, or runs it is the parent of, refer
    /// to it.
    #[error("run {run:?} cannot be deleted: {why}")]
    RunInUse {
        /// The run.
        run: String,
        /// What refers to it.
        why: String,
    },
    /// A name (tag, subset, run) that breaks the naming rules.
    #[error("{what} {name:?} is not allowed: {why}")]
    BadName {
        /// What kind of name.
        what: &'static str,
        /// The name given.
        name: String,
        /// The rule.
        why: &'static str,
    },
    /// A statement given to the read-only SQL entry point tried to change something.
    #[error("read-only catalog connection refused the statement: {0}")]
    ReadOnly(String),
    /// Two entries of one batch carry the same episode id.
    #[error(
        "episode id {id} appears twice in one batch: in {first} and in {second}; nothing was added"
    )]
    DuplicateId {
        /// The id.
        id: String,
        /// Where it came first.
        first: String,
        /// Where it came again.
        second: String,
    },
    /// Two entries of one batch name the same file.
    #[error(
        "file {file} appears twice in one batch: in {first} and in {second}; nothing was added"
    )]
    DuplicateFile {
        /// The file as it would be stored.
        file: String,
        /// Where it came first.
        first: String,
        /// Where it came again.
        second: String,
    },
    /// An ad-hoc statement ran past its time limit and was interrupted.
    #[error("the statement ran longer than {} s and was stopped (raise --timeout if it is meant to): {statement}", timeout.as_secs_f64())]
    Timeout {
        /// The statement.
        statement: String,
        /// The limit.
        timeout: std::time::Duration,
    },
}

impl CatalogError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        CatalogError::Io {
            path: path.into(),
            source,
        }
    }
}
