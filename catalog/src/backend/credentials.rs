//! Where a PostgreSQL catalog's connection settings and password come from when the URL leaves
//! them out, in libpq's order: the URL, then the service file entry it names, then the `PG*`
//! environment variables, then the password file. Nothing here ever puts a password into a
//! message.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::{CatalogError, Result};

/// The `key=value` settings of one section of a service file.
pub(crate) type Service = HashMap<String, String>;

/// The service file entry `name`: `PGSERVICEFILE` (or `~/.pg_service.conf`) first, then
/// `PGSYSCONFDIR/pg_service.conf` (or the system's). A name found in neither is an error.
pub(crate) fn service(name: &str) -> Result<Service> {
    let mut files = Vec::new();
    match std::env::var_os("PGSERVICEFILE") {
        Some(f) => files.push(PathBuf::from(f)),
        None => {
            if let Some(h) = std::env::var_os("HOME") {
                files.push(Path::new(&h).join(".pg_service.conf"));
            }
        }
    }
    match std::env::var_os("PGSYSCONFDIR") {
        Some(d) => files.push(Path::new(&d).join("pg_service.conf")),
        None => files.push(PathBuf::from("/etc/postgresql-common/pg_service.conf")),
    }
    for f in &files {
        let text = match std::fs::read_to_string(f) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(CatalogError::io(f, e)),
        };
        if let Some(s) = service_section(&text, name) {
            return Ok(s);
        }
    }
    Err(CatalogError::Connection(format!(
        "service {name:?} is in none of the service files ({})",
        files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )))
}

/// The settings of section `[name]` of a service file's text.
pub(crate) fn service_section(text: &str, name: &str) -> Option<Service> {
    let mut found: Option<Service> = None;
    let mut inside = false;
    for line in text.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if let Some(section) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            if found.is_some() && inside {
                break;
            }
            inside = section.trim() == name;
            if inside {
                found = Some(Service::new());
            }
            continue;
        }
        if inside {
            if let Some((k, v)) = line.split_once('=') {
                found
                    .as_mut()
                    .expect("inside a section")
                    .insert(k.trim().to_string(), v.trim().to_string());
            }
        }
    }
    found
}

/// The password file: `PGPASSFILE`, else `~/.pgpass`.
pub(crate) fn password_file() -> Option<PathBuf> {
    std::env::var_os("PGPASSFILE")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".pgpass")))
}

/// The password the file at `path` gives for this host, port, database and user (`*` matches
/// anything; `\:` and `\\` are a literal colon and backslash). Like libpq, a file that group or
/// others may read is ignored, with a warning.
pub(crate) fn password_from_file(
    path: &Path,
    host: &str,
    port: u16,
    db: &str,
    user: &str,
) -> Result<Option<String>> {
    use std::os::unix::fs::PermissionsExt;
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(CatalogError::io(path, e)),
    };
    if meta.permissions().mode() & 0o077 != 0 {
        log::warn!(
            "ignoring password file {}: group or others can read it (chmod 0600 it)",
            path.display()
        );
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| CatalogError::io(path, e))?;
    let port = port.to_string();
    for line in text.lines() {
        if line.trim_start().starts_with('#') {
            continue;
        }
        let fields = split_pgpass(line);
        if fields.len() != 5 {
            continue;
        }
        let matches = |f: &str, v: &str| f == "*" || f == v;
        if matches(&fields[0], host)
            && matches(&fields[1], &port)
            && matches(&fields[2], db)
            && matches(&fields[3], user)
        {
            return Ok(Some(fields[4].clone()));
        }
    }
    Ok(None)
}

fn split_pgpass(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        match c {
            '\\' => {
                if let Some(n) = chars.next() {
                    fields.last_mut().expect("non-empty").push(n);
                }
            }
            ':' if fields.len() < 5 => fields.push(String::new()),
            c => fields.last_mut().expect("non-empty").push(c),
        }
    }
    fields
}

/// The user name the connection defaults to: `PGUSER`, else the account running fowm.
pub(crate) fn default_user() -> Option<String> {
    if let Some(u) = std::env::var("PGUSER").ok().filter(|u| !u.is_empty()) {
        return Some(u);
    }
    // SAFETY: getpwuid returns a pointer into static storage or null; we copy the name at once.
    unsafe {
        let pw = libc::getpwuid(libc::geteuid());
        if pw.is_null() || (*pw).pw_name.is_null() {
            return std::env::var("USER").ok();
        }
        Some(
            std::ffi::CStr::from_ptr((*pw).pw_name)
                .to_string_lossy()
                .into_owned(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn the_password_file_matches_fields_wildcards_and_escapes() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("pgpass");
        std::fs::write(
            &f,
            "# lab\nother:5432:fowm:ann:wrong\ndb.lab:*:fowm:ann:pa\\:ss\n*:*:*:bob:b\\\\b\n",
        )
        .unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        let p = |h, db, u| password_from_file(&f, h, 5433, db, u).unwrap();
        assert_eq!(p("db.lab", "fowm", "ann").as_deref(), Some("pa:ss"));
        assert_eq!(p("x", "y", "bob").as_deref(), Some("b\\b"));
        assert_eq!(p("db.lab", "other", "ann"), None);
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert_eq!(
            p("db.lab", "fowm", "ann"),
            None,
            "a readable file is ignored"
        );
        assert_eq!(
            password_from_file(&d.path().join("none"), "h", 1, "d", "u").unwrap(),
            None
        );
    }

    #[test]
    fn a_service_section_is_read_up_to_the_next() {
        let text = "[dev]\nhost=localhost\n\n# comment\n[lab]\nhost = db.lab\nport=5433\ndbname=fowm\n[other]\nhost=x\n";
        let s = service_section(text, "lab").unwrap();
        assert_eq!(s["host"], "db.lab");
        assert_eq!(s["port"], "5433");
        assert_eq!(s.len(), 3);
        assert!(service_section(text, "missing").is_none());
    }
}
