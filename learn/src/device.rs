//! Which compute device the learner runs on.

use std::fmt;
use std::str::FromStr;

/// The device a user asks for (`--device cpu|cuda|auto`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceChoice {
    /// Always the CPU.
    Cpu,
    /// The first CUDA device; an error if there is none.
    Cuda,
    /// CUDA when present, else the CPU.
    #[default]
    Auto,
}

/// A device request that cannot be met.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DeviceError {
    /// `cuda` was asked for on a machine without a usable CUDA device.
    #[error(
        "--device cuda was requested, but libtorch finds no CUDA device (use --device cpu or auto)"
    )]
    NoCuda,
    /// A name outside cpu/cuda/auto.
    #[error("unknown device {0:?}; expected cpu, cuda or auto")]
    Unknown(String),
}

impl FromStr for DeviceChoice {
    type Err = DeviceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(DeviceChoice::Cpu),
            "cuda" | "gpu" => Ok(DeviceChoice::Cuda),
            "auto" => Ok(DeviceChoice::Auto),
            other => Err(DeviceError::Unknown(other.to_string())),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DeviceChoice::Cpu => "cpu",
            DeviceChoice::Cuda => "cuda",
            DeviceChoice::Auto => "auto",
        })
    }
}

impl DeviceChoice {
    /// The `tch` device this choice resolves to on this machine.
    pub fn resolve(self) -> Result<tch::Device, DeviceError> {
        match self {
            DeviceChoice::Cpu => Ok(tch::Device::Cpu),
            DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(tch::Device::Cuda(0)),
            DeviceChoice::Cuda => Err(DeviceError::NoCuda),
            DeviceChoice::Auto => Ok(tch::Device::cuda_if_available()),
        }
    }
}

/// What libtorch sees on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceReport {
    /// Whether a CUDA device is usable.
    pub cuda: bool,
    /// Whether libtorch's CUDA backend (libtorch_cuda) is loaded in this process: without it CUDA
    /// is unusable even where a GPU exists.
    pub cuda_backend: bool,
    /// Number of CUDA devices.
    pub cuda_devices: i64,
    /// Whether cuDNN is usable.
    pub cudnn: bool,
    /// Intra-op CPU threads libtorch uses (for the encoders, under a thread split).
    pub cpu_threads: i32,
    /// Where `auto` would run.
    pub auto_device: String,
    /// The version of the libtorch this process has loaded (see [`loaded_libtorch`]), when it can
    /// be read.
    pub libtorch: Option<LoadedLibtorch>,
    /// The allocator, OpenMP and thread settings in force (docs/learner-speed.md).
    pub runtime: crate::runtime::RuntimeReport,
}

/// The libtorch a process runs on: found at run time, since `LD_LIBRARY_PATH` can put another one
/// in place of the build's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoadedLibtorch {
    /// Its library folder (holding libtorch_cpu.so).
    pub lib: std::path::PathBuf,
    /// Its version as it records it (`2.13.0+cu130`): a wheel's `torch/version.py`, or a
    /// standalone libtorch's `build-version`.
    pub version: String,
}

/// The libtorch mapped into this process (Linux: libtorch_cpu.so in /proc/self/maps), and its
/// version; `None` when either cannot be read.
pub fn loaded_libtorch() -> Option<LoadedLibtorch> {
    let lib = mapped_library("libtorch_cpu.so")?.parent()?.to_path_buf();
    let root = lib.parent()?;
    let version = std::fs::read_to_string(root.join("version.py"))
        .ok()
        .and_then(|v| {
            v.lines()
                .find_map(|l| l.strip_prefix("__version__"))
                .and_then(|rest| rest.split_once('='))
                .map(|(_, v)| v.trim().trim_matches(['\'', '"']).to_string())
        })
        .or_else(|| {
            std::fs::read_to_string(root.join("build-version"))
                .ok()
                .map(|v| v.trim().to_string())
        })
        .filter(|v| !v.is_empty())?;
    Some(LoadedLibtorch { lib, version })
}

impl DeviceReport {
    /// Asks libtorch.
    pub fn probe() -> Self {
        DeviceReport {
            cuda: tch::Cuda::is_available(),
            cuda_backend: cuda_backend_loaded(),
            cuda_devices: tch::Cuda::device_count(),
            cudnn: tch::Cuda::cudnn_is_available(),
            cpu_threads: crate::runtime::ThreadSplit::current()
                .map_or(tch::get_num_threads(), |s| s.encoder),
            auto_device: format!("{:?}", tch::Device::cuda_if_available()),
            libtorch: loaded_libtorch(),
            runtime: crate::runtime::RuntimeReport::current(),
        }
    }
}

/// The path of the shared library named `file` mapped into this process (Linux: read from
/// /proc/self/maps), if it is.
fn mapped_library(file: &str) -> Option<std::path::PathBuf> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    let suffix = format!("/{file}");
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.ends_with(&suffix))
        .map(std::path::PathBuf::from)
}

/// Whether libtorch_cuda is mapped into this process.
fn cuda_backend_loaded() -> bool {
    mapped_library("libtorch_cuda.so").is_some()
}

/// Whether the libtorch this build linked against ships a CUDA backend (the PyPI wheel does).
pub fn libtorch_has_cuda_backend() -> bool {
    option_env!("FOWM_LIBTORCH_LIB")
        .is_some_and(|lib| std::path::Path::new(lib).join("libtorch_cuda.so").exists())
}
