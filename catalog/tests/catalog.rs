//! fowm-catalog's integration tests, in one binary: each module is one area.

#[macro_use]
mod common;
mod curate;
mod ingest;
mod migration;
mod postgres;
mod push;
mod query;
mod sql;
mod subsets;
mod verify;
