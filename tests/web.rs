//! `fowm serve` as a user (and an attacker) reaches it: over plain HTTP/1.1 from a raw socket, so
//! that request paths arrive exactly as sent (`..`, encoded variants), against the real command
//! started on a loopback port over recorded sim episodes.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::Duration;

use fowm_testkit::sqlite::sqlite3;

use crate::common::{fowm, ok};

/// A `fowm serve` child on a free loopback port; killed when dropped.
pub struct Served {
    child: Child,
    pub addr: SocketAddr,
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `fowm serve` on `home` with `extra` arguments and waits for its address line.
pub fn serve(home: &Path, extra: &[&str]) -> Served {
    let mut args = vec![
        "--bind",
        "127.0.0.1:0",
        "--token",
        "test-token-0123456789",
        "--curator",
        "tester",
    ];
    args.extend_from_slice(extra);
    serve_with(home, &args).0
}

/// Starts `fowm serve ARGS`; returns it and the address it printed (with its token when it
/// printed one).
fn serve_with(home: &Path, args: &[&str]) -> (Served, String) {
    let mut child = fowm(home)
        .arg("serve")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_string();
    let addr: SocketAddr = url
        .trim_start_matches("http://")
        .split('/')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // Keep draining stderr so the server never blocks on a full pipe.
    std::thread::spawn(move || {
        let mut sink = String::new();
        let _ = err.read_to_string(&mut sink);
    });
    (Served { child, addr }, url)
}

/// A response: status, headers (lower-case names) and body.
pub struct Reply {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// Sends one request exactly as given (`target` is not normalised) and reads the whole reply.
pub fn request(
    addr: SocketAddr,
    method: &str,
    target: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> Reply {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut req = format!("{method} {target} HTTP/1.1\r\nConnection: close\r\n");
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        req.push_str(&format!("Host: {addr}\r\n"));
    }
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if method == "POST" {
        req.push_str(&format!(
            "Content-Type: application/x-www-form-urlencoded\r\nContent-Length: {}\r\n",
            body.len()
        ));
    }
    req.push_str("\r\n");
    req.push_str(body);
    s.write_all(req.as_bytes()).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header block");
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let mut lines = head.lines();
    let status: u16 = lines
        .next()
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    let mut body = raw[split + 4..].to_vec();
    if headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"))
    {
        body = unchunk(&body);
    }
    Reply {
        status,
        headers,
        body,
    }
}

fn unchunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = b.windows(2).position(|w| w == b"\r\n") {
        let n = usize::from_str_radix(String::from_utf8_lossy(&b[..eol]).trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
        b = &b[eol + 4 + n..];
    }
    out
}

pub fn get(addr: SocketAddr, target: &str) -> Reply {
    request(addr, "GET", target, &[], "")
}

/// A POST as this server's own page sends it: token in the form, same Origin.
pub fn post_from_page(addr: SocketAddr, target: &str, form: &str) -> Reply {
    let origin = format!("http://{addr}");
    request(
        addr,
        "POST",
        target,
        &[("Origin", origin.as_str())],
        &format!("token=test-token-0123456789&{form}"),
    )
}

/// A home with `n` short recorded reach episodes.
pub fn recorded_home(n: u32) -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    ok(fowm(d.path())
        .args(["record", "policy", "--task", "reach", "--size", "64"])
        .args([
            "--episodes",
            &n.to_string(),
            "--max-steps",
            "12",
            "--time-scale",
            "20",
        ]));
    d
}

fn ids(home: &Path) -> Vec<String> {
    ok(fowm(home).args(["catalog", "query", "", "--ids"]))
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn serve_queries_shows_episodes_and_curates_with_provenance() {
    let home = recorded_home(2);
    let ids = ids(home.path());
    assert_eq!(ids.len(), 2);
    let s = serve(home.path(), &[]);

    let r = get(s.addr, "/episodes");
    assert_eq!(r.status, 200, "{}", r.text());
    let page = r.text();
    assert!(page.contains("2 episodes match"), "{page}");
    assert!(page.contains(&format!("/episodes/{}/thumb", ids[0])));
    assert!(
        page.contains("data-key=\"task\""),
        "the task facet is listed"
    );
    assert!(r.header("content-security-policy").is_some());

    // A query the catalog refuses shows its message in place.
    let r = get(s.addr, "/episodes?q=colour%3Dred");
    assert_eq!(r.status, 200);
    assert!(r.text().contains("id=\"query-error\""), "{}", r.text());
    assert!(r.text().contains("colour"), "the message names the bad key");
    let r = get(s.addr, "/episodes?q=-source%3Dscripted");
    assert!(
        r.text().contains("0 episodes match") || r.text().contains("episodes match"),
        "{}",
        r.text()
    );

    // The episode page: frames, slider, charts with a cursor.
    let r = get(s.addr, &format!("/episodes/{}", ids[0]));
    assert_eq!(r.status, 200, "{}", r.text());
    let page = r.text();
    assert!(page.contains("input id=\"step\""), "{page}");
    assert!(page.contains("class=\"cursor\""));
    assert!(page.contains("data-frame-base"));
    let thumb = get(s.addr, &format!("/episodes/{}/thumb", ids[0]));
    assert_eq!(thumb.status, 200);
    assert_eq!(&thumb.body[..2], &[0xFF, 0xD8], "a JPEG");
    let cam = page
        .split("data-camera=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .to_string();
    let f0 = get(s.addr, &format!("/episodes/{}/frame/{cam}/0", ids[0]));
    let f9 = get(s.addr, &format!("/episodes/{}/frame/{cam}/9", ids[0]));
    assert_eq!((f0.status, f9.status), (200, 200));
    assert_ne!(f0.body, f9.body, "a later step shows a later frame");
    assert_eq!(
        get(s.addr, &format!("/episodes/{}/frame/{cam}/99999", ids[0])).status,
        404
    );
    // The thumbnail is the first camera's frame at the middle step.
    let steps = sqlite3(
        &home.path().join("catalog.sqlite"),
        &format!("SELECT length FROM episodes WHERE id = '{}'", ids[0]),
    );
    let middle = steps[0].trim().parse::<u64>().unwrap() / 2;
    let fm = get(
        s.addr,
        &format!("/episodes/{}/frame/{cam}/{middle}", ids[0]),
    );
    assert_eq!(thumb.body, fm.body, "thumbnail = frame at step {middle}");

    // Relabel: stored with human provenance, in the row and in the log.
    let r = post_from_page(
        s.addr,
        &format!("/episodes/{}/label", ids[0]),
        "success=false&curator=ada",
    );
    assert_eq!(r.status, 303, "{}", r.text());
    let db = home.path().join("catalog.sqlite");
    let row = sqlite3(&db, &format!("SELECT success, json_extract(m.meta_json, '$.label.by'), json_extract(m.meta_json, '$.label.operator') FROM episodes e JOIN episode_meta m ON m.seq = e.seq WHERE e.id = '{}'", ids[0]));
    assert_eq!(row, vec!["0|human|ada"]);
    let log = sqlite3(
        &db,
        "SELECT episode_id, action, value, curator FROM curation",
    );
    assert_eq!(log, vec![format!("{}|label|false|ada", ids[0])]);

    // Tags and discard.
    let r = post_from_page(
        s.addr,
        &format!("/episodes/{}/tags", ids[1]),
        "add=wobbly&remove=&curator=ada",
    );
    assert_eq!(r.status, 303, "{}", r.text());
    let r = post_from_page(
        s.addr,
        &format!("/episodes/{}/discard", ids[1]),
        "discard=true&curator=ada",
    );
    assert_eq!(r.status, 303);
    let shown = ok(fowm(home.path()).args(["catalog", "query", "tag=discarded", "--ids"]));
    assert_eq!(shown.trim(), ids[1]);

    // A subset from a query, seen by the command line.
    let r = post_from_page(s.addr, "/subsets", "name=firsts&query=success%3Dfalse");
    assert_eq!(r.status, 303, "{}", r.text());
    let listed = ok(fowm(home.path()).args(["catalog", "subset", "list"]));
    assert!(listed.contains("firsts"), "{listed}");
    assert!(get(s.addr, "/subsets").text().contains("firsts"));
    // Bad input is refused by name, and nothing is written.
    let r = post_from_page(s.addr, "/subsets", "name=bad%20name&query=");
    assert_eq!(r.status, 400);
    assert!(r.text().contains("bad name"), "{}", r.text());
    let r = post_from_page(
        s.addr,
        &format!("/episodes/{}/label", ids[1]),
        "success=maybe&curator=ada",
    );
    assert_eq!(r.status, 400);
    assert_eq!(sqlite3(&db, "SELECT count(*) FROM curation"), vec!["3"]);
}

#[test]
fn writes_need_the_token_and_the_same_origin() {
    let home = recorded_home(1);
    let id = ids(home.path()).remove(0);
    let db = home.path().join("catalog.sqlite");
    let before = sqlite3(&db, &format!("SELECT success, m.meta_json FROM episodes e JOIN episode_meta m ON m.seq = e.seq WHERE e.id = '{id}'"));
    let s = serve(home.path(), &[]);
    let target = format!("/episodes/{id}/label");
    let origin = format!("http://{}", s.addr);
    let no_token = request(
        s.addr,
        "POST",
        &target,
        &[("Origin", &origin)],
        "success=unknown&curator=x",
    );
    assert_eq!(no_token.status, 401);
    let wrong = request(
        s.addr,
        "POST",
        &target,
        &[("Origin", &origin)],
        "token=wrong-token-0123456789&success=unknown&curator=x",
    );
    assert_eq!(wrong.status, 401);
    let cross = request(
        s.addr,
        "POST",
        &target,
        &[("Origin", "http://evil.example")],
        "token=test-token-0123456789&success=unknown&curator=x",
    );
    assert_eq!(cross.status, 403);
    let no_origin = request(
        s.addr,
        "POST",
        &target,
        &[],
        "token=test-token-0123456789&success=unknown&curator=x",
    );
    assert_eq!(no_origin.status, 403);
    // A page elsewhere reaching us through a name that resolves to 127.0.0.1.
    let rebound = request(
        s.addr,
        "GET",
        "/episodes",
        &[("Host", "evil.example:8080")],
        "",
    );
    assert_eq!(rebound.status, 403);
    assert_eq!(sqlite3(&db, "SELECT count(*) FROM curation"), vec!["0"]);
    let after = sqlite3(&db, &format!("SELECT success, m.meta_json FROM episodes e JOIN episode_meta m ON m.seq = e.seq WHERE e.id = '{id}'"));
    assert_eq!(after, before, "the refused writes changed nothing");
}

#[test]
fn another_address_needs_the_printed_token_for_every_request() {
    let home = recorded_home(1);
    let id = ids(home.path()).remove(0);
    // All interfaces, no --token: the server makes one and prints it once, in the URL.
    let (s, url) = serve_with(home.path(), &["--bind", "0.0.0.0:0"]);
    let token = url
        .split("?token=")
        .nth(1)
        .unwrap_or_else(|| panic!("no token in {url}"))
        .to_string();
    assert!(token.len() >= 32, "{token}");
    let addr = SocketAddr::from(([127, 0, 0, 1], s.addr.port()));
    let host = format!("lab-pc.example:{}", addr.port());

    // Without the token nothing is readable, from any host name; with a wrong one neither.
    for target in ["/episodes", &format!("/episodes/{id}/thumb"), "/runs"] {
        let r = request(addr, "GET", target, &[("Host", &host)], "");
        assert_eq!(r.status, 401, "{target}");
    }
    let wrong = request(
        addr,
        "GET",
        "/episodes",
        &[("Authorization", "Bearer not-the-token-0123456789abcdef")],
        "",
    );
    assert_eq!(wrong.status, 401);

    // The printed address: the token becomes a cookie and leaves the address.
    let r = request(
        addr,
        "GET",
        &format!("/episodes?token={token}"),
        &[("Host", &host)],
        "",
    );
    assert_eq!(r.status, 303, "{}", r.text());
    assert_eq!(r.header("location"), Some("/episodes"));
    let cookie = r.header("set-cookie").unwrap().to_string();
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let pair = cookie.split(';').next().unwrap();
    let r = request(
        addr,
        "GET",
        "/episodes",
        &[("Host", &host), ("Cookie", pair)],
        "",
    );
    assert_eq!(r.status, 200, "{}", r.text());
    let bearer = format!("Bearer {token}");
    let r = request(addr, "GET", "/episodes", &[("Authorization", &bearer)], "");
    assert_eq!(r.status, 200);

    // A write with the token from the server's own page is taken; from elsewhere it is not.
    let form = format!("token={token}&success=true&curator=ada");
    let target = format!("/episodes/{id}/label");
    let own = format!("http://{host}");
    let cross = request(
        addr,
        "POST",
        &target,
        &[
            ("Host", &host),
            ("Cookie", pair),
            ("Origin", "http://evil.example"),
        ],
        &form,
    );
    assert_eq!(cross.status, 403);
    let ok = request(
        addr,
        "POST",
        &target,
        &[("Host", &host), ("Cookie", pair), ("Origin", &own)],
        &form,
    );
    assert_eq!(ok.status, 303, "{}", ok.text());
    let db = home.path().join("catalog.sqlite");
    assert_eq!(sqlite3(&db, "SELECT count(*) FROM curation"), vec!["1"]);
}

#[test]
fn read_only_refuses_every_write() {
    let home = recorded_home(1);
    let id = ids(home.path()).remove(0);
    let s = serve(home.path(), &["--read-only"]);
    let page = get(s.addr, &format!("/episodes/{id}")).text();
    assert!(
        !page.contains("test-token-0123456789"),
        "read-only pages carry no token"
    );
    assert!(!page.contains("id=\"relabel\""), "and no curation forms");
    for (target, form) in [
        (format!("/episodes/{id}/label"), "success=unknown&curator=x"),
        (format!("/episodes/{id}/tags"), "add=x&curator=x"),
        (format!("/episodes/{id}/discard"), "discard=true&curator=x"),
        ("/subsets".to_string(), "name=x&query="),
    ] {
        let r = post_from_page(s.addr, &target, form);
        assert_eq!(r.status, 403, "{target}");
        assert!(r.text().contains("read-only"), "{}", r.text());
    }
    let db = home.path().join("catalog.sqlite");
    assert_eq!(sqlite3(&db, "SELECT count(*) FROM curation"), vec!["0"]);
    assert_eq!(sqlite3(&db, "SELECT count(*) FROM subsets"), vec!["0"]);
}

#[test]
fn files_are_served_only_from_the_episode_folder() {
    let home = recorded_home(1);
    let episodes = home.path().join("episodes");
    let file = std::fs::read_dir(&episodes)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().into_string().unwrap())
        .find(|n| n.ends_with(".mcap"))
        .unwrap();
    std::fs::write(home.path().join("secret.txt"), b"not for the web").unwrap();
    std::os::unix::fs::symlink(home.path().join("secret.txt"), episodes.join("out.mcap")).unwrap();
    std::os::unix::fs::symlink(home.path(), episodes.join("up")).unwrap();
    let s = serve(home.path(), &[]);

    let good = get(s.addr, &format!("/files/{file}"));
    assert_eq!(good.status, 200);
    assert_eq!(good.body, std::fs::read(episodes.join(&file)).unwrap());

    for target in [
        "/files/../secret.txt",
        "/files/..%2Fsecret.txt",
        "/files/%2e%2e/secret.txt",
        "/files/%2E%2E%2Fsecret.txt",
        "/files/x/../../secret.txt",
        "/files//etc/passwd",
        "/files/%2Fetc%2Fpasswd",
        "/files/out.mcap",
        "/files/up/secret.txt",
        "/files/up/catalog.sqlite",
        "/files/%252e%252e/secret.txt",
        "/files/.%2e/secret.txt",
        "/files/./out.mcap",
    ] {
        let r = get(s.addr, target);
        assert!(
            r.status == 403 || r.status == 404 || r.status == 400,
            "{target}: {}",
            r.status
        );
        let body = r.text();
        assert!(
            !body.contains("not for the web") && !body.contains("SQLite format"),
            "{target} leaked a file"
        );
    }
    // And the episode file a row names must lie in the folder too.
    let r = get(s.addr, "/files/..");
    assert!(r.status >= 400);
}

/// The server also keeps working with a query that breaks it with nothing but bytes.
#[test]
fn malformed_requests_are_answered_not_fatal() {
    let home = recorded_home(1);
    let s = serve(home.path(), &[]);
    let r = get(s.addr, "/episodes?q=%ff%fe");
    assert!(r.status == 400 || r.status == 200, "{}", r.status);
    let r = get(s.addr, "/episodes/NOSUCHEPISODE");
    assert_eq!(r.status, 404);
    assert!(r.text().contains("NOSUCHEPISODE"));
    let r = get(s.addr, "/runs/nosuchrun");
    assert_eq!(r.status, 404);
    assert_eq!(get(s.addr, "/episodes").status, 200, "still serving");
}
