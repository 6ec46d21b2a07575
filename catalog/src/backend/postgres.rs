//! The PostgreSQL side of [`Db`](super::Db), through the `postgres` client crate.
//!
//! fowm's tables live in their own schema, `fowm`, so a lab database may hold other things
//! beside the catalog. Write transactions take one transaction-scoped advisory lock first: writers
//! queue behind each other exactly as SQLite's `IMMEDIATE` transactions make them, so every
//! check-then-write the catalog does (is this id or file taken?) stays correct with any number of
//! stations pushing at once, while readers never wait.

use std::cell::RefCell;
use std::collections::HashMap;
use std::error::Error as StdError;
use std::time::Duration;

use bytes::BytesMut;
use postgres::types::{FromSql, IsNull, ToSql, Type};
use postgres::{Client, SimpleQueryMessage, Statement};

use super::credentials;
use super::location::{PgTarget, SslMode};
use super::{Row, Value};
use crate::{CatalogError, Result};

/// The schema holding fowm's tables.
pub const SCHEMA: &str = "fowm";

/// The advisory lock every write transaction holds ("FOWM" in ASCII).
const WRITE_LOCK: i64 = 0x464F_574D;

/// How long connecting may take before a station gives up (and keeps recording locally).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// One connection to a PostgreSQL catalog.
pub struct PgConn {
    client: RefCell<Client>,
    statements: RefCell<HashMap<String, Statement>>,
    target: String,
}

impl std::fmt::Debug for PgConn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PgConn({})", self.target)
    }
}

