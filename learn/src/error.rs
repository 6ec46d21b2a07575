//! The learner's errors, each naming the thing at fault.

use std::path::PathBuf;

/// What can stop training or evaluation.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A checkpoint.
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// Loading the data.
    #[error(transparent)]
    Convert(#[from] fowm_convert::ConvertError),
    /// The catalog.
    #[error(transparent)]
    Catalog(#[from] fowm_catalog::CatalogError),
    /// Recording evaluation episodes.
    #[error(transparent)]
    Record(#[from] fowm_record::recorder::RecordError),
    /// The compute device.
    #[error(transparent)]
    Device(#[from] crate::device::DeviceError),
    /// libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// A file of the run.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Options that do not fit together, or data that does not fit the model.
    #[error("{0}")]
    Options(String),
}

impl LearnError {
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
        move |source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
