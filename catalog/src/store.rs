//! Opening, creating and upgrading the catalog database, on SQLite or PostgreSQL.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rusqlite::{Connection, OpenFlags};

use crate::backend::postgres::{PgConn, SCHEMA};
use crate::backend::{Conn, Db, Location, PgTarget, Tx};
use crate::home::normalize;
use crate::migration::{self, APPLICATION_ID, CURRENT_VERSION};
use crate::{CatalogError, Home, Result};

/// How long a writer waits for another process's transaction before giving up. Recorders,
/// learners and people share one catalog; none of their transactions is long.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(30);

/// An open catalog. Every write goes through one transaction that other writers queue behind
/// (SQLite `IMMEDIATE`; on PostgreSQL an advisory lock), so concurrent processes queue rather
/// than fail, and a crash never leaves half a change.
pub struct Catalog {
    conn: Conn,
    location: Location,
    episodes_dir: PathBuf,
}

impl Catalog {
    /// Creates the catalog (and the home and episodes folders) if missing, or opens and upgrades
    /// the existing one. Running it twice is harmless. On PostgreSQL it creates schema `fowm`
    /// and its tables in the database the URL names (which must exist).
    pub fn create(home: &Home) -> Result<Self> {
        let episodes = home.episodes_dir();
        match home.catalog() {
            Location::Sqlite(path) => {
                if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
                    std::fs::create_dir_all(parent).map_err(|e| CatalogError::io(parent, e))?;
                }
                std::fs::create_dir_all(&episodes)
                    .map_err(|e| explain_read_only(home, CatalogError::io(&episodes, e)))?;
                Self::open_sqlite(home, path, true).map_err(|e| explain_read_only(home, e))
            }
            Location::Postgres(t) => {
                std::fs::create_dir_all(&episodes).map_err(|e| CatalogError::io(&episodes, e))?;
                Self::open_postgres(home, t, true)
            }
        }
    }

    /// Opens an existing catalog, upgrading an older schema in one transaction. A missing file
    /// (or a database without fowm's schema), a file that is not a fowm catalog, and a catalog
    /// newer than this build are errors.
    pub fn open(home: &Home) -> Result<Self> {
        match home.catalog() {
            Location::Sqlite(path) => {
                if !path.exists() {
                    return Err(CatalogError::NotFound(path.to_path_buf()));
                }
                Self::open_sqlite(home, path, false).map_err(|e| explain_read_only(home, e))
            }
            Location::Postgres(t) => Self::open_postgres(home, t, false),
        }
    }

    /// A SQLite connection that cannot change anything (read-only mode plus `query_only`), for
    /// ad-hoc SQL from people and scripts.
    pub fn open_read_only_sqlite(path: &Path) -> Result<Connection> {
        if !path.exists() {
            return Err(CatalogError::NotFound(path.to_path_buf()));
        }
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        conn.pragma_update(None, "query_only", true)?;
        check_identity(&conn, path, false)?;
        tune(&conn)?;
        Ok(conn)
    }

    /// A PostgreSQL connection whose every transaction is read-only, checked to reach a fowm
    /// catalog this build understands.
    pub fn open_read_only_postgres(target: &PgTarget) -> Result<PgConn> {
        let conn = PgConn::connect(target, true)?;
        check_pg_identity(&conn, false)?;
        Ok(conn)
    }

    fn open_sqlite(home: &Home, path: &Path, create: bool) -> Result<Self> {
        let conn = Connection::open(path)?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        // A file that is not SQLite at all fails on the first read: name it.
        let found = check_identity(&conn, path, create)?;
        conn.pragma_update(None, "foreign_keys", true)?;
        if found == 0 {
            // Larger pages make shallower trees: bulk ingest and range queries touch fewer pages.
            // Only possible before the first table exists.
            conn.pragma_update(None, "page_size", 16_384)?;
        }
        if found < CURRENT_VERSION {
            // WAL must be chosen outside a transaction; it persists in the file.
            conn.pragma_update_and_check(None, "journal_mode", "wal", |_| Ok(()))?;
        }
        // WAL with NORMAL sync: a crash or power cut never corrupts the catalog, though the last
        // commits before a power cut may roll back (the episode files, being the truth, remain).
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        tune(&conn)?;
        let mut cat = Catalog {
            conn: Conn::Sqlite(conn),
            location: home.catalog().clone(),
            episodes_dir: normalize(&home.episodes_dir()),
        };
        if found < CURRENT_VERSION {
            cat.upgrade(false)?;
        }
        Ok(cat)
    }

    fn open_postgres(home: &Home, target: &PgTarget, create: bool) -> Result<Self> {
        let conn = PgConn::connect(target, false)?;
        let found = check_pg_identity(&conn, create)?;
        let mut cat = Catalog {
            conn: Conn::Postgres(Box::new(conn)),
            location: home.catalog().clone(),
            episodes_dir: normalize(&home.episodes_dir()),
        };
        if found.is_none_or(|v| v < CURRENT_VERSION) {
            cat.upgrade(create)?;
        }
        Ok(cat)
    }

    fn upgrade(&mut self, create: bool) -> Result<()> {
        let shown = PathBuf::from(self.location.to_string());
        self.conn.write(|tx| {
            // Another process may have created or upgraded it while we waited for the lock.
            let from = match tx {
                Tx::Sqlite(_) => migration::version(tx)?,
                Tx::Postgres(c) => {
                    if create {
                        tx.batch(&format!("CREATE SCHEMA IF NOT EXISTS {SCHEMA}"))?;
                    }
                    check_pg_identity(c, create)?.unwrap_or(0)
                }
            };
            if from > CURRENT_VERSION {
                return Err(CatalogError::TooNew {
                    path: shown.clone(),
                    found: from,
                    supported: CURRENT_VERSION,
                });
            }
            if from < CURRENT_VERSION {
                migration::apply(tx, from, CURRENT_VERSION).map_err(|(to, source)| {
                    CatalogError::Migration {
                        path: shown.clone(),
                        from,
                        to,
                        source: Box::new(source),
                    }
                })?;
            }
            Ok(())
        })
    }

    /// Where the catalog lives.
    pub fn location(&self) -> &Location {
        &self.location
    }

    /// The database file, when the catalog is on SQLite.
    pub fn path(&self) -> Option<&Path> {
        self.location.sqlite_path()
    }

    /// The folder relative episode paths are read against.
    pub fn episodes_dir(&self) -> &Path {
        &self.episodes_dir
    }

    /// The schema version of the open catalog (always [`CURRENT_VERSION`] after opening).
    pub fn schema_version(&self) -> Result<u32> {
        migration::version(&self.conn)
    }

    /// The connection, for reads.
    pub(crate) fn conn(&self) -> &Conn {
        &self.conn
    }

    /// Runs `f` in a write transaction and commits it if `f` succeeds.
    pub(crate) fn write<T>(&mut self, f: impl FnOnce(&Tx<'_>) -> Result<T>) -> Result<T> {
        self.conn.write(f)
    }

    /// How a file path is stored: relative to the episodes folder when inside it (so the home can
    /// move), else absolute.
    pub fn stored_path(&self, file: &Path) -> String {
        let abs = if file.is_absolute() {
            normalize(file)
        } else {
            normalize(&self.episodes_dir.join(file))
        };
        match abs.strip_prefix(&self.episodes_dir) {
            Ok(rel) => rel.to_string_lossy().into_owned(),
            Err(_) => abs.to_string_lossy().into_owned(),
        }
    }

    /// Whether `file` lies inside the episodes folder on disk (symlinks and `..` resolved). Only
    /// such files are ever moved or rewritten (recovery, rebuild); others are external.
    pub fn within_episodes(&self, file: &Path) -> bool {
        crate::home::is_within(&self.episodes_dir, file)
    }

    /// The file a stored path names.
    pub fn resolve_path(&self, stored: &str) -> PathBuf {
        let p = Path::new(stored);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.episodes_dir.join(p)
        }
    }
}

