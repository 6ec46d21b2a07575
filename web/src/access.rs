//! Who may read and who may write (docs/web.md, "Security").
//!
//! - Bound to a loopback address, anyone on this machine may read; the `Host` header must name
//!   a loopback host, so a web page elsewhere cannot reach the server through a DNS name that
//!   resolves to 127.0.0.1 (DNS rebinding).
//! - Bound to any other address, every request needs the token: `?token=` once (which sets a
//!   cookie), the cookie, or `Authorization: Bearer`.
//! - Every write needs the token (the pages carry it in their forms) and a same-origin request:
//!   an `Origin` header naming this server, or, where a browser sends none, `Sec-Fetch-Site:
//!   same-origin`. A write with neither is refused.
//! - `--read-only` refuses every write.

use std::net::{IpAddr, SocketAddr};

use axum::http::{header, HeaderMap};
use rand::RngCore;

use crate::WebError;

/// The cookie holding the token once a browser has presented it.
pub const TOKEN_COOKIE: &str = "fowm_token";

/// Why a request is refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// No token, or a wrong one.
    Token,
    /// The `Host` header is not this loopback server's.
    Host(String),
    /// The write did not come from one of this server's pages.
    Origin(String),
    /// The server is read-only.
    ReadOnly,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::Token => f.write_str(
                "this needs the server's token: open the address `fowm serve` printed (it ends in ?token=…), or send Authorization: Bearer TOKEN",
            ),
            Refusal::Host(h) => write!(
                f,
                "Host {h:?} is not a loopback name; this server answers only as localhost, 127.0.0.1 or [::1]"
            ),
            Refusal::Origin(why) => write!(f, "writes must come from this server's own pages: {why}"),
            Refusal::ReadOnly => f.write_str("this server was started with --read-only: nothing can be changed"),
        }
    }
}

/// The access rules of one running server.
#[derive(Debug, Clone)]
pub struct Access {
    bind: SocketAddr,
    token: String,
    read_only: bool,
}

/// A fresh random token: 32 bytes from the OS generator, as hex.
pub fn new_token() -> String {
    let mut b = [0u8; 32];
    rand::rng().fill_bytes(&mut b);
    hex::encode(b)
}

