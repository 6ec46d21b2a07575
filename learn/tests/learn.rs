//! fowm-learn's integration tests, in one binary: each module is one area.

mod libtorch;
mod losses_reference;
mod speed_options;
