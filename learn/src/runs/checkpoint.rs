//! Checkpoints: the agent's tensors (model, policy, target, both optimisers' moments) and the
//! replay priorities in one safetensors file, with a JSON sidecar naming the step, the input
//! layout, the configuration and the tensor file's hash. Both are written to temporary names,
//! synced and renamed, the sidecar last: a checkpoint exists once its sidecar does, so a crash
//! mid-write leaves the previous checkpoint as the latest, never a half-written one.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::config::TrainConfig;
use crate::data::inputs::Layout;

/// The tensor that marks a checkpoint as a cloned policy (written by `bc`, read by `actor`).
pub const BC_MARKER: &str = "bc.marker";

/// The sidecar's format tag.
pub const FORMAT: &str = "fowm-checkpoint/1";

/// What a checkpoint's sidecar says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// [`FORMAT`].
    pub format: String,
    /// The run that wrote it.
    pub run: String,
    /// Updates done.
    pub step: u64,
    /// Online trials done (finetuning; 0 offline).
    pub trials: u64,
    /// The inputs the model takes.
    pub layout: Layout,
    /// The full configuration (TOML).
    pub config: String,
    /// The tensor file, beside the sidecar.
    pub tensors: String,
    /// `sha256:` of the tensor file.
    pub content_hash: String,
    /// When it was written.
    pub saved_at: String,
}

/// What can go wrong with a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a checkpoint of ours, or is damaged.
    #[error("checkpoint {path}: {why}")]
    Bad {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// A run named in the catalog has no checkpoint there (at the step asked for).
    #[error("{}", missing_in_catalog(.run, *.step, .steps))]
    NotInCatalog {
        /// The run.
        run: String,
        /// The step asked for (`None`: any).
        step: Option<u64>,
        /// The steps the catalog has for the run.
        steps: Vec<u64>,
    },
    /// Looking the run up in the catalog failed.
    #[error("looking up run {run}: {source}")]
    Catalog {
        /// The run.
        run: String,
        /// Why (boxed: a catalog error is large, and this one is rare).
        source: Box<fowm_catalog::CatalogError>,
    },
}

