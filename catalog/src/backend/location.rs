//! Where a catalog lives: a SQLite file, or a PostgreSQL database named by a URL.
//!
//! A PostgreSQL URL names the server, database and user, never the password: that comes from
//! `PGPASSWORD`, the password file (`PGPASSFILE`, default `~/.pgpass`) or a service file entry
//! (`?service=NAME`), as libpq reads them, so it stays out of shell history, process lists, the
//! catalog and every message fowm prints.

use std::fmt;
use std::path::PathBuf;

use crate::{CatalogError, Result};

/// A catalog's database.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file.
    Sqlite(PathBuf),
    /// A PostgreSQL database.
    Postgres(PgTarget),
}

impl Location {
    /// `postgres://…` or `postgresql://…` names PostgreSQL; anything else is a SQLite file path.
    pub fn parse(text: &str) -> Result<Self> {
        if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            PgTarget::parse(text).map(Location::Postgres)
        } else {
            Ok(Location::Sqlite(PathBuf::from(text)))
        }
    }

    /// The SQLite file, when it is one.
    pub fn sqlite_path(&self) -> Option<&std::path::Path> {
        match self {
            Location::Sqlite(p) => Some(p),
            Location::Postgres(_) => None,
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Sqlite(p) => write!(f, "{}", p.display()),
            Location::Postgres(t) => write!(f, "{t}"),
        }
    }
}

/// How the connection uses TLS, as libpq's `sslmode` means it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SslMode {
    /// Plain connection only.
    Disable,
    /// TLS when the server offers it, without checking its certificate (libpq's default; also
    /// what `allow` gets here).
    Prefer,
    /// TLS or fail, without checking the certificate.
    Require,
    /// TLS with a certificate signed by a trusted authority (`sslrootcert`, else the system's).
    VerifyCa,
    /// As `VerifyCa`, and the certificate must name the host.
    VerifyFull,
}

impl SslMode {
    /// Parses an `sslmode` name, as a URL, a service file or `PGSSLMODE` gives it.
    pub(crate) fn parse(v: &str) -> Result<Self> {
        Ok(match v {
            "disable" => SslMode::Disable,
            "allow" | "prefer" => SslMode::Prefer,
            "require" => SslMode::Require,
            "verify-ca" => SslMode::VerifyCa,
            "verify-full" => SslMode::VerifyFull,
            other => {
                return Err(CatalogError::Connection(format!(
                    "sslmode {other:?} is not one of disable, allow, prefer, require, verify-ca, \
                     verify-full"
                )))
            }
        })
    }

    /// The name libpq gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            SslMode::Disable => "disable",
            SslMode::Prefer => "prefer",
            SslMode::Require => "require",
            SslMode::VerifyCa => "verify-ca",
            SslMode::VerifyFull => "verify-full",
        }
    }
}

/// A PostgreSQL database as a catalog URL names it, without any password.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PgTarget {
    /// The URL as given, less the parameters fowm handles itself (`sslmode`, `sslrootcert`,
    /// `service`, `passfile`); it carries no password.
    pub(crate) driver_url: String,
    /// `sslmode`, when the URL gives one (else the service file's, else `prefer`).
    pub ssl_mode: Option<SslMode>,
    /// `sslrootcert`: the authorities `verify-ca` and `verify-full` trust.
    pub root_cert: Option<PathBuf>,
    /// `service`: the service file entry that supplies what the URL leaves out.
    pub service: Option<String>,
    /// `passfile`: the password file to read instead of `PGPASSFILE` or `~/.pgpass`.
    pub passfile: Option<PathBuf>,
    /// `scheme://user@host:port/db`, for messages.
    shown: String,
}

