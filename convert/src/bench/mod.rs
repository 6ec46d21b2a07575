//! `fowm convert bench`: frames per second from episode files (224×224 JPEG, as the sim rig
//! records them) into a LeRobot dataset and into a replay buffer, on sim episodes with one camera
//! (pick) and two (kitchen), against the project's plain pyarrow writer of the same rows
//! (`scripts/bench-pyarrow-writer.py`: python `mcap`, Pillow, pyarrow), in the same run. Each
//! figure is the median of several runs; the ratio is ours over the baseline's. [`video`] is
//! the video export's benchmark (`--video`), against LeRobot's own writer.

pub mod video;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::Serialize;

use fowm_catalog::{Catalog, Home, Query};
use fowm_record::policy::scripted::{default_noise, NoisyExpert};
use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::sim::{SimRig, SimRigConfig};
use fowm_schemas::Source;
use fowm_sim::task::TaskSpec;

use crate::buffer::{BufferOptions, ReplayBuffer};
use crate::lerobot::export::{export, ExportOptions};
use crate::selection::Selection;
use crate::ConvertError;

/// How to run the benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchOptions {
    /// Where the sim episodes are kept (one home per task; reused when already recorded).
    pub dir: PathBuf,
    /// Episodes per task.
    pub episodes: usize,
    /// Runs per measurement (the median is reported).
    pub repeats: usize,
    /// Output image side.
    pub image_size: usize,
    /// Python for the baseline script (pyarrow, Pillow and mcap for the pyarrow writer; LeRobot
    /// 0.6 for the video benchmark); `None` skips it.
    pub python: Option<PathBuf>,
    /// The baseline writer script.
    pub script: PathBuf,
}

/// One line of the result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchRow {
    /// `pick (1 camera)` or `kitchen (2 cameras)`.
    pub input: String,
    /// `LeRobot` or `buffer`.
    pub output: String,
    /// Rows (transitions) produced per run.
    pub frames: u64,
    /// Our frames per second, per run.
    pub runs: Vec<f64>,
    /// Their median.
    pub median: f64,
    /// The pyarrow writer's frames per second, per run (LeRobot rows only).
    pub baseline_runs: Vec<f64>,
    /// Their median.
    pub baseline_median: Option<f64>,
    /// `median / baseline_median`.
    pub ratio: Option<f64>,
    /// Why there is no baseline, if there is none.
    pub note: Option<String>,
}

pub(crate) fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// Records `n` scripted sim episodes of `task` into `home` unless it already holds that many.
pub fn ensure_episodes(
    home: &Home,
    task: &str,
    n: usize,
    progress: &mut dyn FnMut(&str),
) -> Result<(), ConvertError> {
    let rec = |e: &dyn std::fmt::Display| ConvertError::Record(e.to_string());
    let (mut recorder, _) = Recorder::open(home).map_err(|e| rec(&e))?;
    let q = Query::parse(&format!("task={task} status=complete"))?;
    let have = recorder.catalog().count(&q)? as usize;
    if have >= n {
        return Ok(());
    }
    let spec = TaskSpec::parse(task, "base").map_err(|e| rec(&e))?;
    let mut rig = SimRig::start(SimRigConfig {
        time_scale: 50.0,
        ..SimRigConfig::new(spec)
    })
    .map_err(|e| rec(&e))?;
    let mut policy = NoisyExpert::new(spec, default_noise(spec.kind));
    let stop = AtomicBool::new(false);
    for i in have..n {
        let opts = EpisodeOptions {
            operator: Some("bench".into()),
            ..EpisodeOptions::seeded(Source::Bc, i as u64, spec.episode_steps())
        };
        recorder
            .record(&mut rig, &mut policy, &opts, &stop)
            .map_err(|e| rec(&e))?;
        if (i + 1) % 20 == 0 {
            progress(&format!("recorded {}/{n} {task} episodes", i + 1));
        }
    }
    Ok(())
}

