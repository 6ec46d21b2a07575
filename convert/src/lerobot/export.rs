//! Export: a catalog selection becomes a LeRobot v3.0 dataset. One row per control step (action k
//! with the frames and state observed before it, and the reward, success and done of what
//! followed), images as embedded PNG `image` features at the training size, one row group per
//! episode, per-episode and global statistics with every quantile, and a manifest that lets a
//! later export of the same, grown selection append only the new episodes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use arrow_array::builder::{
    BinaryBuilder, Float64Builder, Int64Builder, ListBuilder, StringBuilder,
};
use arrow_array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array,
    RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Schema};
use serde::{Deserialize, Serialize};

use fowm_catalog::Catalog;

use crate::image::encode_png;
use crate::lerobot::layout::{self, chunk_file};
use crate::lerobot::parquet_io::{write_file, ParquetOut};
use crate::selection::{in_order, Member, Resolved, Selection};
use crate::stats::Stats;
use crate::steps::{EpisodeSteps, StepOptions};
use crate::video::{VideoEncoder, VideoOptions};
use crate::ConvertError;

/// How to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// The dataset folder (the one that will hold `meta/`).
    pub out: PathBuf,
    /// Square image side (84 or 224 for the learner; any size up to the recorded one works).
    pub image_size: usize,
    /// Cameras to export, in this order; `None` for every camera of the first episode.
    pub cameras: Option<Vec<String>>,
    /// The dataset's fps; it must equal the episodes' control rate (rows are control steps).
    pub fps: Option<u32>,
    /// Leave out damaged episodes (listed in the report) instead of failing.
    pub skip_bad: bool,
    /// Episodes converted at once.
    pub threads: usize,
    /// Fast PNG compression (larger files, same pixels).
    pub fast_png: bool,
    /// Write cameras as video features with these settings instead of PNG images.
    pub video: Option<VideoOptions>,
}

impl ExportOptions {
    /// Defaults for `out`: 84-pixel images, all cameras, the episodes' rate, fail on bad input,
    /// one thread per core.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        ExportOptions {
            out: out.into(),
            image_size: 84,
            cameras: None,
            fps: None,
            skip_bad: false,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            fast_png: true,
            video: None,
        }
    }
}

/// One episode written.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportedEpisode {
    /// Catalog id.
    pub id: String,
    /// Its `episode_index` in the dataset.
    pub episode_index: u64,
    /// Rows written.
    pub frames: u64,
    /// The largest gap between an action and the frame or state paired with it, ms.
    pub worst_alignment_ms: f64,
}

/// An episode left out under `skip_bad`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SkippedEpisode {
    /// Catalog id.
    pub id: String,
    /// Why.
    pub error: String,
}

/// What happened to the dataset folder.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ExportMode {
    /// A new dataset.
    New,
    /// New episodes appended; `kept` were already there.
    Appended {
        /// Episodes kept from the earlier export.
        kept: usize,
    },
    /// Written again from scratch, for `reason`.
    Rewritten {
        /// Why the earlier export could not be extended.
        reason: String,
    },
    /// Nothing to do: the dataset already holds exactly this selection.
    UpToDate,
}

/// The outcome of an export.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportReport {
    /// The dataset folder.
    pub out: PathBuf,
    /// What happened.
    pub mode: ExportMode,
    /// Episodes written by this call.
    pub exported: Vec<ExportedEpisode>,
    /// Episodes left out.
    pub skipped: Vec<SkippedEpisode>,
    /// Episodes in the dataset now.
    pub total_episodes: u64,
    /// Rows in the dataset now.
    pub total_frames: u64,
    /// Rows written by this call.
    pub frames_written: u64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// One episode as the manifest keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct ManifestEpisode {
    pub id: String,
    pub length: u64,
    pub from: u64,
    pub data_file: u64,
    pub task_index: u64,
    pub worst_alignment_ms: f64,
    pub stats: BTreeMap<String, Stats>,
    /// Where its frames are in the video files (video exports only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<EpisodeVideo>,
}

/// An episode's place in the video files: every camera's frames are in file `file` of that
/// camera, from frame `from_frame` on (the cameras' files roll over together).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct EpisodeVideo {
    pub file: u64,
    pub from_frame: u64,
}

/// What an export wrote, beside the dataset (`meta/fowm_export.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Manifest {
    pub format: u32,
    pub selection: String,
    pub content_hash: String,
    /// Every member considered so far, with its hash, in order (exported or skipped).
    pub members: Vec<(String, Option<String>)>,
    pub skipped: Vec<String>,
    pub image_size: usize,
    pub cameras: Vec<String>,
    pub fps: u32,
    pub state_dim: usize,
    pub action_dim: usize,
    pub state_names: Option<Vec<String>>,
    /// The environment state's names (`observation.environment_state`); empty: the dataset has
    /// none. The first episode decides, so an export never changes its features on append.
    #[serde(default)]
    pub env_names: Vec<String>,
    pub action_names: Option<Vec<String>>,
    pub robot_type: Option<String>,
    pub tasks: Vec<String>,
    pub data_files: u64,
    pub episodes: Vec<ManifestEpisode>,
    /// The video settings; none for an export with PNG image features.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<VideoOptions>,
    /// Video files made per camera so far.
    #[serde(default)]
    pub video_files: u64,
}

