//! The `fowm` command as a user runs it, in one binary: each module is one area.

mod browser;
mod cli;
mod common;
mod convert;
mod data_safety;
mod learn;
mod live;
mod record;
mod stations;
mod web;
