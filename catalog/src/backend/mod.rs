//! The two databases a catalog can live in, behind one small interface: statements with
//! positional parameters in, rows of plain values out, and write transactions that other writers
//! queue behind. SQLite is the embedded default (one file in the home); PostgreSQL serves a lab
//! whose stations and training machines share one catalog.
//!
//! Statements are written once, in the SQL both dialects accept, with SQLite-style `?` or `?N`
//! placeholders; the PostgreSQL side renumbers them to `$N`. The few places where the dialects
//! differ ask [`Db::dialect`]. Every value travels as a parameter, never spliced into the text.

mod credentials;
pub mod location;
pub mod postgres;
pub mod sqlite;
mod value;

pub use location::{Location, PgTarget, SslMode};
pub use value::{FromValue, Row, ToValue, Value};

use crate::Result;

/// Which SQL dialect a connection speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    /// SQLite 3 (bundled with the build).
    Sqlite,
    /// PostgreSQL 12 or newer.
    Postgres,
}

/// What every connection and transaction can do: run a statement and return its rows, or run
/// one for its effect.
pub trait Db {
    /// The dialect of the database behind it.
    fn dialect(&self) -> Dialect;

    /// Every row `sql` returns, with `params` bound in order.
    fn rows(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>>;

    /// Every row of `sql`, planned for these very `params`: for statements whose best plan
    /// depends on the values (a query-language filter, a lookup of a list of keys). PostgreSQL
    /// would otherwise settle on one plan for any value after a statement's fifth run: a plan
    /// for `tag=blurry` that also serves `task=pick`, or a lookup planned when a bulk ingest found
    /// the table empty and then scanning it whole for every later batch.
    fn rows_for_values(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        self.rows(sql, params)
    }

    /// Runs `sql` for its effect and returns how many rows it changed.
    fn execute(&self, sql: &str, params: &[Value]) -> Result<u64>;

    /// Runs several statements without parameters (schema steps, settings).
    fn batch(&self, sql: &str) -> Result<()>;

    /// The first row `sql` returns, if any.
    fn row(&self, sql: &str, params: &[Value]) -> Result<Option<Row>> {
        Ok(self.rows(sql, params)?.into_iter().next())
    }

    /// The single value of the first row (`SELECT count(*) ...`); no row is an error.
    fn scalar<T: FromValue>(&self, sql: &str, params: &[Value]) -> Result<T>
    where
        Self: Sized,
    {
        match self.row(sql, params)? {
            Some(r) => r.get(0),
            None => Err(crate::CatalogError::Value(format!(
                "expected one row from {sql:?}, got none"
            ))),
        }
    }

    /// The first column of every row.
    fn column<T: FromValue>(&self, sql: &str, params: &[Value]) -> Result<Vec<T>>
    where
        Self: Sized,
    {
        self.rows(sql, params)?.iter().map(|r| r.get(0)).collect()
    }
}

/// An open connection to either database.
pub enum Conn {
    /// A SQLite file.
    Sqlite(rusqlite::Connection),
    /// A PostgreSQL server (boxed: its client is several times larger).
    Postgres(Box<postgres::PgConn>),
}

impl Conn {
    /// Runs `f` in a write transaction and commits it if `f` succeeds; on any error nothing `f`
    /// did remains. Other writers wait for it (SQLite `IMMEDIATE`, PostgreSQL an advisory lock).
    pub fn write<T>(&mut self, f: impl FnOnce(&Tx<'_>) -> Result<T>) -> Result<T> {
        match self {
            Conn::Sqlite(c) => {
                let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
                let tx = Tx::Sqlite(tx);
                let out = f(&tx)?;
                let Tx::Sqlite(tx) = tx else { unreachable!() };
                tx.commit()?;
                Ok(out)
            }
            Conn::Postgres(c) => {
                c.begin_write()?;
                match f(&Tx::Postgres(c)).and_then(|out| c.commit().map(|_| out)) {
                    Ok(out) => Ok(out),
                    Err(e) => {
                        c.rollback();
                        Err(e)
                    }
                }
            }
        }
    }
}

impl Db for Conn {
    fn dialect(&self) -> Dialect {
        match self {
            Conn::Sqlite(_) => Dialect::Sqlite,
            Conn::Postgres(_) => Dialect::Postgres,
        }
    }

    fn rows(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        match self {
            Conn::Sqlite(c) => Db::rows(c, sql, params),
            Conn::Postgres(c) => c.rows(sql, params),
        }
    }

    fn rows_for_values(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        match self {
            Conn::Sqlite(c) => Db::rows(c, sql, params),
            Conn::Postgres(c) => c.rows_for_values(sql, params),
        }
    }

    fn execute(&self, sql: &str, params: &[Value]) -> Result<u64> {
        match self {
            Conn::Sqlite(c) => Db::execute(c, sql, params),
            Conn::Postgres(c) => c.execute(sql, params),
        }
    }

    fn batch(&self, sql: &str) -> Result<()> {
        match self {
            Conn::Sqlite(c) => Db::batch(c, sql),
            Conn::Postgres(c) => c.batch(sql),
        }
    }
}

/// A write transaction in progress (see [`Conn::write`]).
pub enum Tx<'a> {
    /// On SQLite.
    Sqlite(rusqlite::Transaction<'a>),
    /// On PostgreSQL (the connection, inside `BEGIN`).
    Postgres(&'a postgres::PgConn),
}

impl Db for Tx<'_> {
    fn dialect(&self) -> Dialect {
        match self {
            Tx::Sqlite(_) => Dialect::Sqlite,
            Tx::Postgres(_) => Dialect::Postgres,
        }
    }

    fn rows(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        match self {
            Tx::Sqlite(c) => Db::rows(&**c, sql, params),
            Tx::Postgres(c) => c.rows(sql, params),
        }
    }

    fn rows_for_values(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        match self {
            Tx::Sqlite(c) => Db::rows(&**c, sql, params),
            Tx::Postgres(c) => c.rows_for_values(sql, params),
        }
    }

    fn execute(&self, sql: &str, params: &[Value]) -> Result<u64> {
        match self {
            Tx::Sqlite(c) => Db::execute(&**c, sql, params),
            Tx::Postgres(c) => c.execute(sql, params),
        }
    }

    fn batch(&self, sql: &str) -> Result<()> {
        match self {
            Tx::Sqlite(c) => Db::batch(&**c, sql),
            Tx::Postgres(c) => c.batch(sql),
        }
    }
}

/// Binds a list of expressions as statement parameters: `params![name, count as i64]`.
#[macro_export]
#[doc(hidden)]
macro_rules! params {
    () => { &[][..] as &[$crate::backend::Value] };
    ($($e:expr),+ $(,)?) => {
        &[$($crate::backend::ToValue::to_value(&$e)),+][..]
    };
}