impl PgConn {
    /// Connects to `target`. With `read_only`, every transaction of the session is read-only.
    pub fn connect(target: &PgTarget, read_only: bool) -> Result<Self> {
        let shown = target.to_string();
        let bad = |why: String| CatalogError::Connection(format!("{shown}: {why}"));
        let mut cfg: postgres::Config = target
            .driver_url
            .parse()
            .map_err(|e: postgres::Error| bad(format!("not a valid PostgreSQL URL ({e})")))?;
        let service = match &target.service {
            Some(name) => credentials::service(name)?,
            None => credentials::Service::new(),
        };
        let setting = |key: &str, env: &str| -> Option<String> {
            service
                .get(key)
                .cloned()
                .or_else(|| std::env::var(env).ok().filter(|v| !v.is_empty()))
        };
        if cfg.get_hosts().is_empty() {
            match setting("host", "PGHOST") {
                Some(h) => {
                    for h in h.split(',') {
                        cfg.host(h);
                    }
                }
                None if std::path::Path::new("/var/run/postgresql").is_dir() => {
                    cfg.host("/var/run/postgresql");
                }
                None => {
                    cfg.host("localhost");
                }
            }
        }
        if cfg.get_ports().is_empty() {
            if let Some(p) = setting("port", "PGPORT") {
                let port = p
                    .parse::<u16>()
                    .map_err(|_| bad(format!("port {p:?} is not a port number")))?;
                cfg.port(port);
            }
        }
        if cfg.get_user().is_none() {
            match setting("user", "PGUSER").or_else(credentials::default_user) {
                Some(u) => {
                    cfg.user(&u);
                }
                None => return Err(bad("no user name: give one in the URL or PGUSER".into())),
            }
        }
        if cfg.get_dbname().is_none() {
            if let Some(d) = setting("dbname", "PGDATABASE") {
                cfg.dbname(&d);
            }
        }
        if cfg.get_connect_timeout().is_none() {
            cfg.connect_timeout(CONNECT_TIMEOUT);
        }
        cfg.application_name("fowm");
        let user = cfg.get_user().unwrap_or_default().to_string();
        let db = cfg.get_dbname().unwrap_or(&user).to_string();
        let port = cfg.get_ports().first().copied().unwrap_or(5432);
        let host = match cfg.get_hosts().first() {
            Some(postgres::config::Host::Tcp(h)) => h.clone(),
            // libpq matches socket connections against "localhost" in the password file.
            _ => "localhost".to_string(),
        };
        if cfg.get_password().is_none() {
            let from_env = std::env::var("PGPASSWORD").ok().filter(|p| !p.is_empty());
            let file = target.passfile.clone().or_else(credentials::password_file);
            let from_file = match (&from_env, file) {
                (None, Some(f)) => credentials::password_from_file(&f, &host, port, &db, &user)?,
                _ => None,
            };
            if let Some(p) = from_env
                .or(from_file)
                .or_else(|| service.get("password").cloned())
            {
                cfg.password(p);
            }
        }
        let mode = match target.ssl_mode {
            Some(m) => m,
            None => match setting("sslmode", "PGSSLMODE") {
                Some(m) => SslMode::parse(&m)?,
                None => SslMode::Prefer,
            },
        };
        let root_cert = target
            .root_cert
            .clone()
            .or_else(|| setting("sslrootcert", "PGSSLROOTCERT").map(std::path::PathBuf::from));
        let client = if mode == SslMode::Disable {
            cfg.ssl_mode(postgres::config::SslMode::Disable);
            cfg.connect(postgres::NoTls)
        } else {
            let mut tls = native_tls::TlsConnector::builder();
            match mode {
                SslMode::Prefer | SslMode::Require => {
                    tls.danger_accept_invalid_certs(true)
                        .danger_accept_invalid_hostnames(true);
                }
                SslMode::VerifyCa => {
                    tls.danger_accept_invalid_hostnames(true);
                }
                SslMode::VerifyFull | SslMode::Disable => {}
            }
            if let Some(ca) = &root_cert {
                let pem = std::fs::read(ca).map_err(|e| CatalogError::io(ca, e))?;
                let cert = native_tls::Certificate::from_pem(&pem).map_err(|e| {
                    bad(format!(
                        "sslrootcert {} is not a PEM certificate: {e}",
                        ca.display()
                    ))
                })?;
                tls.add_root_certificate(cert);
            }
            let tls = tls
                .build()
                .map_err(|e| bad(format!("cannot set up TLS: {e}")))?;
            cfg.ssl_mode(if mode == SslMode::Prefer {
                postgres::config::SslMode::Prefer
            } else {
                postgres::config::SslMode::Require
            });
            cfg.connect(postgres_native_tls::MakeTlsConnector::new(tls))
        }
        .map_err(|e| {
            CatalogError::Connection(format!("cannot connect to {shown}: {}", describe(&e)))
        })?;
        let conn = PgConn {
            client: RefCell::new(client),
            statements: RefCell::new(HashMap::new()),
            target: shown,
        };
        let mut setup = format!("SET search_path TO {SCHEMA}; SET client_min_messages TO warning;");
        if read_only {
            setup.push_str(" SET default_transaction_read_only TO on;");
        }
        conn.batch(&setup)?;
        Ok(conn)
    }

    /// The catalog this connection reaches, for messages (no password).
    pub fn target(&self) -> &str {
        &self.target
    }

    fn fail(&self, e: postgres::Error) -> CatalogError {
        if e.is_closed() || e.as_db_error().is_none() && e.code().is_none() && is_io(&e) {
            return CatalogError::Connection(format!(
                "lost the connection to {}: {}",
                self.target,
                describe(&e)
            ));
        }
        CatalogError::Postgres {
            target: self.target.clone(),
            code: e.code().map(|c| c.code().to_string()),
            message: describe(&e),
        }
    }

    fn statement(&self, sql: &str) -> Result<Statement> {
        if let Some(s) = self.statements.borrow().get(sql) {
            return Ok(s.clone());
        }
        let translated = placeholders(sql);
        let stmt = self
            .client
            .borrow_mut()
            .prepare(&translated)
            .map_err(|e| self.fail(e))?;
        self.statements
            .borrow_mut()
            .insert(sql.to_string(), stmt.clone());
        Ok(stmt)
    }

