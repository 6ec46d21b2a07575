//! `fowm serve`: the catalog in a web browser. Server-rendered pages (axum, with maud escaping
//! every value) for episodes (query, counts that narrow it, thumbnails), one episode (frames
//! with a time slider synchronised with plots of actions, proprioception, reward and detections;
//! events; curation: relabel, tags, discard, each one transaction with its log line), subsets
//! (list, create from a query, diff) and runs (loss curves, evaluation success, the model report,
//! lineage as a graph). Loopback by default; elsewhere every request needs a token; every write
//! needs the token and a same-origin request; `--read-only` refuses writes; files are served
//! only from the episode folder (docs/web.md).

pub mod access;
pub mod cli;
pub mod error;
pub mod files;
pub mod pages;
pub mod server;
pub mod state;

pub use error::WebError;
pub use server::{serve, start, Running, ServeOptions};