impl PgTarget {
    /// Parses a `postgres://` URL. One that carries a password is refused without repeating it.
    pub fn parse(url: &str) -> Result<Self> {
        let (base, query) = match url.split_once('?') {
            Some((b, q)) => (b, Some(q)),
            None => (url, None),
        };
        let scheme_end = base.find("://").map_or(0, |i| i + 3);
        let rest = &base[scheme_end..];
        let authority = rest.split('/').next().unwrap_or("");
        let shown_base = match authority.rsplit_once('@') {
            Some((userinfo, host)) => {
                if userinfo.contains(':') {
                    let user = userinfo.split(':').next().unwrap_or("");
                    return Err(CatalogError::Connection(format!(
                        "the catalog URL for user {user:?} at {host:?} carries a password; put the \
                         password in PGPASSWORD, ~/.pgpass or a service file instead, so it never \
                         shows in shell history, process lists or logs"
                    )));
                }
                base.to_string()
            }
            None => base.to_string(),
        };
        let mut kept = Vec::new();
        let mut ssl_mode = None;
        let mut root_cert = None;
        let mut service = None;
        let mut passfile = None;
        for pair in query
            .into_iter()
            .flat_map(|q| q.split('&'))
            .filter(|p| !p.is_empty())
        {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            let v = percent_decode(v);
            match k {
                "password" => {
                    return Err(CatalogError::Connection(
                        "the catalog URL carries a password parameter; put the password in \
                         PGPASSWORD, ~/.pgpass or a service file instead"
                            .into(),
                    ))
                }
                "sslmode" => ssl_mode = Some(SslMode::parse(&v)?),
                "sslrootcert" => root_cert = Some(PathBuf::from(v)),
                "service" => service = Some(v),
                "passfile" => passfile = Some(PathBuf::from(v)),
                _ => kept.push(pair.to_string()),
            }
        }
        let driver_url = if kept.is_empty() {
            base.to_string()
        } else {
            format!("{base}?{}", kept.join("&"))
        };
        Ok(PgTarget {
            driver_url,
            ssl_mode,
            root_cert,
            service,
            passfile,
            shown: shown_base,
        })
    }
}

impl fmt::Display for PgTarget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.shown)?;
        if let Some(s) = &self.service {
            write!(f, " (service {s})")?;
        }
        Ok(())
    }
}

/// `%XX` escapes decoded (values such as socket folders are written `%2Fvar%2Frun%2Fpostgresql`).
pub(crate) fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 3 <= b.len() {
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).ok();
            if let Some(v) = hex.and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_path_is_sqlite_and_a_url_is_postgres() {
        assert_eq!(
            Location::parse("lab/catalog.sqlite").unwrap(),
            Location::Sqlite(PathBuf::from("lab/catalog.sqlite"))
        );
        let Location::Postgres(t) = Location::parse(
            "postgresql://ann@db.lab:5433/fowm?sslmode=verify-full&connect_timeout=5",
        )
        .unwrap() else {
            panic!("not postgres")
        };
        assert_eq!(t.ssl_mode, Some(SslMode::VerifyFull));
        assert_eq!(
            t.driver_url,
            "postgresql://ann@db.lab:5433/fowm?connect_timeout=5"
        );
        assert_eq!(t.to_string(), "postgresql://ann@db.lab:5433/fowm");
    }

    #[test]
    fn a_password_in_the_url_is_refused_without_being_repeated() {
        for url in [
            "postgres://ann:s3cret@db/fowm",
            "postgres://ann@db/fowm?password=s3cret",
        ] {
            let e = Location::parse(url).unwrap_err().to_string();
            assert!(!e.contains("s3cret"), "{e}");
            assert!(e.contains("PGPASSWORD"), "{e}");
        }
    }

    #[test]
    fn service_and_root_cert_are_ours_and_decoded() {
        let t =
            PgTarget::parse("postgres:///fowm?service=lab&sslrootcert=%2Fetc%2Fca.pem&host=%2Ftmp")
                .unwrap();
        assert_eq!(t.service.as_deref(), Some("lab"));
        assert_eq!(t.root_cert, Some(PathBuf::from("/etc/ca.pem")));
        assert_eq!(t.driver_url, "postgres:///fowm?host=%2Ftmp");
        assert_eq!(percent_decode("a%2Fb%zz%4"), "a/b%zz%4");
        let e = PgTarget::parse("postgres://db/x?sslmode=maybe")
            .unwrap_err()
            .to_string();
        assert!(e.contains("verify-full"), "{e}");
    }
}
