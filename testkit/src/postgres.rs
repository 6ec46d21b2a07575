//! A throw-away PostgreSQL server for the tests that run the catalog on PostgreSQL: Debian's
//! `postgresql` binaries, a cluster made with `initdb` in a temporary folder, listening on a unix
//! socket in that folder only. One server per test process, started on first use; a fresh
//! database per test. The server is a child that gets SIGTERM when the test process ends (the
//! kernel's parent-death signal), and a later start removes clusters whose test process is gone.
//!
//! Run as root (containers, CI), the server runs as the `postgres` account (or `nobody`), as
//! PostgreSQL refuses to run as root. [`tls_server`] is a second one that also takes TLS over
//! loopback TCP, for the `sslmode` tests.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The superuser the test cluster is made with.
pub const SUPERUSER: &str = "fowm_admin";

/// Roles in this group must log in with a password; every other role is trusted on the socket.
pub const PASSWORD_GROUP: &str = "fowm_pw";

/// The port number in the socket's name (the plain server opens no TCP port).
pub const PORT: u16 = 5432;

/// A running test server.
#[derive(Debug)]
pub struct PgServer {
    /// The cluster's folder; the socket lives in it too.
    pub dir: PathBuf,
    bin: PathBuf,
    port: u16,
}

static SERVER: OnceLock<PgServer> = OnceLock::new();
static TLS_SERVER: OnceLock<PgServer> = OnceLock::new();
static NEXT_DB: AtomicUsize = AtomicUsize::new(0);

/// The test process's server, started on first use. Panics with what to install when the
/// PostgreSQL binaries are missing (`scripts/setup` installs them).
pub fn server() -> &'static PgServer {
    SERVER.get_or_init(|| PgServer::start(false).unwrap_or_else(|e| panic!("{e}")))
}

/// A second server of the test process that also listens on a loopback TCP port and takes TLS
/// connections only there, with a self-signed certificate for `localhost` (made with the
/// `openssl` command): what the `sslmode` tests connect to.
pub fn tls_server() -> &'static PgServer {
    TLS_SERVER.get_or_init(|| PgServer::start(true).unwrap_or_else(|e| panic!("{e}")))
}

fn bin_dir() -> Result<PathBuf, String> {
    if let Ok(d) = std::env::var("FOWM_PG_BIN") {
        return Ok(PathBuf::from(d));
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path().join("bin"))
        .filter(|b| b.join("initdb").is_file())
        .collect();
    found.sort_by_key(|b| {
        b.parent()
            .and_then(|v| v.file_name())
            .and_then(|v| v.to_str())
            .and_then(|v| v.parse::<u32>().ok())
            .unwrap_or(0)
    });
    found.pop().ok_or_else(|| {
        "PostgreSQL's server binaries are not installed (no /usr/lib/postgresql/*/bin/initdb): \
         run scripts/setup, or apt-get install postgresql, or set FOWM_PG_BIN"
            .to_string()
    })
}

/// (uid, gid) to run the server as: ourselves, or when we are root the `postgres` account
/// (else `nobody`).
fn account() -> Option<(u32, u32)> {
    // SAFETY: plain libc calls; getpwnam's result is read at once.
    unsafe {
        if libc::geteuid() != 0 {
            return None;
        }
        for name in [c"postgres", c"nobody"] {
            let pw = libc::getpwnam(name.as_ptr());
            if !pw.is_null() {
                return Some(((*pw).pw_uid, (*pw).pw_gid));
            }
        }
    }
    Some((65534, 65534))
}

