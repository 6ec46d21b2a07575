//! fowm-record's integration tests, in one binary: each module is one area.

mod corrupt_files;
mod detectors;
mod recorder;