/// `e`, or, when it came from a catalog folder that cannot be written (SQLite says only "unable to
/// open database file" or "attempt to write a readonly database"), an error that says so.
fn explain_read_only(home: &Home, e: CatalogError) -> CatalogError {
    let suspicious = match &e {
        CatalogError::Sqlite(rusqlite::Error::SqliteFailure(f, _)) => matches!(
            f.code,
            rusqlite::ErrorCode::CannotOpen | rusqlite::ErrorCode::ReadOnly
        ),
        CatalogError::Io { source, .. } => matches!(
            source.kind(),
            std::io::ErrorKind::ReadOnlyFilesystem | std::io::ErrorKind::PermissionDenied
        ),
        _ => false,
    };
    if !suspicious {
        return e;
    }
    let Some(path) = home.catalog_path().map(Path::to_path_buf) else {
        return e;
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    // Try what SQLite has to do: create a file beside the catalog (and open the catalog itself
    // for writing). Permission bits alone would not tell root about a read-only mount.
    let probe = dir.join(format!(".fowm-write-probe-{}", std::process::id()));
    let beside = std::fs::File::options()
        .write(true)
        .create_new(true)
        .open(&probe);
    let why = match beside {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            match std::fs::File::options().write(true).open(&path) {
                Err(w) if w.kind() != std::io::ErrorKind::NotFound => w.to_string(),
                _ => return e,
            }
        }
        Err(w) => w.to_string(),
    };
    CatalogError::ReadOnlyHome { path, why }
}