const MANIFEST_FORMAT: u32 = 1;

impl Manifest {
    fn total_frames(&self) -> u64 {
        self.episodes.iter().map(|e| e.length).sum()
    }

    /// Feature name, dtype, shape and names, in column order.
    fn features(&self) -> Vec<(String, &'static str, Vec<usize>, serde_json::Value)> {
        let names = |n: &Option<Vec<String>>| {
            n.as_ref()
                .map_or(serde_json::Value::Null, |v| serde_json::json!(v))
        };
        let mut f = vec![(
            "observation.state".into(),
            "float32",
            vec![self.state_dim],
            names(&self.state_names),
        )];
        if !self.env_names.is_empty() {
            f.push((
                ENV_KEY.into(),
                "float32",
                vec![self.env_names.len()],
                serde_json::json!(self.env_names),
            ));
        }
        f.extend([
            (
                "action".into(),
                "float32",
                vec![self.action_dim],
                names(&self.action_names),
            ),
            (
                "next.reward".into(),
                "float32",
                vec![1],
                serde_json::Value::Null,
            ),
            ("next.done".into(), "bool", vec![1], serde_json::Value::Null),
            (
                "next.success".into(),
                "bool",
                vec![1],
                serde_json::Value::Null,
            ),
        ]);
        let kind = if self.video.is_some() {
            "video"
        } else {
            "image"
        };
        for c in &self.cameras {
            f.push((
                image_key(c),
                kind,
                vec![self.image_size, self.image_size, 3],
                serde_json::json!(["height", "width", "channels"]),
            ));
        }
        for (n, d) in layout::DEFAULT_FEATURES {
            f.push((n.into(), d, vec![1], serde_json::Value::Null));
        }
        f
    }
}

/// The feature of the detectors' environment state, as LeRobot names it.
pub const ENV_KEY: &str = "observation.environment_state";

/// `observation.images.<camera>`.
pub fn image_key(camera: &str) -> String {
    format!("observation.images.{camera}")
}

/// The state and action names of episodes fowm recorded (imported ones carry their own in
/// `extra`).
fn names_for(m: &Member, key: &str, dim: usize) -> Option<Vec<String>> {
    if let Some(v) = m.meta.extra.get(key).and_then(|v| v.as_array()) {
        let names: Vec<String> = v
            .iter()
            .filter_map(|x| x.as_str().map(String::from))
            .collect();
        return (names.len() == dim).then_some(names);
    }
    if m.meta.extra.contains_key("lerobot_source") {
        return None;
    }
    let fixed: &[&str] = match (key, dim) {
        ("state_names", 8) => &[
            "x_mm",
            "y_mm",
            "z_mm",
            "roll_rad",
            "pitch_rad",
            "yaw_rad",
            "gripper_mm",
            "gripper_stuck",
        ],
        ("action_names", 2) => &["dx", "dy"],
        ("action_names", 4) => &["dx", "dy", "dz", "gripper"],
        _ => return None,
    };
    Some(fixed.iter().map(|s| s.to_string()).collect())
}

/// The task string an episode's rows carry: the imported dataset's own, else `task:variant`.
fn task_string(m: &Member) -> String {
    m.meta
        .extra
        .get("lerobot_task")
        .and_then(|v| v.as_str())
        .map(String::from)
        .unwrap_or_else(|| format!("{}:{}", m.meta.task, m.meta.variant))
}

/// One episode ready to write: everything but the position-dependent columns.
struct Prepared {
    steps: EpisodeSteps,
    /// Per camera, each row's PNG (image exports).
    pngs: Vec<Vec<Vec<u8>>>,
    /// Per camera, every row's RGB pixels back to back (video exports).
    raw: Vec<Vec<u8>>,
    image_stats: Vec<Stats>,
}

fn prepare(m: &Member, opts: &ExportOptions) -> Result<Prepared, ConvertError> {
    let mut steps = m.read_steps(&StepOptions {
        image_size: Some(opts.image_size),
        cameras: opts.cameras.clone(),
    })?;
    let rows = steps.steps();
    let n = steps.image_bytes();
    let mut pngs = Vec::with_capacity(steps.cameras.len());
    let mut image_stats = Vec::new();
    for imgs in &steps.images {
        image_stats.push(Stats::of_images(&imgs[..rows * n], rows));
    }
    if opts.video.is_some() {
        let raw = std::mem::take(&mut steps.images)
            .into_iter()
            .map(|mut imgs| {
                imgs.truncate(rows * n);
                imgs
            })
            .collect();
        return Ok(Prepared {
            steps,
            pngs,
            raw,
            image_stats,
        });
    }
    for c in 0..steps.images.len() {
        pngs.push(
            (0..rows)
                .map(|k| {
                    encode_png(
                        steps.image(c, k),
                        steps.image_size,
                        steps.image_size,
                        opts.fast_png,
                    )
                })
                .collect(),
        );
    }
    steps.images = Vec::new();
    Ok(Prepared {
        steps,
        pngs,
        raw: Vec::new(),
        image_stats,
    })
}