    /// Every row of `sql` (written with `?`/`?N` placeholders).
    pub fn rows(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        let stmt = self.statement(sql)?;
        let refs: Vec<&(dyn ToSql + Sync)> = params.iter().map(|p| p as _).collect();
        let rows = self
            .client
            .borrow_mut()
            .query(&stmt, &refs)
            .map_err(|e| self.fail(e))?;
        self.convert(&rows)
    }

    /// Every row of `sql`, from a statement prepared for this run only, so the server plans it
    /// for these values (see [`Db::rows_for_values`](super::Db::rows_for_values)). Statements
    /// kept prepared ([`PgConn::rows`]) suit fixed lookups by key, whose plan never changes.
    pub fn rows_for_values(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>> {
        let translated = placeholders(sql);
        let refs: Vec<&(dyn ToSql + Sync)> = params.iter().map(|p| p as _).collect();
        let rows = self
            .client
            .borrow_mut()
            .query(translated.as_str(), &refs)
            .map_err(|e| self.fail(e))?;
        self.convert(&rows)
    }

    fn convert(&self, rows: &[postgres::Row]) -> Result<Vec<Row>> {
        rows.iter()
            .map(|r| {
                (0..r.len())
                    .map(|i| r.try_get::<_, Value>(i).map_err(|e| self.fail(e)))
                    .collect::<Result<Vec<_>>>()
                    .map(Row)
            })
            .collect()
    }

    /// Runs `sql` for its effect.
    pub fn execute(&self, sql: &str, params: &[Value]) -> Result<u64> {
        let stmt = self.statement(sql)?;
        let refs: Vec<&(dyn ToSql + Sync)> = params.iter().map(|p| p as _).collect();
        self.client
            .borrow_mut()
            .execute(&stmt, &refs)
            .map_err(|e| self.fail(e))
    }

    /// Appends `rows` to `table` with one binary `COPY`, each row's values in the order of
    /// `columns` (a comma-separated list) and converted to the columns' own types, as parameters
    /// are. Bulk ingest takes this path: the server parses no statement per row. Rows are made
    /// as they are sent, so the client builds the next ones while the server stores the last.
    pub fn copy_in(
        &self,
        table: &str,
        columns: &str,
        rows: impl Iterator<Item = Vec<Value>>,
    ) -> Result<u64> {
        let types: Vec<Type> = self
            .statement(&format!("SELECT {columns} FROM {table} LIMIT 0"))?
            .columns()
            .iter()
            .map(|c| c.type_().clone())
            .collect();
        let mut client = self.client.borrow_mut();
        let sink = client
            .copy_in(&format!("COPY {table} ({columns}) FROM STDIN BINARY"))
            .map_err(|e| self.fail(e))?;
        let mut writer = postgres::binary_copy::BinaryCopyInWriter::new(sink, &types);
        for row in rows {
            assert_eq!(row.len(), types.len(), "one value per column of {columns}");
            let refs: Vec<&(dyn ToSql + Sync)> = row.iter().map(|v| v as _).collect();
            writer.write(&refs).map_err(|e| self.fail(e))?;
        }
        writer.finish().map_err(|e| self.fail(e))
    }

    /// Runs several statements without parameters (schema steps, session settings).
    pub fn batch(&self, sql: &str) -> Result<()> {
        self.client
            .borrow_mut()
            .batch_execute(sql)
            .map_err(|e| self.fail(e))
    }

    /// Opens a write transaction: other writers queue behind it until it ends.
    pub fn begin_write(&self) -> Result<()> {
        self.batch("BEGIN")?;
        if let Err(e) = self.execute(
            "SELECT pg_advisory_xact_lock(?1)",
            &[Value::Integer(WRITE_LOCK)],
        ) {
            let _ = self.batch("ROLLBACK");
            return Err(e);
        }
        Ok(())
    }

    /// Commits the open transaction.
    pub fn commit(&self) -> Result<()> {
        self.batch("COMMIT")
    }

    /// Abandons the open transaction (nothing it did remains).
    pub fn rollback(&self) {
        let _ = self.batch("ROLLBACK");
    }

    /// One ad-hoc statement in a read-only transaction, stopped after `timeout`: column names
    /// and rows. Several statements in one string are refused; a statement that would write fails
    /// as read-only.
    pub fn read_only_statement(
        &self,
        statement: &str,
        timeout: Duration,
    ) -> Result<(Vec<String>, Vec<Row>)> {
        self.batch(&format!(
            "BEGIN READ ONLY; SET LOCAL statement_timeout = {}",
            timeout.as_millis().max(1)
        ))?;
        let out = self.read_only_inner(statement, timeout);
        self.rollback();
        out
    }

    fn read_only_inner(
        &self,
        statement: &str,
        timeout: Duration,
    ) -> Result<(Vec<String>, Vec<Row>)> {
        let mapped = |e: postgres::Error| match e.code().map(|c| c.code()) {
            Some("57014") => CatalogError::Timeout {
                statement: statement.to_string(),
                timeout,
            },
            Some("25006") | Some("42501") => CatalogError::ReadOnly(statement.to_string()),
            _ => self.fail(e),
        };
        // Preparing checks it is one statement and tells the column types.
        let stmt = self
            .client
            .borrow_mut()
            .prepare(statement)
            .map_err(mapped)?;
        let types: Vec<Type> = stmt.columns().iter().map(|c| c.type_().clone()).collect();
        let columns: Vec<String> = stmt
            .columns()
            .iter()
            .map(|c| c.name().to_string())
            .collect();
        let messages = self
            .client
            .borrow_mut()
            .simple_query(statement)
            .map_err(mapped)?;
        let mut rows = Vec::new();
        for m in messages {
            if let SimpleQueryMessage::Row(r) = m {
                let cells = (0..r.len())
                    .map(|i| text_cell(r.get(i), types.get(i)))
                    .collect();
                rows.push(Row(cells));
            }
        }
        Ok((columns, rows))
    }
}

fn is_io(e: &postgres::Error) -> bool {
    e.source()
        .is_some_and(|s| s.downcast_ref::<std::io::Error>().is_some())
}

/// The error with the server's message, detail and hint (the crate's own Display says only
/// "db error").
fn describe(e: &postgres::Error) -> String {
    match e.as_db_error() {
        Some(db) => {
            let mut s = db.message().to_string();
            if let Some(d) = db.detail() {
                s.push_str(&format!(" ({d})"));
            }
            if let Some(h) = db.hint() {
                s.push_str(&format!("; hint: {h}"));
            }
            s
        }
        None => match e.source() {
            Some(src) => format!("{e}: {src}"),
            None => e.to_string(),
        },
    }
}

/// A text-protocol cell as the column's type reads.
fn text_cell(text: Option<&str>, ty: Option<&Type>) -> Value {
    let Some(t) = text else {
        return Value::Null;
    };
    match ty {
        Some(&Type::INT2) | Some(&Type::INT4) | Some(&Type::INT8) | Some(&Type::OID) => t
            .parse()
            .map_or_else(|_| Value::Text(t.into()), Value::Integer),
        Some(&Type::FLOAT4) | Some(&Type::FLOAT8) | Some(&Type::NUMERIC) => t
            .parse()
            .map_or_else(|_| Value::Text(t.into()), Value::Real),
        Some(&Type::BOOL) => Value::Bool(t == "t"),
        _ => Value::Text(t.to_string()),
    }
}

/// `?N` becomes `$N` and each bare `?` the next `$N`, outside quoted text and names.
pub(crate) fn placeholders(sql: &str) -> String {
    let mut out = String::with_capacity(sql.len() + 8);
    let mut next = 0;
    let mut quote: Option<char> = None;
    let mut chars = sql.chars().peekable();
    while let Some(c) = chars.next() {
        match quote {
            Some(q) => {
                if c == q {
                    quote = None;
                }
                out.push(c);
            }
            None if c == '\'' || c == '"' => {
                quote = Some(c);
                out.push(c);
            }
            None if c == '?' => {
                out.push('$');
                if chars.peek().is_some_and(char::is_ascii_digit) {
                    while let Some(d) = chars.peek().copied().filter(char::is_ascii_digit) {
                        out.push(d);
                        chars.next();
                    }
                } else {
                    next += 1;
                    out.push_str(&next.to_string());
                }
            }
            None => out.push(c),
        }
    }
    out
}

type BoxError = Box<dyn StdError + Sync + Send>;

impl ToSql for Value {
    fn to_sql(&self, ty: &Type, out: &mut BytesMut) -> std::result::Result<IsNull, BoxError> {
        match (self, ty) {
            (Value::Null, _) => Ok(IsNull::Yes),
            (Value::Integer(i), &Type::INT8) => i.to_sql(ty, out),
            (Value::Integer(i), &Type::INT4) => i32::try_from(*i)?.to_sql(ty, out),
            (Value::Integer(i), &Type::INT2) => i16::try_from(*i)?.to_sql(ty, out),
            (Value::Integer(i), &Type::FLOAT8) => (*i as f64).to_sql(ty, out),
            (Value::Integer(i), &Type::BOOL) => (*i != 0).to_sql(ty, out),
            (Value::Real(x), &Type::FLOAT8) => x.to_sql(ty, out),
            (Value::Real(x), &Type::FLOAT4) => (*x as f32).to_sql(ty, out),
            (Value::Bool(b), &Type::BOOL) => b.to_sql(ty, out),
            (Value::Bool(b), &Type::INT2 | &Type::INT4 | &Type::INT8) => {
                Value::Integer(i64::from(*b)).to_sql(ty, out)
            }
            (Value::Text(t), _) if <&str as ToSql>::accepts(ty) => t.as_str().to_sql(ty, out),
            (Value::Blob(b), &Type::BYTEA) => b.as_slice().to_sql(ty, out),
            (v, ty) => Err(format!("cannot bind {v:?} to a parameter of type {ty}").into()),
        }
    }