/// Checks that the PostgreSQL database holds a fowm catalog this build understands and returns
/// its schema version; `None` when there is none yet and `allow_empty` (creating).
fn check_pg_identity(conn: &PgConn, allow_empty: bool) -> Result<Option<u32>> {
    let marked: i64 = conn
        .rows(
            "SELECT count(*) FROM information_schema.tables WHERE table_schema = ?1 \
             AND table_name = 'fowm_catalog'",
            crate::params![SCHEMA],
        )?
        .first()
        .map_or(Ok(0), |r| r.get(0))?;
    if marked == 0 {
        if allow_empty {
            return Ok(None);
        }
        return Err(CatalogError::NoPgCatalog(conn.target().to_string()));
    }
    let row = conn
        .rows("SELECT application_id, version FROM fowm_catalog", &[])?
        .into_iter()
        .next();
    let Some(row) = row else {
        return Err(CatalogError::NoPgCatalog(conn.target().to_string()));
    };
    let (app, version): (i64, u32) = (row.get(0)?, row.get(1)?);
    if app != i64::from(APPLICATION_ID) {
        return Err(CatalogError::NoPgCatalog(conn.target().to_string()));
    }
    if version > CURRENT_VERSION {
        return Err(CatalogError::TooNew {
            path: PathBuf::from(conn.target()),
            found: version,
            supported: CURRENT_VERSION,
        });
    }
    Ok(Some(version))
}

/// Checks that `conn` is a fowm catalog (or, when `allow_empty`, an empty database) and returns
/// its schema version.
fn check_identity(conn: &Connection, path: &Path, allow_empty: bool) -> Result<u32> {
    let app: i32 = conn
        .query_row("PRAGMA application_id", [], |r| r.get(0))
        .map_err(|e| match e {
            rusqlite::Error::SqliteFailure(f, _) if f.code == rusqlite::ErrorCode::NotADatabase => {
                CatalogError::NotACatalog(path.to_path_buf(), 0)
            }
            other => other.into(),
        })?;
    let version = migration::version(conn)?;
    if app == APPLICATION_ID {
        if version > CURRENT_VERSION {
            return Err(CatalogError::TooNew {
                path: path.to_path_buf(),
                found: version,
                supported: CURRENT_VERSION,
            });
        }
        return Ok(version);
    }
    let tables: i64 = conn.query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))?;
    if app == 0 && version == 0 && tables == 0 && allow_empty {
        return Ok(0);
    }
    Err(CatalogError::NotACatalog(path.to_path_buf(), app))
}

/// Page cache and memory-mapped reads sized for catalogs of a million episodes: queries that touch
/// thousands of rows then stay in memory instead of going through read() per page.
fn tune(conn: &Connection) -> Result<()> {
    conn.pragma_update(None, "cache_size", -262_144)?; // KiB: 256 MiB
    conn.pragma_update_and_check(None, "mmap_size", 1i64 << 30, |_| Ok(()))?;
    conn.pragma_update(None, "temp_store", "memory")?;
    Ok(())
}
