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
    Checkpoint(#[from] crate::runs::checkpoint::CheckpointError),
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
    /// A task or variant the simulator does not have.
    #[error(transparent)]
    Task(#[from] fowm_sim::task::TaskError),
    /// A policy description that does not parse, or a policy that cannot act.
    #[error(transparent)]
    Policy(#[from] fowm_record::policy::PolicyError),
    /// A rig that could not be started.
    #[error("{context}")]
    Rig {
        /// What was being done.
        context: String,
        /// Why the rig failed.
        #[source]
        source: fowm_record::rig::RigError,
    },
    /// The data does not fit the task or the model (other tasks, other cameras or sizes, a
    /// selection that now means other episodes).
    #[error("{0}")]
    Data(String),
    /// A run's folder or catalog records do not fit the command (it exists already, it was made
    /// with other data or settings, a trial or checkpoint it names is missing).
    #[error("{0}")]
    Run(String),
    /// An evaluation episode that could not be completed.
    #[error("{0}")]
    Evaluation(String),
    /// The PyTorch side of the benchmark (its Python, its torch, its output).
    #[error("{0}")]
    Python(String),
    /// Options that do not fit together.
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
