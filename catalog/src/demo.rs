//! Generated episodes for walk-throughs and tests: plausible metadata for the paper's tasks and
//! small placeholder episode files, so the catalog can be explored before anything is recorded.

use std::path::{Path, PathBuf};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use fowm_schemas::{CameraSpec, EpisodeMeta, EpisodeStatus, LabelProvenance, Source, Timestamp};

use crate::{CatalogError, Home, Result};

/// Writes `n` placeholder episode files under `home`'s episodes folder (`demo/<seed>-<i>.ep`) and
/// one metadata file per episode into `out`, returning the metadata paths. The same seed writes
/// the same bytes.
pub fn write_demo_data(home: &Home, out: &Path, n: u64, seed: u64) -> Result<Vec<PathBuf>> {
    let ep_dir = crate::home::normalize(&home.episodes_dir().join("demo"));
    for d in [&ep_dir, &out.to_path_buf()] {
        std::fs::create_dir_all(d).map_err(|e| CatalogError::io(d, e))?;
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let mut written = Vec::with_capacity(n as usize);
    let t0 = 1_780_000_000_000_000i64; // 2026-05-28
    for i in 0..n {
        let task = ["reach", "pick", "kitchen"][rng.random_range(0..3)];
        let roll = rng.random_range(0..100);
        let (source, policy) = match roll {
            0..50 => (Source::Bc, Some("scripted:noise=0.3".to_string())),
            50..75 => (Source::Teleop, None),
            75..90 => (Source::Scripted, Some("explore".to_string())),
            _ => (Source::Rl, Some("planner".to_string())),
        };
        let variant = if rng.random_bool(0.8) {
            "base"
        } else {
            "distractor"
        };
        let fps = 10.0;
        let length = rng.random_range(30..100u64);
        let success = match source {
            Source::Scripted => rng.random_bool(0.1),
            Source::Teleop => rng.random_bool(0.9),
            _ => rng.random_bool(0.5),
        };
        let start = t0 + (i as i64) * 300_000_000 + rng.random_range(0..60_000_000);
        let file = ep_dir.join(format!("{seed}-{i:05}.ep"));
        let body = format!(
            "fowm demo placeholder episode {i} (seed {seed}): {task} {source} {variant} \
             length {length} success {success}\n"
        );
        std::fs::write(&file, body).map_err(|e| CatalogError::io(&file, e))?;
        let meta = EpisodeMeta {
            robot: Some("sim-xarm7".into()),
            cameras: vec![CameraSpec {
                name: "front".into(),
                width: Some(84),
                height: Some(84),
                device: Some("sim".into()),
            }],
            operator: (source == Source::Teleop).then(|| ["ann", "bo"][(i % 2) as usize].into()),
            policy,
            seed: Some(seed * 1_000_000 + i),
            started_at: Timestamp::from_unix_micros(start).expect("in range"),
            ended_at: Timestamp::from_unix_micros(start + (length as f64 / fps * 1e6) as i64),
            status: EpisodeStatus::Complete,
            success: Some(success),
            return_: Some(if success {
                rng.random_range(5.0..30.0f64).round()
            } else {
                0.0
            }),
            length,
            label: Some(if source == Source::Teleop {
                LabelProvenance::Human {
                    operator: None,
                    at: None,
                }
            } else {
                LabelProvenance::Detector {
                    name: format!("{task}-detector"),
                    version: "0.1.0".into(),
                }
            }),
            ..EpisodeMeta::new(task, source, variant, fps, file.to_string_lossy())
        };
        let meta_path = out.join(format!("{seed}-{i:05}.json"));
        let json = serde_json::to_string_pretty(&meta).expect("metadata serialises");
        std::fs::write(&meta_path, json).map_err(|e| CatalogError::io(&meta_path, e))?;
        written.push(meta_path);
    }
    Ok(written)
}