fn missing_in_catalog(run: &str, step: Option<u64>, steps: &[u64]) -> String {
    match step {
        Some(s) if !steps.is_empty() => format!(
            "run {run} has no checkpoint at step {s}; it has {}",
            steps
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
        _ => format!(
            "run {run} has no checkpoints in the catalog (give its directory instead, or check \
             `fowm catalog runs`)"
        ),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn bad(path: &Path, why: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Bad {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

/// The sidecar path of the checkpoint at `step` in `dir`.
pub fn sidecar_path(dir: &Path, step: u64) -> PathBuf {
    dir.join(format!("step-{step:08}.json"))
}

/// Writes tensors and sidecar into `dir`; returns the sidecar's path.
pub fn save(
    dir: &Path,
    meta: &CheckpointMeta,
    tensors: &[(String, Tensor)],
) -> Result<(PathBuf, CheckpointMeta), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let name = format!("step-{:08}.safetensors", meta.step);
    let path = dir.join(&name);
    let tmp = dir.join(format!(".{name}.tmp"));
    // safetensors wants contiguous CPU tensors.
    let cpu: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(n, t)| {
            (
                n.clone(),
                t.detach().to_device(tch::Device::Cpu).contiguous(),
            )
        })
        .collect();
    Tensor::write_safetensors(&cpu, &tmp).map_err(|e| bad(&tmp, e))?;
    let bytes = std::fs::read(&tmp).map_err(io(&tmp))?;
    sync(&tmp)?;
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    let meta = CheckpointMeta {
        tensors: name,
        content_hash: fowm_catalog::hash::bytes_hash(&bytes),
        format: FORMAT.into(),
        ..meta.clone()
    };
    let side = sidecar_path(dir, meta.step);
    let tmp = dir.join(format!(".step-{:08}.json.tmp", meta.step));
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(&serde_json::to_vec_pretty(&meta).expect("meta serialises"))
        .and_then(|_| f.sync_all())
        .map_err(io(&tmp))?;
    std::fs::rename(&tmp, &side).map_err(io(&side))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok((side, meta))
}

fn sync(path: &Path) -> Result<(), CheckpointError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io(path))
}

/// A loaded checkpoint.
#[derive(Debug)]
pub struct Loaded {
    /// Its sidecar.
    pub meta: CheckpointMeta,
    /// Its configuration, parsed.
    pub config: TrainConfig,
    /// Its tensors by name.
    pub tensors: HashMap<String, Tensor>,
    /// The sidecar's path.
    pub path: PathBuf,
}

/// The sidecar at `path` and the configuration it records, without reading the weights (what a
/// finetuning job or an evaluation needs to know of a checkpoint before loading it).
pub fn sidecar(path: &Path) -> Result<(CheckpointMeta, TrainConfig), CheckpointError> {
    let text = std::fs::read(path).map_err(io(path))?;
    let meta: CheckpointMeta = serde_json::from_slice(&text)
        .map_err(|e| bad(path, format!("not a checkpoint sidecar ({e})")))?;
    if meta.format != FORMAT {
        return Err(bad(
            path,
            format!("format {:?}, this fowm reads {FORMAT:?}", meta.format),
        ));
    }
    let config: TrainConfig = toml::from_str(&meta.config)
        .map_err(|e| bad(path, format!("its configuration does not parse: {e}")))?;
    Ok((meta, config))
}

/// Reads the checkpoint whose sidecar is `path`, checking the tensor file's hash.
pub fn load(path: &Path) -> Result<Loaded, CheckpointError> {
    let (meta, config) = sidecar(path)?;
    let file = path.parent().unwrap_or(Path::new(".")).join(&meta.tensors);
    let bytes = std::fs::read(&file).map_err(io(&file))?;
    let hash = fowm_catalog::hash::bytes_hash(&bytes);
    if hash != meta.content_hash {
        return Err(bad(
            &file,
            format!(
                "its hash is {hash}, the sidecar says {}: the file was changed or damaged",
                meta.content_hash
            ),
        ));
    }
    let tensors = Tensor::read_safetensors(&file)
        .map_err(|e| bad(&file, e))?
        .into_iter()
        .collect();
    Ok(Loaded {
        meta,
        config,
        tensors,
        path: path.to_path_buf(),
    })
}

/// The sidecars in `dir`, by step.
pub fn list(dir: &Path) -> Result<Vec<(u64, PathBuf)>, CheckpointError> {
    let mut out = Vec::new();
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(io(dir)(e)),
    };
    for e in rd {
        let e = e.map_err(io(dir))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(step) = name
            .strip_prefix("step-")
            .and_then(|n| n.strip_suffix(".json"))
            .and_then(|n| n.parse::<u64>().ok())
        {
            out.push((step, e.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Resolves what a user names as a checkpoint: a sidecar file, a run directory (its latest
/// checkpoint), or a run directory with `@STEP`.
pub fn resolve(spec: &str) -> Result<PathBuf, CheckpointError> {
    let (base, step) = match spec.rsplit_once('@') {
        Some((b, s)) if s.parse::<u64>().is_ok() => (b, s.parse::<u64>().ok()),
        _ => (spec, None),
    };
    let p = Path::new(base);
    if p.is_file() {
        return Ok(p.to_path_buf());
    }
    let dir = if p.join("checkpoints").is_dir() {
        p.join("checkpoints")
    } else {
        p.to_path_buf()
    };
    let all = list(&dir)?;
    let found = match step {
        Some(s) => all.into_iter().find(|(k, _)| *k == s),
        None => all.into_iter().last(),
    };
    found.map(|(_, p)| p).ok_or_else(|| {
        bad(
            p,
            match step {
                Some(s) => format!("no checkpoint at step {s}"),
                None => "no checkpoint here (expected a run directory or a step-*.json)".into(),
            },
        )
    })
}

/// The checkpoint a user names by run: a run directory or checkpoint file (then as
/// [`resolve`]), or else a run's name in `catalog`; `step` picks one (default: the latest).
pub fn lookup(
    catalog: &fowm_catalog::Catalog,
    run: &str,
    step: Option<u64>,
) -> Result<PathBuf, CheckpointError> {
    if Path::new(run).is_dir() || Path::new(run).is_file() {
        let spec = match step {
            Some(s) => format!("{run}@{s}"),
            None => run.to_string(),
        };
        return resolve(&spec);
    }
    let cks = catalog
        .checkpoints(run)
        .map_err(|source| CheckpointError::Catalog {
            run: run.to_string(),
            source: Box::new(source),
        })?;
    let ck = match step {
        Some(s) => cks.iter().find(|c| c.step == s),
        None => cks.last(),
    };
    ck.map(|c| PathBuf::from(&c.path))
        .ok_or_else(|| CheckpointError::NotInCatalog {
            run: run.to_string(),
            step,
            steps: cks.iter().map(|c| c.step).collect(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn meta(step: u64) -> CheckpointMeta {
        CheckpointMeta {
            format: FORMAT.into(),
            run: "r".into(),
            step,
            trials: 0,
            layout: Layout {
                cameras: vec![],
                image_size: 64,
                state_dim: 8,
                env_dim: 0,
                action_dim: 2,
                state_shift: vec![],
                state_scale: vec![],
            },
            config: toml::to_string(&TrainConfig::resolve("cpu-state", &[]).unwrap()).unwrap(),
            tensors: String::new(),
            content_hash: String::new(),
            saved_at: "now".into(),
        }
    }

    #[test]
    fn checkpoints_round_trip_resolve_and_refuse_damage() {
        let dir = tempfile::tempdir().unwrap();
        let t = Tensor::randn([3, 2], (Kind::Float, Device::Cpu));
        for step in [10, 20] {
            save(dir.path(), &meta(step), &[("w".into(), t.shallow_clone())]).unwrap();
        }
        let latest = resolve(dir.path().to_str().unwrap()).unwrap();
        assert!(latest.ends_with("step-00000020.json"));
        let at = resolve(&format!("{}@10", dir.path().display())).unwrap();
        let l = load(&at).unwrap();
        assert_eq!(l.meta.step, 10);
        assert!(l.tensors["w"].equal(&t));
        assert!(resolve(&format!("{}@30", dir.path().display())).is_err());

        let file = dir.path().join("step-00000010.safetensors");
        let mut bytes = std::fs::read(&file).unwrap();
        let n = bytes.len();
        bytes[n - 1] ^= 1;
        std::fs::write(&file, bytes).unwrap();
        let e = load(&at).unwrap_err().to_string();
        assert!(e.contains("changed or damaged"), "{e}");
    }
}
