//! Import: the episodes of an existing LeRobot v3 dataset become catalogued episode files, so
//! data recorded with other tools can be queried, exported and trained on like our own. Image
//! features keep their exact pixels (PNG stays PNG); video features are decoded at each row's
//! time, as LeRobot's loader finds frames (within its 1e-4 s), and written as JPEG like recorded
//! frames. Numbers keep their exact values, and the task string, the feature names and where
//! each episode came from go into the metadata's `extra`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use serde::Serialize;

use fowm_catalog::hash::file_hash;
use fowm_catalog::{Catalog, IngestItem, IngestOptions};
use fowm_record::episode::{now_ns, EpisodeWriter};
use fowm_schemas::{
    CameraSpec, EpisodeId, EpisodeMeta, EpisodeStatus, LabelProvenance, Source, Timestamp,
};

use crate::lerobot::dataset::{Column, Dataset, DatasetEpisode, VideoPlace};
use crate::ConvertError;

/// What the imported episodes are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportOptions {
    /// Where their actions came from.
    pub source: Source,
    /// Catalog task name.
    pub task: String,
    /// Catalog variant.
    pub variant: String,
    /// Who recorded them, when known.
    pub operator: Option<String>,
}

/// One imported episode.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImportedEpisode {
    /// Its `episode_index` in the dataset.
    pub dataset_index: u64,
    /// The catalog id it got.
    pub id: String,
    /// Rows (control steps).
    pub frames: u64,
}

/// The outcome of an import.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImportReport {
    /// The dataset read.
    pub dataset: PathBuf,
    /// Episodes catalogued, in dataset order.
    pub episodes: Vec<ImportedEpisode>,
    /// Dataset features that have no place in an episode file and were not imported.
    pub ignored_features: Vec<String>,
    /// Wall time, seconds.
    pub seconds: f64,
}

const DETECTOR: &str = "lerobot-import";

/// Imports every episode of the dataset at `dir` into `catalog` (files under its episodes
/// folder). The dataset must pass [`check`](crate::lerobot::check::check) first. All episodes are
/// checked before the first file is written; the catalog rows are
/// added in one transaction at the end, so a failure leaves the catalog as it was (files
/// already written are removed).
pub fn import(
    catalog: &mut Catalog,
    dir: &Path,
    opts: &ImportOptions,
) -> Result<ImportReport, ConvertError> {
    import_with_progress(catalog, dir, opts, &mut |_, _| {})
}