/// Exports `selection` from `catalog` into `opts.out`. `progress(done, total)` is called after
/// each episode.
pub fn export(
    catalog: &Catalog,
    selection: &Selection,
    opts: &ExportOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ExportReport, ConvertError> {
    let started = Instant::now();
    if opts.image_size == 0 {
        return Err(ConvertError::Options(
            "the image size must be positive".into(),
        ));
    }
    if let Some(v) = &opts.video {
        v.validate(opts.image_size, opts.image_size)?;
    }
    let resolved = selection.resolve(catalog)?;
    let fps = dataset_fps(&resolved, opts.fps)?;
    let members: Vec<(String, Option<String>)> = resolved
        .members
        .iter()
        .map(|m| (m.id.clone(), m.expected_hash.clone()))
        .collect();

    let previous = read_manifest(&opts.out)?;
    let (mode, mut manifest, todo_from) = match previous {
        None => {
            if opts.out.exists()
                && std::fs::read_dir(&opts.out)
                    .map_err(|e| ConvertError::io(&opts.out, e))?
                    .next()
                    .is_some()
            {
                return Err(ConvertError::Options(format!(
                    "{} exists and is not a dataset fowm exported; choose an empty or new folder",
                    opts.out.display()
                )));
            }
            (ExportMode::New, None, 0)
        }
        Some(prev) => match extendable(&prev, &members, opts, fps, &resolved) {
            Ok(kept) if kept == members.len() => {
                return Ok(ExportReport {
                    out: opts.out.clone(),
                    mode: ExportMode::UpToDate,
                    exported: Vec::new(),
                    skipped: Vec::new(),
                    total_episodes: prev.episodes.len() as u64,
                    total_frames: prev.total_frames(),
                    frames_written: 0,
                    seconds: started.elapsed().as_secs_f64(),
                })
            }
            Ok(kept) => (
                ExportMode::Appended {
                    kept: prev.episodes.len(),
                },
                Some(prev),
                kept,
            ),
            Err(reason) => (ExportMode::Rewritten { reason }, None, 0),
        },
    };
    let appending = manifest.is_some();
    let target = if appending {
        opts.out.clone()
    } else {
        staging(&opts.out)
    };
    if !appending && target.exists() {
        std::fs::remove_dir_all(&target).map_err(|e| ConvertError::io(&target, e))?;
    }

    let todo = &resolved.members[todo_from..];
    let mut written_files: Vec<PathBuf> = Vec::new();
    let result = write_episodes(
        &target,
        todo,
        &resolved,
        opts,
        fps,
        &mut manifest,
        &mut written_files,
        progress,
    );
    let (exported, skipped) = match result {
        Ok(v) => v,
        Err(e) => {
            if appending {
                for f in &written_files {
                    let _ = std::fs::remove_file(f);
                }
            } else {
                let _ = std::fs::remove_dir_all(&target);
            }
            return Err(e);
        }
    };
    let Some(mut manifest) = manifest else {
        return Err(ConvertError::Options(format!(
            "no episode of {selection} could be exported ({} skipped as damaged)",
            skipped.len()
        )));
    };
    manifest.members = members;
    manifest.content_hash = resolved.content_hash.clone();
    manifest
        .skipped
        .extend(skipped.iter().map(|s| s.id.clone()));
    write_meta(&target, &manifest)?;
    if !appending {
        swap_into_place(&target, &opts.out)?;
    }
    let frames_written = exported.iter().map(|e: &ExportedEpisode| e.frames).sum();
    Ok(ExportReport {
        out: opts.out.clone(),
        mode,
        exported,
        skipped,
        total_episodes: manifest.episodes.len() as u64,
        total_frames: manifest.total_frames(),
        frames_written,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The one integer rate every episode shares.
fn dataset_fps(resolved: &Resolved, asked: Option<u32>) -> Result<u32, ConvertError> {
    let first = &resolved.members[0];
    for m in &resolved.members[1..] {
        if (m.meta.fps - first.meta.fps).abs() > 1e-9 {
            return Err(ConvertError::Mismatch(format!(
                "episode {} runs at {} Hz but episode {} at {} Hz; export them separately",
                m.id, m.meta.fps, first.id, first.meta.fps
            )));
        }
    }
    let rate = first.meta.fps;
    if (rate - rate.round()).abs() > 1e-6 || rate < 1.0 {
        return Err(ConvertError::Options(format!(
            "the episodes run at {rate} Hz; LeRobot needs a whole number of frames per second"
        )));
    }
    let rate = rate.round() as u32;
    match asked {
        Some(f) if f != rate => Err(ConvertError::Options(format!(
            "--fps {f} differs from the episodes' control rate of {rate} Hz: rows are control steps \
             (an action with the frames before it), so the dataset's fps must be {rate}"
        ))),
        _ => Ok(rate),
    }
}

/// How many leading members an earlier export already holds, or why it cannot be extended.
fn extendable(
    prev: &Manifest,
    members: &[(String, Option<String>)],
    opts: &ExportOptions,
    fps: u32,
    resolved: &Resolved,
) -> Result<usize, String> {
    if prev.format != MANIFEST_FORMAT {
        return Err(format!(
            "the earlier export has manifest format {}",
            prev.format
        ));
    }
    if prev.selection != resolved.selection.to_string() {
        return Err(format!(
            "the earlier export was of {}, not {}",
            prev.selection, resolved.selection
        ));
    }
    if prev.image_size != opts.image_size {
        return Err(format!(
            "the image size changed from {} to {}",
            prev.image_size, opts.image_size
        ));
    }
    if let Some(c) = &opts.cameras {
        if c != &prev.cameras {
            return Err(format!(
                "the cameras changed from {:?} to {c:?}",
                prev.cameras
            ));
        }
    }
    if prev.fps != fps {
        return Err(format!("the rate changed from {} to {fps}", prev.fps));
    }
    if prev.video != opts.video {
        let say = |v: &Option<VideoOptions>| {
            v.map_or("PNG images".to_string(), |v| {
                format!("{} video at CRF {}", v.codec, v.crf)
            })
        };
        return Err(format!(
            "the cameras were written as {}, and now as {}",
            say(&prev.video),
            say(&opts.video)
        ));
    }
    if !opts.skip_bad && !prev.skipped.is_empty() {
        return Err(format!(
            "the earlier export skipped damaged episodes ({}), and this one does not skip",
            prev.skipped.join(", ")
        ));
    }
    for (i, (id, hash)) in prev.members.iter().enumerate() {
        match members.get(i) {
            None => return Err(format!("episode {id} is no longer selected")),
            Some((nid, _)) if nid != id => {
                return Err(if members.iter().any(|(x, _)| x == id) {
                    format!("the episode order changed at position {i}")
                } else {
                    format!("episode {id} is no longer selected")
                })
            }
            Some((_, nh)) if nh != hash => return Err(format!("episode {id} changed")),
            _ => {}
        }
    }
    Ok(prev.members.len())
}

fn staging(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map_or("dataset".into(), |n| n.to_string_lossy().to_string());
    out.with_file_name(format!(".{name}.partial"))
}

fn swap_into_place(staged: &Path, out: &Path) -> Result<(), ConvertError> {
    if out.exists() {
        let old = staged.with_extension("old");
        let _ = std::fs::remove_dir_all(&old);
        std::fs::rename(out, &old).map_err(|e| ConvertError::io(out, e))?;
        std::fs::rename(staged, out).map_err(|e| ConvertError::io(out, e))?;
        std::fs::remove_dir_all(&old).map_err(|e| ConvertError::io(&old, e))?;
    } else {
        if let Some(p) = out.parent() {
            std::fs::create_dir_all(p).map_err(|e| ConvertError::io(p, e))?;
        }
        std::fs::rename(staged, out).map_err(|e| ConvertError::io(out, e))?;
    }
    Ok(())
}

pub(crate) fn read_manifest(out: &Path) -> Result<Option<Manifest>, ConvertError> {
    let p = out.join(layout::MANIFEST);
    match std::fs::read(&p) {
        Ok(b) => serde_json::from_slice(&b).map(Some).map_err(|e| {
            ConvertError::dataset(
                &p,
                format!("the export manifest is unreadable ({e}); export into a new folder"),
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ConvertError::io(p, e)),
    }
}

/// The data file being filled.
struct DataOut {
    n: u64,
    out: ParquetOut,
}

/// The video files being filled: file `n` of each camera, in camera order.
struct VideoOut {
    n: u64,
    encoders: Vec<VideoEncoder>,
}

impl VideoOut {
    /// Starts file `n` of every camera of `man`.
    fn create(dir: &Path, man: &Manifest, v: &VideoOptions, n: u64) -> Result<Self, ConvertError> {
        let (c, f) = chunk_file(n);
        let encoders = man
            .cameras
            .iter()
            .map(|cam| {
                let path = dir.join(layout::video_file(&image_key(cam), c, f));
                VideoEncoder::create(&path, man.image_size, man.image_size, man.fps, v)
            })
            .collect::<Result<_, _>>()?;
        Ok(VideoOut { n, encoders })
    }

    /// Finishes every camera's file, noting each in `written`.
    fn finish(self, written: &mut Vec<PathBuf>) -> Result<(), ConvertError> {
        for e in self.encoders {
            written.push(e.finish()?);
        }
        Ok(())
    }
}

#[allow(clippy::too_many_arguments)]
fn write_episodes(
    dir: &Path,
    todo: &[Member],
    resolved: &Resolved,
    opts: &ExportOptions,
    fps: u32,
    manifest: &mut Option<Manifest>,
    written: &mut Vec<PathBuf>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<ExportedEpisode>, Vec<SkippedEpisode>), ConvertError> {
    let mut exported = Vec::new();
    let mut skipped = Vec::new();
    let mut current: Option<DataOut> = None;
    let mut videos: Option<VideoOut> = None;
    let mut schema: Option<Arc<Schema>> = None;
    let mut reference: Option<String> = manifest
        .as_ref()
        .and_then(|m| m.episodes.first().map(|e| e.id.clone()));
    let mut done = 0;
    let work = |m: &Member| prepare(m, opts);
    in_order(todo, opts.threads, &work, &mut |m, r| {
        done += 1;
        let p = match r {
            Ok(p) => p,
            Err(e) if opts.skip_bad && e.is_bad_episode() => {
                skipped.push(SkippedEpisode {
                    id: m.id.clone(),
                    error: e.to_string(),
                });
                progress(done, todo.len());
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let man = manifest.get_or_insert_with(|| Manifest {
            format: MANIFEST_FORMAT,
            selection: resolved.selection.to_string(),
            content_hash: resolved.content_hash.clone(),
            members: Vec::new(),
            skipped: Vec::new(),
            image_size: opts.image_size,
            cameras: p.steps.cameras.clone(),
            fps,
            state_dim: p.steps.state_dim,
            action_dim: p.steps.action_dim,
            state_names: names_for(m, "state_names", p.steps.state_dim),
            env_names: p.steps.env_names.clone(),
            action_names: names_for(m, "action_names", p.steps.action_dim),
            robot_type: m.meta.robot.clone(),
            tasks: Vec::new(),
            data_files: 0,
            episodes: Vec::new(),
            video: opts.video,
            video_files: 0,
        });
        let reference_id = reference.get_or_insert_with(|| m.id.clone()).clone();
        check_same(man, &p.steps, &reference_id)?;
        let task = task_string(m);
        let task_index = match man.tasks.iter().position(|t| t == &task) {
            Some(i) => i as u64,
            None => {
                man.tasks.push(task);
                man.tasks.len() as u64 - 1
            }
        };
        let schema = schema.get_or_insert_with(|| data_schema(man)).clone();
        let episode_index = man.episodes.len() as u64;
        let from = man.total_frames();
        let (batch, stats) = episode_batch(&schema, man, &p, episode_index, from, task_index)?;
        let est = p.pngs.iter().flatten().map(|b| b.len()).sum::<usize>() + batch.num_rows() * 64;
        let roll = current.as_ref().is_some_and(|d| {
            d.out.rows() > 0 && d.out.bytes() + est > (layout::DATA_FILES_SIZE_MB as usize) << 20
        });
        if roll {
            let d = current.take().expect("checked");
            written.push(d.out.finish()?);
        }
        if current.is_none() {
            let n = man.data_files;
            let (c, f) = chunk_file(n);
            let path = dir.join(layout::data_file(c, f));
            written.push(path.with_extension("parquet.partial"));
            current = Some(DataOut {
                n,
                out: ParquetOut::create(&path, schema.clone())?,
            });
            man.data_files += 1;
        }
        let d = current.as_mut().expect("just made");
        d.out.write(&batch)?;
        let mut place = None;
        if let Some(v) = &man.video {
            let full = videos.as_ref().is_some_and(|o| {
                o.encoders[0].frames() > 0
                    && o.encoders
                        .iter()
                        .map(|e| e.bytes_written())
                        .max()
                        .unwrap_or(0)
                        > layout::VIDEO_FILES_SIZE_MB << 20
            });
            if full {
                videos.take().expect("checked").finish(written)?;
            }
            if videos.is_none() {
                videos = Some(VideoOut::create(dir, man, v, man.video_files)?);
                man.video_files += 1;
            }
            let o = videos.as_mut().expect("just made");
            place = Some(EpisodeVideo {
                file: o.n,
                from_frame: o.encoders[0].frames(),
            });
            let frame = p.steps.image_bytes();
            for (e, raw) in o.encoders.iter_mut().zip(&p.raw) {
                for k in 0..batch.num_rows() {
                    e.push(raw[k * frame..(k + 1) * frame].to_vec())?;
                }
            }
        }
        let worst_ms = p.steps.worst_alignment_ns as f64 / 1e6;
        man.episodes.push(ManifestEpisode {
            id: m.id.clone(),
            length: batch.num_rows() as u64,
            from,
            data_file: d.n,
            task_index,
            worst_alignment_ms: worst_ms,
            stats,
            video: place,
        });
        exported.push(ExportedEpisode {
            id: m.id.clone(),
            episode_index,
            frames: batch.num_rows() as u64,
            worst_alignment_ms: worst_ms,
        });
        progress(done, todo.len());
        Ok(())
    })?;
    if let Some(d) = current.take() {
        written.push(d.out.finish()?);
    }
    if let Some(v) = videos.take() {
        v.finish(written)?;
    }
    Ok((exported, skipped))
}

fn check_same(man: &Manifest, s: &EpisodeSteps, reference: &str) -> Result<(), ConvertError> {
    let mut diffs = Vec::new();
    if s.cameras != man.cameras {
        diffs.push(format!(
            "cameras {:?}, not the {:?}",
            s.cameras, man.cameras
        ));
    }
    if s.state_dim != man.state_dim {
        diffs.push(format!(
            "a state of {} values, not the {}",
            s.state_dim, man.state_dim
        ));
    }
    if s.action_dim != man.action_dim {
        diffs.push(format!(
            "an action of {} values, not the {}",
            s.action_dim, man.action_dim
        ));
    }
    if !man.env_names.is_empty() && s.env_names != man.env_names {
        diffs.push(if s.env_names.is_empty() {
            "no environment state (recorded before they were)".to_string()
        } else {
            format!(
                "an environment state of {:?}, not the {:?}",
                s.env_names, man.env_names
            )
        });
    }
    if diffs.is_empty() {
        return Ok(());
    }
    Err(ConvertError::Mismatch(format!(
        "episode {} has {} of episode {reference}; pass --cameras or select episodes that match",
        s.id,
        diffs.join(" and ")
    )))
}

fn data_schema(man: &Manifest) -> Arc<Schema> {
    // Video features live in the MP4s, not in the data files.
    let fields: Vec<Field> = man
        .features()
        .into_iter()
        .filter(|(_, dtype, _, _)| *dtype != "video")
        .map(|(name, dtype, shape, _)| {
            let t = if dtype == "image" {
                layout::image_type()
            } else {
                layout::numeric_type(dtype, &shape).expect("our features are numeric or images")
            };
            Field::new(name, t, false)
        })
        .collect();
    Arc::new(Schema::new(fields))
}

fn fixed_list(values: Vec<f32>, dim: usize, field: &Field) -> ArrayRef {
    let DataType::FixedSizeList(inner, _) = field.data_type() else {
        unreachable!("vector features are fixed-size lists")
    };
    Arc::new(FixedSizeListArray::new(
        inner.clone(),
        dim as i32,
        Arc::new(Float32Array::from(values)),
        None,
    ))
}

fn episode_batch(
    schema: &Arc<Schema>,
    man: &Manifest,
    p: &Prepared,
    episode_index: u64,
    from: u64,
    task_index: u64,
) -> Result<(RecordBatch, BTreeMap<String, Stats>), ConvertError> {
    let s = &p.steps;
    let n = s.steps();
    let states: Vec<f32> = s.states[..n * s.state_dim].to_vec();
    let done: Vec<bool> = (0..n).map(|k| k + 1 == n).collect();
    let frame_index: Vec<i64> = (0..n as i64).collect();
    let timestamps: Vec<f32> = (0..n).map(|k| (k as f64 / man.fps as f64) as f32).collect();
    let index: Vec<i64> = (0..n as i64).map(|k| from as i64 + k).collect();

    let mut stats = BTreeMap::new();
    let as64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    stats.insert(
        "observation.state".into(),
        Stats::of_rows(&as64(&states), s.state_dim),
    );
    let env_dim = man.env_names.len();
    let env: Vec<f32> = s.env_states[..n * env_dim].to_vec();
    if env_dim > 0 {
        stats.insert(ENV_KEY.into(), Stats::of_rows(&as64(&env), env_dim));
    }
    stats.insert(
        "action".into(),
        Stats::of_rows(&as64(&s.actions), s.action_dim),
    );
    stats.insert("next.reward".into(), Stats::of_rows(&as64(&s.rewards), 1));
    let bools = |v: &[bool]| {
        v.iter()
            .map(|&b| f64::from(u8::from(b)))
            .collect::<Vec<_>>()
    };
    stats.insert("next.done".into(), Stats::of_rows(&bools(&done), 1));
    stats.insert(
        "next.success".into(),
        Stats::of_rows(&bools(&s.successes), 1),
    );
    for (c, st) in s.cameras.iter().zip(&p.image_stats) {
        stats.insert(image_key(c), st.clone());
    }
    let ints = |v: &[i64]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    stats.insert(
        "timestamp".into(),
        Stats::of_rows(&timestamps.iter().map(|&t| t as f64).collect::<Vec<_>>(), 1),
    );
    stats.insert("frame_index".into(), Stats::of_rows(&ints(&frame_index), 1));
    stats.insert(
        "episode_index".into(),
        Stats::of_rows(&vec![episode_index as f64; n], 1),
    );
    stats.insert("index".into(), Stats::of_rows(&ints(&index), 1));
    stats.insert(
        "task_index".into(),
        Stats::of_rows(&vec![task_index as f64; n], 1),
    );

    let mut cols: Vec<ArrayRef> = vec![fixed_list(states, s.state_dim, schema.field(0))];
    if env_dim > 0 {
        cols.push(fixed_list(env, env_dim, schema.field(1)));
    }
    cols.push(fixed_list(
        s.actions.clone(),
        s.action_dim,
        schema.field(cols.len()),
    ));
    cols.push(Arc::new(Float32Array::from(s.rewards.clone())));
    cols.push(Arc::new(BooleanArray::from(done)));
    cols.push(Arc::new(BooleanArray::from(s.successes.clone())));
    for pngs in &p.pngs {
        let mut b = BinaryBuilder::with_capacity(n, pngs.iter().map(|x| x.len()).sum());
        for png in pngs {
            b.append_value(png);
        }
        let bytes: ArrayRef = Arc::new(b.finish());
        let paths: ArrayRef = Arc::new(StringArray::new_null(n));
        let DataType::Struct(fields) = layout::image_type() else {
            unreachable!()
        };
        cols.push(Arc::new(StructArray::new(fields, vec![bytes, paths], None)));
    }
    cols.push(Arc::new(Float32Array::from(timestamps)));
    cols.push(Arc::new(Int64Array::from(frame_index)));
    cols.push(Arc::new(Int64Array::from(vec![episode_index as i64; n])));
    cols.push(Arc::new(Int64Array::from(index)));
    cols.push(Arc::new(Int64Array::from(vec![task_index as i64; n])));
    let batch = RecordBatch::try_new(schema.clone(), cols)
        .map_err(|e| ConvertError::parquet("data batch", e))?;
    Ok((batch, stats))
}

/// Writes info.json, stats.json, tasks.parquet, the episodes parquet and the manifest from
/// `man` (each to a temporary name first).
fn write_meta(dir: &Path, man: &Manifest) -> Result<(), ConvertError> {
    let meta = dir.join("meta");
    std::fs::create_dir_all(&meta).map_err(|e| ConvertError::io(&meta, e))?;
    let features = man.features();
    let mut fj = serde_json::Map::new();
    for (name, dtype, shape, names) in &features {
        let mut f = serde_json::json!({"dtype": dtype, "shape": shape, "names": names});
        if let (true, Some(v)) = (*dtype == "video", &man.video) {
            f["info"] = v.info(man.image_size, man.image_size, man.fps);
        }
        fj.insert(name.clone(), f);
    }
    let e = man.episodes.len();
    let info = serde_json::json!({
        "codebase_version": layout::CODEBASE_VERSION,
        "robot_type": man.robot_type,
        "total_episodes": e,
        "total_frames": man.total_frames(),
        "total_tasks": man.tasks.len(),
        "chunks_size": layout::CHUNKS_SIZE,
        "data_files_size_in_mb": layout::DATA_FILES_SIZE_MB,
        "video_files_size_in_mb": layout::VIDEO_FILES_SIZE_MB,
        "fps": man.fps,
        "splits": {"train": format!("0:{e}")},
        "data_path": layout::DATA_PATH,
        "video_path": man.video.map(|_| layout::VIDEO_PATH),
        "features": fj,
    });
    write_json(&meta.join("info.json"), &info)?;

    let mut stats = serde_json::Map::new();
    for (name, dtype, _, _) in &features {
        let parts: Vec<&Stats> = man
            .episodes
            .iter()
            .filter_map(|ep| ep.stats.get(name))
            .collect();
        if !parts.is_empty() {
            let agg = Stats::aggregate(parts);
            stats.insert(
                name.clone(),
                agg.to_json(*dtype == "image" || *dtype == "video"),
            );
        }
    }
    write_json(&meta.join("stats.json"), &serde_json::Value::Object(stats))?;
    write_tasks(&meta.join("tasks.parquet"), &man.tasks)?;
    write_file(
        &dir.join(layout::episodes_file(0, 0)),
        &episodes_batch(man, &features)?,
    )?;
    write_json(
        &dir.join(layout::MANIFEST),
        &serde_json::to_value(man).expect("manifest serialises"),
    )
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), ConvertError> {
    let tmp = path.with_extension("json.partial");
    let data = serde_json::to_vec_pretty(v).expect("JSON serialises");
    std::fs::write(&tmp, data).map_err(|e| ConvertError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| ConvertError::io(path, e))
}

/// The pandas metadata that makes `task` the index of tasks.parquet (spec section 4, trap 1).
pub fn pandas_task_metadata() -> String {
    serde_json::json!({
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "fowm", "version": fowm_schemas::SOFTWARE_VERSION},
        "pandas_version": "2.3.3"
    })
    .to_string()
}

/// Writes `meta/tasks.parquet`: row i is task i, the task string is the pandas index.
pub fn write_tasks(path: &Path, tasks: &[String]) -> Result<(), ConvertError> {
    let mut md = std::collections::HashMap::new();
    md.insert("pandas".to_string(), pandas_task_metadata());
    let schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new("task", DataType::Utf8, false),
        ],
        md,
    ));
    let batch = RecordBatch::try_new(
        schema,
        vec![
            Arc::new(Int64Array::from(
                (0..tasks.len() as i64).collect::<Vec<_>>(),
            )),
            Arc::new(StringArray::from(tasks.to_vec())),
        ],
    )
    .map_err(|e| ConvertError::parquet(path, e))?;
    write_file(path, &batch)
}

fn episodes_batch(
    man: &Manifest,
    features: &[(String, &'static str, Vec<usize>, serde_json::Value)],
) -> Result<RecordBatch, ConvertError> {
    let mut fields = Vec::new();
    let mut cols: Vec<ArrayRef> = Vec::new();
    let eps = &man.episodes;
    let int_col = |f: &dyn Fn(&ManifestEpisode) -> u64| -> ArrayRef {
        Arc::new(Int64Array::from(
            eps.iter().map(|e| f(e) as i64).collect::<Vec<_>>(),
        ))
    };
    let mut push = |name: &str, a: ArrayRef| {
        fields.push(Field::new(name, a.data_type().clone(), true));
        cols.push(a);
    };
    push(
        "episode_index",
        Arc::new(Int64Array::from((0..eps.len() as i64).collect::<Vec<_>>())),
    );
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for e in eps {
        tasks
            .values()
            .append_value(&man.tasks[e.task_index as usize]);
        tasks.append(true);
    }
    push("tasks", Arc::new(tasks.finish()));
    push("length", int_col(&|e| e.length));
    push("data/chunk_index", int_col(&|e| chunk_file(e.data_file).0));
    push("data/file_index", int_col(&|e| chunk_file(e.data_file).1));
    push("dataset_from_index", int_col(&|e| e.from));
    push("dataset_to_index", int_col(&|e| e.from + e.length));
    if man.video.is_some() {
        let place = |e: &ManifestEpisode| e.video.expect("a video export places every episode");
        let fps = f64::from(man.fps);
        for cam in &man.cameras {
            let key = image_key(cam);
            push(
                &format!("videos/{key}/chunk_index"),
                int_col(&|e| chunk_file(place(e).file).0),
            );
            push(
                &format!("videos/{key}/file_index"),
                int_col(&|e| chunk_file(place(e).file).1),
            );
            let seconds = |f: &dyn Fn(&ManifestEpisode) -> u64| -> ArrayRef {
                Arc::new(Float64Array::from(
                    eps.iter().map(|e| f(e) as f64 / fps).collect::<Vec<_>>(),
                ))
            };
            push(
                &format!("videos/{key}/from_timestamp"),
                seconds(&|e| place(e).from_frame),
            );
            push(
                &format!("videos/{key}/to_timestamp"),
                seconds(&|e| place(e).from_frame + e.length),
            );
        }
    }
    push("meta/episodes/chunk_index", int_col(&|_| 0));
    push("meta/episodes/file_index", int_col(&|_| 0));
    for (name, dtype, _, _) in features {
        let image = *dtype == "image" || *dtype == "video";
        for (si, stat) in [
            "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
        ]
        .iter()
        .enumerate()
        {
            let col = format!("stats/{name}/{stat}");
            let values = |e: &ManifestEpisode| -> Vec<f64> { e.stats[name].named()[si].1.clone() };
            // As LeRobot writes them: counts as integers, every other statistic as doubles (the
            // integer columns' min and max too).
            if *stat == "count" {
                let mut b = ListBuilder::new(Int64Builder::new());
                for e in eps {
                    for v in values(e) {
                        b.values().append_value(v.round() as i64);
                    }
                    b.append(true);
                }
                push(&col, Arc::new(b.finish()));
            } else if image {
                let mut b =
                    ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
                for e in eps {
                    for v in values(e) {
                        let mid = b.values();
                        mid.values().values().append_value(v);
                        mid.values().append(true);
                        mid.append(true);
                    }
                    b.append(true);
                }
                push(&col, Arc::new(b.finish()));
            } else {
                let mut b = ListBuilder::new(Float64Builder::new());
                for e in eps {
                    for v in values(e) {
                        b.values().append_value(v);
                    }
                    b.append(true);
                }
                push(&col, Arc::new(b.finish()));
            }
        }
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), cols)
        .map_err(|e| ConvertError::parquet("meta/episodes", e))
}