    fn accepts(_: &Type) -> bool {
        true
    }

    postgres::types::to_sql_checked!();
}

impl<'a> FromSql<'a> for Value {
    fn from_sql(ty: &Type, raw: &'a [u8]) -> std::result::Result<Self, BoxError> {
        Ok(match *ty {
            Type::BOOL => Value::Bool(bool::from_sql(ty, raw)?),
            Type::INT2 => Value::Integer(i16::from_sql(ty, raw)?.into()),
            Type::INT4 => Value::Integer(i32::from_sql(ty, raw)?.into()),
            Type::INT8 => Value::Integer(i64::from_sql(ty, raw)?),
            Type::FLOAT4 => Value::Real(f32::from_sql(ty, raw)?.into()),
            Type::FLOAT8 => Value::Real(f64::from_sql(ty, raw)?),
            Type::BYTEA => Value::Blob(raw.to_vec()),
            _ if <String as FromSql>::accepts(ty) => Value::Text(String::from_sql(ty, raw)?),
            _ => return Err(format!("fowm does not read columns of type {ty}").into()),
        })
    }

    fn from_sql_null(_: &Type) -> std::result::Result<Self, BoxError> {
        Ok(Value::Null)
    }

    fn accepts(_: &Type) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::placeholders;

    #[test]
    fn placeholders_are_renumbered_outside_quotes() {
        assert_eq!(
            placeholders("SELECT 1 WHERE a = ?1 AND b IN (?2, ?2) AND c LIKE ?3 || '?'"),
            "SELECT 1 WHERE a = $1 AND b IN ($2, $2) AND c LIKE $3 || '?'"
        );
        assert_eq!(
            placeholders("a IN (?, ?) AND \"odd?\" = ?"),
            "a IN ($1, $2) AND \"odd?\" = $3"
        );
        assert_eq!(placeholders("?12"), "$12");
    }
}