/// [`import`], calling `progress(done, total)` after each episode file is written (`total` as
/// `meta/info.json` counts them).
pub fn import_with_progress(
    catalog: &mut Catalog,
    dir: &Path,
    opts: &ImportOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<ImportReport, ConvertError> {
    let started = Instant::now();
    // The same validator as `fowm convert check`: a dataset it rejects is not imported, so a
    // broken one fails here, naming what is wrong, and not later at export or training.
    let checked = crate::lerobot::check::check(dir)?;
    if !checked.ok() {
        let n = checked.violations.len();
        let first: Vec<String> = checked
            .violations
            .iter()
            .take(5)
            .map(|v| v.to_string())
            .collect();
        return Err(ConvertError::dataset(
            dir,
            format!(
                "it breaks {n} rule(s) of the LeRobot v3.0 format, so nothing was imported \
                 (`fowm convert check {}` lists them): {}{}",
                dir.display(),
                first.join("; "),
                if n > first.len() { "; …" } else { "" }
            ),
        ));
    }
    let ds = Dataset::open(dir)?;
    let videos = VideoFrames::open(&ds)?;
    for (name, what) in [("observation.state", "state"), ("action", "actions")] {
        match ds.feature(name) {
            Some(f) if f.shape.len() == 1 && f.dtype.starts_with("float") => {}
            Some(f) => {
                return Err(ConvertError::dataset(
                    dir,
                    format!(
                        "{name} is {} {:?}; a float vector is needed",
                        f.dtype, f.shape
                    ),
                ))
            }
            None => {
                return Err(ConvertError::dataset(
                    dir,
                    format!("it has no {name} feature: episodes need {what}"),
                ))
            }
        }
    }
    let cameras: Vec<(String, String)> = ds
        .features
        .iter()
        .filter(|f| f.dtype == "image" || f.dtype == "video")
        .map(|f| {
            let cam = f
                .name
                .strip_prefix("observation.images.")
                .or_else(|| f.name.strip_prefix("observation."))
                .unwrap_or(&f.name);
            (f.name.clone(), cam.replace('.', "_"))
        })
        .collect();
    let known = [
        "observation.state",
        "action",
        "next.reward",
        "next.done",
        "next.success",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ];
    let ignored: Vec<String> = ds
        .features
        .iter()
        .filter(|f| f.dtype != "image" && f.dtype != "video" && !known.contains(&f.name.as_str()))
        .map(|f| f.name.clone())
        .collect();
    let has_reward = ds.feature("next.reward").is_some();
    let state_names = ds
        .feature("observation.state")
        .and_then(|f| f.names.clone());
    let action_names = ds.feature("action").and_then(|f| f.names.clone());

    let episodes_dir = catalog.episodes_dir().to_path_buf();
    let mut written: Vec<PathBuf> = Vec::new();
    let mut items = Vec::new();
    let total = ds.info["total_episodes"].as_u64().unwrap_or(0);
    let mut report = Vec::new();
    let result = ds.for_each_episode(&mut |ep| {
        let id = EpisodeId::generate();
        let file = format!("{id}.mcap");
        let path = episodes_dir.join(&file);
        let meta = write_episode(
            &ds,
            &ep,
            &videos,
            &cameras,
            &path,
            &id,
            opts,
            has_reward,
            &state_names,
            &action_names,
            &file,
        )
        .inspect_err(|_| {
            let _ = std::fs::remove_file(&path);
        })?;
        written.push(path);
        report.push(ImportedEpisode {
            dataset_index: ep.index,
            id: id.to_string(),
            frames: ep.rows as u64,
        });
        items.push(IngestItem {
            origin: format!("{} episode {}", dir.display(), ep.index),
            meta,
        });
        progress(items.len() as u64, total);
        Ok(())
    });
    let result = result.and_then(|_| {
        if items.is_empty() {
            return Err(ConvertError::dataset(dir, "it holds no episodes"));
        }
        catalog
            .add(std::mem::take(&mut items), &IngestOptions::default())
            .map_err(ConvertError::from)
    });
    if let Err(e) = result {
        for p in &written {
            let _ = std::fs::remove_file(p);
        }
        return Err(e);
    }
    Ok(ImportReport {
        dataset: dir.to_path_buf(),
        episodes: report,
        ignored_features: ignored,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// One camera's frames for an episode's rows: as stored (PNG or JPEG image cells), or decoded
/// from a video feature (RGB, written as JPEG).
enum CameraRows<'a> {
    Encoded(&'a Vec<Vec<u8>>),
    Rgb {
        frames: Vec<Vec<u8>>,
        width: usize,
        height: usize,
    },
}

/// A dataset's video features: where each episode's frames are, and each MP4's frame times
/// (read once per file, with ffprobe).
struct VideoFrames {
    places: BTreeMap<u64, BTreeMap<String, VideoPlace>>,
    times: std::cell::RefCell<BTreeMap<PathBuf, Rc<Vec<f64>>>>,
}

impl VideoFrames {
    /// The video features of `ds`. Their files have passed the validator (rule 10: each one
    /// readable, of a codec ffmpeg knows, with a frame for every row).
    fn open(ds: &Dataset) -> Result<Self, ConvertError> {
        Ok(VideoFrames {
            places: ds.video_places()?,
            times: Default::default(),
        })
    }

    /// Episode `episode`'s frames of `feature` at its rows' `timestamps`, as LeRobot finds them
    /// (`from_timestamp + timestamp`, within its tolerance).
    fn episode(
        &self,
        episode: u64,
        feature: &str,
        timestamps: &[f64],
        width: usize,
        height: usize,
    ) -> Result<Vec<Vec<u8>>, ConvertError> {
        let place = self
            .places
            .get(&episode)
            .and_then(|m| m.get(feature))
            .ok_or_else(|| {
                ConvertError::video(
                    feature,
                    format!("episode {episode} has no videos/{feature}/* entry in meta/episodes"),
                )
            })?;
        let times = {
            let mut cache = self.times.borrow_mut();
            match cache.get(&place.file) {
                Some(t) => t.clone(),
                None => {
                    let t = Rc::new(crate::video::frame_times(&place.file)?);
                    cache.insert(place.file.clone(), t.clone());
                    t
                }
            }
        };
        let wanted: Vec<f64> = timestamps
            .iter()
            .map(|t| place.from_timestamp + t)
            .collect();
        crate::video::frames_at(&place.file, &times, &wanted, width, height).map_err(|e| match e {
            ConvertError::Video { path, why } => ConvertError::Video {
                path,
                why: format!("episode {episode} ({feature}): {why}"),
            },
            other => other,
        })
    }
}

fn floats(ep: &DatasetEpisode, name: &str) -> Option<(Vec<f64>, usize)> {
    match ep.columns.get(name) {
        Some(Column::Float { values, dim }) => Some((values.clone(), *dim)),
        Some(Column::Bool(v)) => Some((v.iter().map(|&b| f64::from(u8::from(b))).collect(), 1)),
        _ => None,
    }
}

#[allow(clippy::too_many_arguments)]
fn write_episode(
    ds: &Dataset,
    ep: &DatasetEpisode,
    videos: &VideoFrames,
    cameras: &[(String, String)],
    path: &Path,
    id: &EpisodeId,
    opts: &ImportOptions,
    has_reward: bool,
    state_names: &Option<Vec<String>>,
    action_names: &Option<Vec<String>>,
    file: &str,
) -> Result<EpisodeMeta, ConvertError> {
    let bad = |why: String| ConvertError::dataset(&ds.root, format!("episode {}: {why}", ep.index));
    let (state, sd) =
        floats(ep, "observation.state").ok_or_else(|| bad("no observation.state values".into()))?;
    let (action, ad) = floats(ep, "action").ok_or_else(|| bad("no action values".into()))?;
    // The environment state, when the dataset has one, is kept as ours is recorded.
    let env = floats(ep, crate::lerobot::export::ENV_KEY);
    let env_names: Vec<String> = match (&env, ds.feature(crate::lerobot::export::ENV_KEY)) {
        (Some((_, d)), Some(f)) if f.names.as_ref().is_some_and(|n| n.len() == *d) => {
            f.names.clone().expect("checked")
        }
        (Some((_, d)), _) => (0..*d).map(|i| format!("env_{i}")).collect(),
        (None, _) => Vec::new(),
    };
    let env_refs: Vec<&str> = env_names.iter().map(String::as_str).collect();
    let reward = floats(ep, "next.reward").map(|v| v.0);
    let success = floats(ep, "next.success").map(|v| v.0);
    let n = ep.rows;
    let no_env = Vec::new();
    let (env_values, env_dim) = env.as_ref().map_or((&no_env, 1), |(v, d)| (v, *d));
    for (what, v, dim) in [
        ("observation.state", &state, sd),
        ("action", &action, ad),
        (crate::lerobot::export::ENV_KEY, env_values, env_dim),
    ] {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(bad(format!(
                "{what} at frame {} (t = {:.3} s) is {}",
                i / dim,
                (i / dim) as f64 / ds.fps as f64,
                v[i]
            )));
        }
    }
    let mut images: Vec<CameraRows> = Vec::new();
    let mut specs = Vec::new();
    for (feature, cam) in cameras {
        let def = ds.feature(feature).expect("listed");
        let shape = &def.shape;
        if def.dtype == "video" {
            let (h, w) = match shape[..] {
                [h, w, 3] => (h, w),
                _ => return Err(bad(format!("{feature} has shape {shape:?}, not [H, W, 3]"))),
            };
            let times = match ep.columns.get("timestamp") {
                Some(Column::Float { values, dim: 1 }) => values.clone(),
                _ => return Err(bad("no timestamp column".into())),
            };
            images.push(CameraRows::Rgb {
                frames: videos.episode(ep.index, feature, &times, w, h)?,
                width: w,
                height: h,
            });
        } else {
            match ep.columns.get(feature) {
                Some(Column::Image(v)) => images.push(CameraRows::Encoded(v)),
                _ => return Err(bad(format!("{feature} holds no images"))),
            }
        }
        specs.push(CameraSpec {
            name: cam.clone(),
            width: shape.get(1).map(|&w| w as u32),
            height: shape.first().map(|&h| h as u32),
            device: Some("lerobot".into()),
        });
    }
    let t0 = now_ns();
    let dt = 1e9 / ds.fps as f64;
    let at = |k: usize| t0 + (k as f64 * dt).round() as u64;
    let started_at = Timestamp::now();
    let mut extra = serde_json::Map::new();
    extra.insert(
        "lerobot_source".into(),
        ds.root.display().to_string().into(),
    );
    extra.insert("lerobot_episode_index".into(), ep.index.into());
    extra.insert("lerobot_task".into(), ep.task.clone().into());
    if let Some(n) = state_names {
        extra.insert("state_names".into(), serde_json::json!(n));
    }
    if let Some(n) = action_names {
        extra.insert("action_names".into(), serde_json::json!(n));
    }
    if !has_reward {
        extra.insert(
            "imported_without".into(),
            serde_json::json!(["next.reward"]),
        );
    }
    let mut meta = EpisodeMeta {
        id: Some(id.clone()),
        robot: ds.info["robot_type"].as_str().map(String::from),
        cameras: specs.clone(),
        operator: opts.operator.clone(),
        notes: Some(format!(
            "imported from the LeRobot dataset {}, episode {}",
            ds.root.display(),
            ep.index
        )),
        started_at,
        extra,
        ..EpisodeMeta::new(
            opts.task.clone(),
            opts.source,
            opts.variant.clone(),
            ds.fps as f64,
            file.to_string(),
        )
    };
    meta.validate().map_err(|e| bad(format!("metadata: {e}")))?;
    let config = serde_json::json!({"imported_from": ds.root.display().to_string(), "episode_index": ep.index, "info": ds.info});
    let werr = |e: fowm_record::episode::EpisodeError| ConvertError::Episode {
        id: id.to_string(),
        source: e,
    };
    let mut w = EpisodeWriter::create(path, &meta, &specs, &config).map_err(werr)?;
    w.event("start", "imported", at(0)).map_err(werr)?;
    let mut ret = 0.0f64;
    for k in 0..n {
        let t = at(k);
        for (spec, imgs) in specs.iter().zip(&images) {
            match imgs {
                CameraRows::Encoded(rows) => {
                    let bytes = &rows[k];
                    let format = if bytes.starts_with(b"\x89PNG") {
                        "png"
                    } else {
                        "jpeg"
                    };
                    w.encoded_image(&spec.name, format, bytes.clone(), t, t)
                        .map_err(werr)?;
                }
                CameraRows::Rgb {
                    frames,
                    width,
                    height,
                } => w
                    .rgb_image(&spec.name, *width, *height, &frames[k], t, t)
                    .map_err(werr)?,
            }
        }
        let s: Vec<f32> = state[k * sd..(k + 1) * sd]
            .iter()
            .map(|&v| v as f32)
            .collect();
        w.state_vector(k as u64, &s, t).map_err(werr)?;
        if let Some((v, d)) = &env {
            let e: Vec<f32> = v[k * d..(k + 1) * d].iter().map(|&x| x as f32).collect();
            w.environment(k as u64, &env_refs, &e, DETECTOR, 1, t)
                .map_err(werr)?;
        }
        let a: Vec<f32> = action[k * ad..(k + 1) * ad]
            .iter()
            .map(|&v| v as f32)
            .collect();
        w.action(k as u64, &a, false, false, t).map_err(werr)?;
        let r = reward.as_ref().map_or(0.0, |r| r[k] as f32);
        let ok = success.as_ref().is_some_and(|s| s[k] != 0.0);
        ret += r as f64;
        // The reward and success of what action k led to belong to observation k + 1, which
        // the dataset only shows as the next row (and never for the last one).
        w.given_reward(k as u64 + 1, r, ok, DETECTOR, at(k + 1))
            .map_err(werr)?;
        if k % 64 == 63 {
            w.flush().map_err(werr)?;
        }
    }
    let final_success = success
        .as_ref()
        .and_then(|s| s.last())
        .is_some_and(|&v| v != 0.0);
    w.event("end", "imported", at(n)).map_err(werr)?;
    meta.status = EpisodeStatus::Complete;
    meta.success = Some(final_success);
    meta.return_ = Some(ret);
    meta.length = n as u64;
    meta.ended_at = Some(Timestamp::now());
    meta.label = Some(LabelProvenance::Detector {
        name: DETECTOR.into(),
        version: "1".into(),
    });
    w.finish(&meta).map_err(werr)?;
    meta.content_hash = Some(file_hash(path)?);
    Ok(meta)
}
