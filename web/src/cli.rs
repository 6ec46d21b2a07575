//! `fowm serve`'s arguments.

use std::net::SocketAddr;

use clap::Args;

/// `fowm serve [--bind ADDR] [--read-only] [--token TOKEN] [--curator NAME]`
#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Address to listen on. Loopback (the default) lets anyone on this machine read; any other
    /// address makes every request need the token, which is printed once at start.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// Refuse every change: a browser for looking only.
    #[arg(long)]
    pub read_only: bool,
    /// The token writes (and, off loopback, every request) must carry: at least 16 characters
    /// of A-Z, a-z, 0-9, '-', '_'. Made at random when not given.
    #[arg(long, env = "FOWM_SERVE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// The name relabels and tags are recorded under unless the form says otherwise (default:
    /// the user running the server).
    #[arg(long)]
    pub curator: Option<String>,
}
