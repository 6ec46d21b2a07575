//! fowm-convert's integration tests, in one binary: each module is one area.

mod bad_input;
mod buffer;
mod common;
mod import;
mod lerobot;
mod video;
