//! fowm-catalog's integration tests, in one binary: each module is one area.

mod common;
mod ingest;
mod migration;
mod query;
mod sql;
mod subsets;
mod verify;
