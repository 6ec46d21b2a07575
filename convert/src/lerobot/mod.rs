//! LeRobot v3.0 datasets (docs/lerobot-format.md): the on-disk layout, export from
//! episode files, the validator, and import into episode files.

pub mod check;
pub mod dataset;
pub mod export;
pub mod import;
pub mod layout;
pub mod parquet_io;

pub use check::{check, CheckReport, Violation};
pub use export::{export, ExportOptions, ExportReport};
pub use import::{import, ImportOptions, ImportReport};
