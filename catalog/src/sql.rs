//! Ad-hoc read-only SQL, for people and scripts that want more than the query language.

use std::sync::mpsc;
use std::time::Duration;

use rusqlite::types::ValueRef;
use serde::Serialize;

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

/// Runs `statement` on a read-only connection. A statement that would write is refused before it
/// runs, and the connection could not write anyway. A statement still running after `timeout`
/// (a runaway recursive CTE, a cross join of everything) is interrupted and is an error.
pub fn run_read_only(home: &Home, statement: &str, timeout: Duration) -> Result<SqlResult> {
    let conn = Catalog::open_read_only(home)?;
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
    let out = collect(&conn, statement);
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

fn collect(conn: &rusqlite::Connection, statement: &str) -> Result<SqlResult> {
    let mut stmt = conn.prepare(statement)?;
    if !stmt.readonly() {
        return Err(CatalogError::ReadOnly(statement.to_string()));
    }
    let columns: Vec<String> = stmt.column_names().iter().map(|s| s.to_string()).collect();
    let n = columns.len();
    let mut rows = stmt.query([])?;
    let mut out = Vec::new();
    while let Some(r) = rows.next()? {
        let mut cells = Vec::with_capacity(n);
        for i in 0..n {
            cells.push(match r.get_ref(i)? {
                ValueRef::Null => serde_json::Value::Null,
                ValueRef::Integer(v) => v.into(),
                ValueRef::Real(v) => v.into(),
                ValueRef::Text(t) => String::from_utf8_lossy(t).into_owned().into(),
                ValueRef::Blob(b) => format!("<{} bytes>", b.len()).into(),
            });
        }
        out.push(cells);
    }
    Ok(SqlResult { columns, rows: out })
}
