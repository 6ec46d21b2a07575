//! What can stop the server from starting.

/// A server that cannot start.
#[derive(Debug, thiserror::Error)]
pub enum WebError {
    /// The catalog could not be opened.
    #[error(transparent)]
    Catalog(#[from] fowm_catalog::CatalogError),
    /// The address cannot be listened on.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: std::net::SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// A token given with --token (or FOWM_SERVE_TOKEN) is too weak to guard the server.
    #[error("the token must be at least 16 characters of A-Z, a-z, 0-9, '-' and '_'")]
    BadToken,
    /// The server's runtime failed.
    #[error("the web server failed: {0}")]
    Runtime(std::io::Error),
}
