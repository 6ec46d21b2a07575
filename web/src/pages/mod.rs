//! The pages, rendered on the server with `maud` (every value is HTML-escaped by construction),
//! and the error page every failure becomes. One module per page; `layout` is the frame around
//! them all.

pub mod episode;
pub mod episodes;
pub mod layout;
pub mod runs;
pub mod subsets;

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

/// A request that failed: its status and a message naming what is at fault.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PageError {
    /// The HTTP status.
    pub status: StatusCode,
    /// What went wrong, for the person reading the page.
    pub message: String,
}

impl PageError {
    fn new(status: StatusCode, message: impl Into<String>) -> Self {
        PageError {
            status,
            message: message.into(),
        }
    }
    /// 400: the request itself is malformed.
    pub fn bad_request(m: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, m)
    }
    /// 403: refused by the access rules.
    pub fn forbidden(m: impl Into<String>) -> Self {
        Self::new(StatusCode::FORBIDDEN, m)
    }
    /// 401: the token is missing.
    pub fn unauthorized(m: impl Into<String>) -> Self {
        Self::new(StatusCode::UNAUTHORIZED, m)
    }
    /// 404: no such episode, run, subset or file.
    pub fn not_found(m: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, m)
    }
    /// 422: the thing exists but cannot be read (a damaged episode file).
    pub fn unprocessable(m: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, m)
    }
    /// 500: the server failed.
    pub fn internal(m: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, m)
    }
}

impl From<fowm_catalog::CatalogError> for PageError {
    fn from(e: fowm_catalog::CatalogError) -> Self {
        use fowm_catalog::CatalogError as E;
        let status = match &e {
            E::NoSuchEpisode(_) | E::NoSuchSubset(_) | E::NoSuchRun(_) | E::NoSuchTarget(_) => {
                StatusCode::NOT_FOUND
            }
            E::Query(_) | E::BadName { .. } | E::AmbiguousId { .. } | E::SubsetExists(_) => {
                StatusCode::BAD_REQUEST
            }
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        };
        PageError::new(status, e.to_string())
    }
}

impl From<crate::access::Refusal> for PageError {
    fn from(r: crate::access::Refusal) -> Self {
        match r {
            crate::access::Refusal::Token => PageError::unauthorized(r.to_string()),
            _ => PageError::forbidden(r.to_string()),
        }
    }
}

impl IntoResponse for PageError {
    fn into_response(self) -> Response {
        let title = self.status.canonical_reason().unwrap_or("error");
        let body = layout::page(
            title,
            None,
            maud::html! {
                h1 { (self.status.as_u16()) " " (title) }
                p.error { (self.message) }
            },
        );
        (self.status, body).into_response()
    }
}

/// `q` with the term `key=value` added, the value quoted when the query language needs it.
pub fn narrowed(q: &str, key: &str, value: &str) -> String {
    let needs_quotes = value.is_empty() || value.contains([' ', ',', '"', '\'']);
    let v = if needs_quotes && !value.contains('"') {
        format!("\"{value}\"")
    } else if needs_quotes {
        format!("'{value}'")
    } else {
        value.to_string()
    };
    let q = q.trim();
    if q.is_empty() {
        format!("{key}={v}")
    } else {
        format!("{q} {key}={v}")
    }
}

/// `s` percent-encoded for use in a URL's query or path segment.
pub fn url_encode(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                out.push(b as char)
            }
            _ => out.push_str(&format!("%{b:02X}")),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn narrowing_appends_a_quoted_term() {
        assert_eq!(narrowed("", "task", "reach"), "task=reach");
        assert_eq!(
            narrowed("source=bc ", "variant", "two words"),
            "source=bc variant=\"two words\""
        );
        assert_eq!(url_encode("task=reach x/é"), "task%3Dreach%20x%2F%C3%A9");
    }
}
