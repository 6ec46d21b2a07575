//! Ad-hoc read-only SQL, for people and scripts that want more than the query language.

use std::sync::mpsc;
use std::time::Duration;

use serde::Serialize;

use crate::backend::{Location, Row};
use crate::{Catalog, CatalogError, Home, Result};

/// The result of one statement: column names and rows of JSON values (blobs shown by size).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SqlResult {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows, one value per column.
    pub rows: Vec<Vec<serde_json::Value>>,
}

/// How long an ad-hoc statement may run by default (`fowm catalog sql --timeout`).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);

/// Runs `statement` on a read-only connection. On SQLite a statement that would write is refused
/// before it runs, and the connection could not write anyway; on PostgreSQL it runs in a
/// read-only transaction (and a reader's role may not write at all). A statement still running
/// after `timeout` (a runaway recursive query, a cross join of everything) is stopped and is an
/// error.
pub fn run_read_only(home: &Home, statement: &str, timeout: Duration) -> Result<SqlResult> {
    let (columns, rows) = match home.catalog() {
        Location::Sqlite(path) => sqlite_read_only(path, statement, timeout)?,
        Location::Postgres(t) => {
            Catalog::open_read_only_postgres(t)?.read_only_statement(statement, timeout)?
        }
    };
    Ok(SqlResult {
        columns,
        rows: rows
            .into_iter()
            .map(|Row(cells)| cells.iter().map(|c| c.to_json()).collect())
            .collect(),
    })
}

fn sqlite_read_only(
    path: &std::path::Path,
    statement: &str,
    timeout: Duration,
) -> Result<(Vec<String>, Vec<Row>)> {
    let conn = Catalog::open_read_only_sqlite(path)?;
    let interrupt = conn.get_interrupt_handle();
    let (done, finished) = mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        if let Err(mpsc::RecvTimeoutError::Timeout) = finished.recv_timeout(timeout) {
            interrupt.interrupt();
            true
        } else {
            false
        }
    });
    let out = crate::backend::sqlite::read_only_statement(&conn, statement);
    let _ = done.send(());
    let fired = watchdog.join().unwrap_or(false);
    match out {
        Err(CatalogError::Sqlite(rusqlite::Error::SqliteFailure(f, _)))
            if fired && f.code == rusqlite::ErrorCode::OperationInterrupted =>
        {
            Err(CatalogError::Timeout {
                statement: statement.to_string(),
                timeout,
            })
        }
        other => other,
    }
}