/// Runs the benchmark.
pub fn run(
    opts: &BenchOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<BenchRow>, ConvertError> {
    let mut rows = Vec::new();
    for (task, label) in [
        ("pick", "pick (1 camera)"),
        ("kitchen", "kitchen (2 cameras)"),
    ] {
        let home = Home::new(opts.dir.join(task));
        ensure_episodes(&home, task, opts.episodes, progress)?;
        let catalog = Catalog::open(&home)?;
        let sel = Selection::Query(format!("task={task} status=complete"));
        let resolved = sel.resolve(&catalog)?;
        let files: Vec<String> = resolved
            .members
            .iter()
            .take(opts.episodes)
            .map(|m| m.path.display().to_string())
            .collect();
        let scratch = tempdir_in(&opts.dir)?;

        // Into LeRobot.
        let mut runs = Vec::new();
        let mut frames = 0;
        for r in 0..opts.repeats {
            let out = scratch.join(format!("lerobot-{r}"));
            let t = Instant::now();
            let rep = export(
                &catalog,
                &sel,
                &ExportOptions {
                    image_size: opts.image_size,
                    ..ExportOptions::new(&out)
                },
                &mut |_, _| {},
            )?;
            let s = t.elapsed().as_secs_f64();
            frames = rep.frames_written;
            runs.push(frames as f64 / s);
            let _ = std::fs::remove_dir_all(&out);
            progress(&format!(
                "{label} -> LeRobot, run {}: {:.0} frames/s",
                r + 1,
                frames as f64 / s
            ));
        }
        let (baseline_runs, note) = match &opts.python {
            None => (Vec::new(), Some("no Python given".to_string())),
            Some(py) => baseline(py, &opts.script, &files, &scratch, opts, progress, label),
        };
        let bm = (!baseline_runs.is_empty()).then(|| median(&baseline_runs));
        let m = median(&runs);
        rows.push(BenchRow {
            input: label.into(),
            output: "LeRobot".into(),
            frames,
            runs,
            median: m,
            ratio: bm.map(|b| m / b),
            baseline_runs,
            baseline_median: bm,
            note,
        });

        // Into a buffer (no cache: the conversion itself).
        let mut runs = Vec::new();
        let mut frames = 0;
        for r in 0..opts.repeats {
            let t = Instant::now();
            let (b, _) = ReplayBuffer::from_selection(
                &catalog,
                &sel,
                &BufferOptions {
                    image_size: opts.image_size,
                    ..BufferOptions::new(None)
                },
            )?;
            let s = t.elapsed().as_secs_f64();
            frames = b.transitions() as u64;
            runs.push(frames as f64 / s);
            progress(&format!(
                "{label} -> buffer, run {}: {:.0} frames/s",
                r + 1,
                frames as f64 / s
            ));
        }
        let m = median(&runs);
        rows.push(BenchRow {
            input: label.into(),
            output: "buffer".into(),
            frames,
            runs,
            median: m,
            baseline_runs: Vec::new(),
            baseline_median: None,
            ratio: None,
            note: Some("no baseline (the issue names none for buffers)".into()),
        });
        let _ = std::fs::remove_dir_all(&scratch);
    }
    Ok(rows)
}

pub(crate) fn tempdir_in(dir: &Path) -> Result<PathBuf, ConvertError> {
    let p = dir.join(format!("scratch-{}", std::process::id()));
    std::fs::create_dir_all(&p).map_err(|e| ConvertError::io(&p, e))?;
    Ok(p)
}

fn baseline(
    python: &Path,
    script: &Path,
    files: &[String],
    scratch: &Path,
    opts: &BenchOptions,
    progress: &mut dyn FnMut(&str),
    label: &str,
) -> (Vec<f64>, Option<String>) {
    let list = scratch.join("files.json");
    if let Err(e) = std::fs::write(&list, serde_json::to_vec(files).expect("strings serialise")) {
        return (Vec::new(), Some(format!("{}: {e}", list.display())));
    }
    let mut runs = Vec::new();
    for r in 0..opts.repeats {
        let out = scratch.join(format!("pyarrow-{r}"));
        let res = Command::new(python)
            .arg(script)
            .arg("--files")
            .arg(&list)
            .arg("--out")
            .arg(&out)
            .arg("--size")
            .arg(opts.image_size.to_string())
            .output();
        let _ = std::fs::remove_dir_all(&out);
        let o = match res {
            Ok(o) if o.status.success() => o,
            Ok(o) => {
                return (
                    runs,
                    Some(format!(
                        "the pyarrow writer failed: {}",
                        String::from_utf8_lossy(&o.stderr).trim()
                    )),
                )
            }
            Err(e) => return (runs, Some(format!("cannot run {}: {e}", python.display()))),
        };
        let v: serde_json::Value = match serde_json::from_slice(&o.stdout) {
            Ok(v) => v,
            Err(e) => {
                return (
                    runs,
                    Some(format!("the pyarrow writer printed no result: {e}")),
                )
            }
        };
        let fps =
            v["frames"].as_f64().unwrap_or(0.0) / v["seconds"].as_f64().unwrap_or(f64::INFINITY);
        progress(&format!(
            "{label} -> pyarrow writer, run {}: {fps:.0} frames/s",
            r + 1
        ));
        runs.push(fps);
    }
    (runs, None)
}