/// Compares without stopping at the first difference, so timing does not reveal a prefix.
fn same_secret(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Access {
    /// The rules for a server bound to `bind`. A token given must be at least 16 characters of
    /// `[A-Za-z0-9_-]`; without one a fresh one is made.
    pub fn new(bind: SocketAddr, token: Option<String>, read_only: bool) -> Result<Self, WebError> {
        let token = match token {
            Some(t) => {
                if t.len() < 16
                    || !t
                        .bytes()
                        .all(|c| c.is_ascii_alphanumeric() || c == b'-' || c == b'_')
                {
                    return Err(WebError::BadToken);
                }
                t
            }
            None => new_token(),
        };
        Ok(Access {
            bind,
            token,
            read_only,
        })
    }

    /// Whether the server listens on loopback only.
    pub fn loopback(&self) -> bool {
        self.bind.ip().is_loopback()
    }

    /// The token.
    pub fn token(&self) -> &str {
        &self.token
    }

    /// Whether writes are refused.
    pub fn read_only(&self) -> bool {
        self.read_only
    }

    /// The token a request presents: `Authorization: Bearer`, the cookie, or `query_token`.
    fn presented<'a>(
        &self,
        headers: &'a HeaderMap,
        query_token: Option<&'a str>,
    ) -> Option<&'a str> {
        if let Some(t) = headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
        {
            return Some(t.trim());
        }
        for cookie in headers.get_all(header::COOKIE) {
            let Ok(c) = cookie.to_str() else { continue };
            for part in c.split(';') {
                if let Some(v) = part
                    .trim()
                    .strip_prefix(TOKEN_COOKIE)
                    .and_then(|r| r.strip_prefix('='))
                {
                    return Some(v);
                }
            }
        }
        query_token
    }

    /// Whether `headers` (or `query_token`) carry the right token.
    pub fn has_token(&self, headers: &HeaderMap, query_token: Option<&str>) -> bool {
        self.presented(headers, query_token)
            .is_some_and(|t| self.is_token(t))
    }

    /// Whether `candidate` is the token (compared in constant time).
    pub fn is_token(&self, candidate: &str) -> bool {
        same_secret(candidate, &self.token)
    }

    /// Checks a request to read a page or file.
    pub fn check_read(
        &self,
        headers: &HeaderMap,
        query_token: Option<&str>,
    ) -> Result<(), Refusal> {
        if self.loopback() {
            self.check_host(headers)
        } else if self.has_token(headers, query_token) {
            Ok(())
        } else {
            Err(Refusal::Token)
        }
    }

    /// Checks a request to change the catalog; `form_token` is the token its form carried.
    pub fn check_write(
        &self,
        headers: &HeaderMap,
        form_token: Option<&str>,
    ) -> Result<(), Refusal> {
        if self.read_only {
            return Err(Refusal::ReadOnly);
        }
        if self.loopback() {
            self.check_host(headers)?;
        }
        if !self.has_token(headers, form_token) {
            return Err(Refusal::Token);
        }
        self.check_origin(headers)
    }

    fn check_host(&self, headers: &HeaderMap) -> Result<(), Refusal> {
        let host = headers
            .get(header::HOST)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let name = match host.rsplit_once(':') {
            Some((n, port)) if !n.is_empty() && port.bytes().all(|b| b.is_ascii_digit()) => n,
            _ => host,
        };
        let name = name.trim_start_matches('[').trim_end_matches(']');
        let ok = name.eq_ignore_ascii_case("localhost")
            || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback());
        if ok {
            Ok(())
        } else {
            Err(Refusal::Host(host.to_string()))
        }
    }

    fn check_origin(&self, headers: &HeaderMap) -> Result<(), Refusal> {
        let host = headers
            .get(header::HOST)
            .and_then(|v| v.to_str().ok())
            .ok_or_else(|| Refusal::Origin("the request names no Host".into()))?;
        if let Some(origin) = headers.get(header::ORIGIN) {
            let origin = origin.to_str().unwrap_or("");
            let expected = format!("http://{host}");
            return if origin.eq_ignore_ascii_case(&expected) {
                Ok(())
            } else {
                Err(Refusal::Origin(format!(
                    "Origin {origin:?} is not {expected:?}"
                )))
            };
        }
        match headers.get("sec-fetch-site").and_then(|v| v.to_str().ok()) {
            Some("same-origin") => Ok(()),
            Some(other) => Err(Refusal::Origin(format!("Sec-Fetch-Site is {other:?}"))),
            None => Err(Refusal::Origin(
                "the request has neither an Origin header nor Sec-Fetch-Site".into(),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn loopback_reads_need_a_loopback_host() {
        let a = Access::new("127.0.0.1:8080".parse().unwrap(), None, false).unwrap();
        assert!(a
            .check_read(&headers(&[("host", "127.0.0.1:8080")]), None)
            .is_ok());
        assert!(a
            .check_read(&headers(&[("host", "localhost:8080")]), None)
            .is_ok());
        assert!(a
            .check_read(&headers(&[("host", "[::1]:8080")]), None)
            .is_ok());
        assert!(matches!(
            a.check_read(&headers(&[("host", "evil.example:8080")]), None),
            Err(Refusal::Host(_))
        ));
    }

    #[test]
    fn writes_need_token_and_same_origin() {
        let a = Access::new(
            "127.0.0.1:8080".parse().unwrap(),
            Some("a".repeat(20)),
            false,
        )
        .unwrap();
        let tok = "a".repeat(20);
        let good = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://127.0.0.1:8080"),
        ]);
        assert!(a.check_write(&good, Some(&tok)).is_ok());
        assert_eq!(a.check_write(&good, None), Err(Refusal::Token));
        assert_eq!(
            a.check_write(&good, Some(&"b".repeat(20))),
            Err(Refusal::Token)
        );
        let cross = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://evil.example"),
        ]);
        assert!(matches!(
            a.check_write(&cross, Some(&tok)),
            Err(Refusal::Origin(_))
        ));
        let none = headers(&[("host", "127.0.0.1:8080")]);
        assert!(matches!(
            a.check_write(&none, Some(&tok)),
            Err(Refusal::Origin(_))
        ));
        let fetch = headers(&[
            ("host", "127.0.0.1:8080"),
            ("sec-fetch-site", "same-origin"),
        ]);
        assert!(a.check_write(&fetch, Some(&tok)).is_ok());
        let ro = Access::new("127.0.0.1:8080".parse().unwrap(), Some(tok.clone()), true).unwrap();
        assert_eq!(ro.check_write(&good, Some(&tok)), Err(Refusal::ReadOnly));
    }

    #[test]
    fn other_addresses_need_the_token_to_read() {
        let a = Access::new("0.0.0.0:8080".parse().unwrap(), None, false).unwrap();
        let h = headers(&[("host", "10.0.0.5:8080")]);
        assert_eq!(a.check_read(&h, None), Err(Refusal::Token));
        assert!(a.check_read(&h, Some(a.token())).is_ok());
        let cookie = format!("other=1; {TOKEN_COOKIE}={}", a.token());
        assert!(a
            .check_read(&headers(&[("host", "x"), ("cookie", &cookie)]), None)
            .is_ok());
        let bearer = format!("Bearer {}", a.token());
        assert!(a
            .check_read(&headers(&[("authorization", &bearer)]), None)
            .is_ok());
        assert!(Access::new("0.0.0.0:1".parse().unwrap(), Some("short".into()), false).is_err());
        assert_eq!(new_token().len(), 64);
        assert_ne!(new_token(), new_token());
    }
}