fn as_account(cmd: &mut Command, who: Option<(u32, u32)>, die_with_parent: bool) {
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if let Some((uid, gid)) = who {
                if libc::setgroups(0, std::ptr::null()) != 0
                    || libc::setgid(gid) != 0
                    || libc::setuid(uid) != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
            }
            // After setuid: changing credentials clears the parent-death signal.
            if die_with_parent && libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

fn remove_stale(tmp: &Path) {
    for e in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name
            .strip_prefix("fowm-pg-")
            .and_then(|p| p.split('-').next())
            .and_then(|p| p.parse::<i32>().ok())
        else {
            continue;
        };
        // SAFETY: kill with signal 0 only asks whether the process exists.
        let alive = unsafe { libc::kill(pid, 0) == 0 };
        if !alive {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

impl PgServer {
    fn start(tls: bool) -> Result<Self, String> {
        let bin = bin_dir()?;
        let tmp = std::env::temp_dir();
        remove_stale(&tmp);
        let dir = tmp.join(format!(
            "fowm-pg-{}{}",
            std::process::id(),
            if tls { "-tls" } else { "" }
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let who = account();
        if let Some((uid, gid)) = who {
            std::os::unix::fs::chown(&dir, Some(uid), Some(gid))
                .map_err(|e| format!("chown {}: {e}", dir.display()))?;
        }
        let data = dir.join("data");
        let mut initdb = Command::new(bin.join("initdb"));
        initdb
            .arg("-D")
            .arg(&data)
            .args([
                "-U",
                SUPERUSER,
                "--auth-local=trust",
                "--auth-host=scram-sha-256",
            ])
            .args(["--encoding=UTF8", "--locale=C.UTF-8", "--no-sync"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        as_account(&mut initdb, who, false);
        let out = initdb
            .output()
            .map_err(|e| format!("running {}: {e}", bin.join("initdb").display()))?;
        if !out.status.success() {
            return Err(format!(
                "initdb failed: {}",
                String::from_utf8_lossy(&out.stderr)
            ));
        }
        // Password logins for members of PASSWORD_GROUP (the credential tests), trust for the
        // rest.
        // Over TCP (the TLS server only), TLS or nothing.
        std::fs::write(
            data.join("pg_hba.conf"),
            format!(
                "local all +{PASSWORD_GROUP} scram-sha-256\nlocal all all trust\n\
                 hostssl all all 127.0.0.1/32 trust\nhostnossl all all 127.0.0.1/32 reject\n"
            ),
        )
        .map_err(|e| format!("writing pg_hba.conf: {e}"))?;
        let mut settings: Vec<String> = vec!["listen_addresses=".into()];
        let mut port = PORT;
        if tls {
            let out = Command::new("openssl")
                .args([
                    "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2",
                ])
                .args([
                    "-subj",
                    "/CN=localhost",
                    "-addext",
                    "subjectAltName=DNS:localhost",
                ])
                .arg("-keyout")
                .arg(data.join("server.key"))
                .arg("-out")
                .arg(data.join("server.crt"))
                .stdin(Stdio::null())
                .output()
                .map_err(|e| format!("running openssl: {e}"))?;
            if !out.status.success() {
                return Err(format!(
                    "openssl req failed: {}",
                    String::from_utf8_lossy(&out.stderr)
                ));
            }
            std::fs::set_permissions(
                data.join("server.key"),
                std::os::unix::fs::PermissionsExt::from_mode(0o600),
            )
            .map_err(|e| format!("server.key: {e}"))?;
            port = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|l| l.local_addr())
                .map_err(|e| format!("finding a free port: {e}"))?
                .port();
            settings = vec![
                "listen_addresses=127.0.0.1".into(),
                "ssl=on".into(),
                "ssl_cert_file=server.crt".into(),
                "ssl_key_file=server.key".into(),
            ];
        }
        if let Some((uid, gid)) = who {
            for f in ["pg_hba.conf", "server.crt", "server.key"] {
                let _ = std::os::unix::fs::chown(data.join(f), Some(uid), Some(gid));
            }
        }
        // The server is a child of a thread that lives as long as the process: the parent-death
        // signal fires when the creating thread ends, and test threads come and go.
        let (tx, rx) = std::sync::mpsc::channel();
        let (bin2, data2, dir2) = (bin.clone(), data.clone(), dir.clone());
        std::thread::spawn(move || {
            let mut cmd = Command::new(bin2.join("postgres"));
            cmd.arg("-D")
                .arg(&data2)
                .arg("-k")
                .arg(&dir2)
                .args(["-p", &port.to_string()])
                .args(["-c", "fsync=off", "-c", "max_connections=200"]);
            for s in &settings {
                cmd.args(["-c", s]);
            }
            cmd.stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::from(
                    std::fs::File::create(dir2.join("server.log")).expect("server log"),
                ));
            as_account(&mut cmd, who, true);
            let child = cmd.spawn();
            let ok = child.is_ok();
            let _ = tx.send(child.map(|_| ()).map_err(|e| e.to_string()));
            if ok {
                loop {
                    std::thread::park();
                }
            }
        });
        rx.recv()
            .map_err(|e| e.to_string())?
            .map_err(|e| format!("starting postgres: {e}"))?;
        let server = PgServer { dir, bin, port };
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut last = String::new();
        while Instant::now() < deadline {
            match server.psql("postgres", "SELECT 1") {
                Ok(_) => {
                    server.psql("postgres", &format!("CREATE ROLE {PASSWORD_GROUP} NOLOGIN"))?;
                    return Ok(server);
                }
                Err(e) => last = e,
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        Err(format!(
            "the test PostgreSQL server did not come up (psql: {last}); its log: {}",
            std::fs::read_to_string(server.dir.join("server.log")).unwrap_or_default()
        ))
    }

    /// Runs SQL through `psql` as the superuser on database `db`; its output, or its error.
    pub fn psql(&self, db: &str, sql: &str) -> Result<String, String> {
        let out = Command::new(self.bin.join("psql"))
            .args(["-X", "-q", "-t", "-A", "-v", "ON_ERROR_STOP=1"])
            .arg("-h")
            .arg(&self.dir)
            .args([
                "-p",
                &self.port.to_string(),
                "-U",
                SUPERUSER,
                "-d",
                db,
                "-c",
                sql,
            ])
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("running psql: {e}"))?;
        if out.status.success() {
            Ok(String::from_utf8_lossy(&out.stdout).into_owned())
        } else {
            Err(String::from_utf8_lossy(&out.stderr).into_owned())
        }
    }

    /// A new empty database; its name.
    pub fn create_database(&self) -> String {
        let name = format!(
            "fowm_test_{}_{}",
            std::process::id(),
            NEXT_DB.fetch_add(1, Ordering::SeqCst)
        );
        self.psql("postgres", &format!("CREATE DATABASE {name}"))
            .unwrap_or_else(|e| panic!("creating database {name}: {e}"));
        name
    }

    /// The catalog URL of database `db` as `user`, through the server's socket.
    pub fn url(&self, user: &str, db: &str) -> String {
        let host: String = self
            .dir
            .to_string_lossy()
            .replace('%', "%25")
            .replace('/', "%2F");
        format!(
            "postgres://{user}@/{db}?host={host}&port={}&sslmode=disable",
            self.port
        )
    }

    /// The loopback TCP port of the TLS server.
    pub fn tcp_port(&self) -> u16 {
        self.port
    }

    /// The TLS server's certificate (PEM), which is its own authority.
    pub fn certificate(&self) -> PathBuf {
        self.dir.join("data/server.crt")
    }
}
