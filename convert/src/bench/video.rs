//! `fowm convert bench --video`: frames per second from the same recorded sim episodes into a
//! LeRobot dataset with video features (AV1 at the default quality) against LeRobot's own writer
//! of the same frames (`scripts/bench-lerobot-video-writer.py`, timed on its writing alone) and
//! against our PNG export, in one run; the encoder alone on frames already in memory, as the
//! ceiling the export can reach; and the files' size against LeRobot's at equal PSNR (ours at
//! three CRFs, interpolated to the PSNR LeRobot's files have, every PSNR measured by the same
//! script against the same PNG frames).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde::Serialize;

use fowm_catalog::{Catalog, Home};

use crate::bench::{ensure_episodes, median, tempdir_in, BenchOptions};
use crate::lerobot::export::{export, ExportOptions};
use crate::selection::Selection;
use crate::steps::StepOptions;
use crate::video::{VideoCodec, VideoEncoder, VideoOptions};
use crate::ConvertError;

/// One input's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VideoBenchRow {
    /// `pick (1 camera)` or `kitchen (2 cameras)`.
    pub input: String,
    /// Rows per run.
    pub frames: u64,
    /// Our video export, frames/s per run, from episode files.
    pub video_runs: Vec<f64>,
    /// Their median.
    pub video_median: f64,
    /// Our PNG export, frames/s per run.
    pub png_runs: Vec<f64>,
    /// Their median.
    pub png_median: f64,
    /// The encoder alone (every camera's frames already decoded and resized), frames/s.
    pub encoder_only: f64,
    /// LeRobot's writer, frames/s per run.
    pub lerobot_runs: Vec<f64>,
    /// Their median.
    pub lerobot_median: Option<f64>,
    /// Our video median over LeRobot's.
    pub ratio_lerobot: Option<f64>,
    /// Our video median over our PNG export's.
    pub ratio_png: f64,
    /// Our files at each CRF tried: (CRF, bytes, PSNR dB).
    pub ours: Vec<(u32, u64, Option<f64>)>,
    /// LeRobot's files: bytes and PSNR.
    pub lerobot_bytes: Option<u64>,
    /// Their PSNR, dB.
    pub lerobot_psnr: Option<f64>,
    /// Our bytes interpolated to LeRobot's PSNR.
    pub ours_at_lerobot_psnr: Option<f64>,
    /// That over LeRobot's bytes (below 1: ours are smaller).
    pub size_ratio: Option<f64>,
    /// Why a baseline figure is missing, if one is.
    pub note: Option<String>,
}

/// The CRFs our size is measured at: the default, and one on either side.
const CRFS: [u32; 3] = [26, 30, 34];

fn video_bytes(dir: &Path) -> u64 {
    fn walk(d: &Path, n: &mut u64) {
        for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, n);
            } else if p.extension().is_some_and(|x| x == "mp4") {
                *n += e.metadata().map_or(0, |m| m.len());
            }
        }
    }
    let mut n = 0;
    walk(&dir.join("videos"), &mut n);
    n
}

/// Bytes at `psnr`, linearly between the two measured points around it; `None` outside them.
fn bytes_at(points: &[(u32, u64, Option<f64>)], psnr: f64) -> Option<f64> {
    let mut p: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|&(_, b, q)| Some((q?, b as f64)))
        .collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    p.windows(2).find_map(|w| {
        let ((q0, b0), (q1, b1)) = (w[0], w[1]);
        (q0 <= psnr && psnr <= q1 && q1 > q0).then(|| b0 + (psnr - q0) / (q1 - q0) * (b1 - b0))
    })
}

/// Runs the benchmark.
pub fn run(
    opts: &BenchOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<VideoBenchRow>, ConvertError> {
    let mut rows = Vec::new();
    for (task, label) in [
        ("pick", "pick (1 camera)"),
        ("kitchen", "kitchen (2 cameras)"),
    ] {
        let home = Home::new(opts.dir.join(task));
        ensure_episodes(&home, task, opts.episodes, progress)?;
        let catalog = Catalog::open(&home)?;
        let sel = Selection::Query(format!("task={task} status=complete"));
        let scratch = tempdir_in(&opts.dir)?;
        let timed = |name: &str,
                     video: Option<VideoOptions>,
                     progress: &mut dyn FnMut(&str)|
         -> Result<(Vec<f64>, u64, PathBuf), ConvertError> {
            let mut runs = Vec::new();
            let mut frames = 0;
            let mut last = PathBuf::new();
            for r in 0..opts.repeats {
                let out = scratch.join(format!("{name}-{r}"));
                let t = Instant::now();
                let rep = export(
                    &catalog,
                    &sel,
                    &ExportOptions {
                        image_size: opts.image_size,
                        video,
                        ..ExportOptions::new(&out)
                    },
                    &mut |_, _| {},
                )?;
                let fps = rep.frames_written as f64 / t.elapsed().as_secs_f64();
                frames = rep.frames_written;
                progress(&format!(
                    "{label} -> {name}, run {}: {fps:.0} frames/s",
                    r + 1
                ));
                runs.push(fps);
                if !last.as_os_str().is_empty() {
                    let _ = std::fs::remove_dir_all(&last);
                }
                last = out;
            }
            Ok((runs, frames, last))
        };
        let (png_runs, frames, png_dir) = timed("png", None, progress)?;
        let default = VideoOptions::new(VideoCodec::Av1);
        let (video_runs, _, video_dir) = timed("video", Some(default), progress)?;
        let encoder_only = encoder_only(&catalog, &sel, opts, &scratch, &default)?;
        progress(&format!(
            "{label} -> the encoder alone: {encoder_only:.0} frames/s"
        ));
        // Our size at the other CRFs (untimed).
        let mut crf_dirs = Vec::new();
        for crf in CRFS {
            if crf == default.crf {
                crf_dirs.push((crf, video_dir.clone()));
                continue;
            }
            let out = scratch.join(format!("video-crf{crf}"));
            export(
                &catalog,
                &sel,
                &ExportOptions {
                    image_size: opts.image_size,
                    video: Some(VideoOptions { crf, ..default }),
                    ..ExportOptions::new(&out)
                },
                &mut |_, _| {},
            )?;
            crf_dirs.push((crf, out));
        }
        let mut ours: Vec<(u32, u64, Option<f64>)> = crf_dirs
            .iter()
            .map(|(c, d)| (*c, video_bytes(d), None))
            .collect();
        let mut lerobot_runs = Vec::new();
        let (mut lerobot_bytes, mut lerobot_psnr, mut note) = (None, None, None);
        match &opts.python {
            None => note = Some("no LeRobot Python given".into()),
            Some(py) => {
                for r in 0..opts.repeats {
                    let out = scratch.join(format!("lerobot-{r}"));
                    let mut cmd = Command::new(py);
                    cmd.arg(&opts.script)
                        .arg("--png")
                        .arg(&png_dir)
                        .arg("--out")
                        .arg(&out)
                        .env("HF_HUB_OFFLINE", "1")
                        .env("HF_DATASETS_OFFLINE", "1")
                        .env("HF_DATASETS_CACHE", scratch.join("hf-cache"))
                        .env_remove("LEROBOT_HOME");
                    // The PSNR of every dataset, once (the last run).
                    if r + 1 == opts.repeats {
                        for (_, d) in &crf_dirs {
                            cmd.arg("--measure").arg(d);
                        }
                    }
                    let v = match cmd.output() {
                        Ok(o) if o.status.success() => o
                            .stdout
                            .split(|&b| b == b'\n')
                            .rfind(|l| !l.is_empty())
                            .and_then(|l| serde_json::from_slice::<serde_json::Value>(l).ok()),
                        Ok(o) => {
                            note = Some(format!(
                                "LeRobot's writer failed: {}",
                                String::from_utf8_lossy(&o.stderr)
                                    .lines()
                                    .last()
                                    .unwrap_or("")
                            ));
                            None
                        }
                        Err(e) => {
                            note = Some(format!("cannot run {}: {e}", py.display()));
                            None
                        }
                    };
                    let _ = std::fs::remove_dir_all(&out);
                    let Some(v) = v else { break };
                    let fps = v["frames"].as_f64().unwrap_or(0.0)
                        / v["seconds"].as_f64().unwrap_or(f64::INFINITY);
                    progress(&format!(
                        "{label} -> LeRobot's writer, run {}: {fps:.0} frames/s",
                        r + 1
                    ));
                    lerobot_runs.push(fps);
                    lerobot_bytes = v["bytes"].as_u64();
                    lerobot_psnr = v["psnr"].as_f64();
                    for (i, (_, d)) in crf_dirs.iter().enumerate() {
                        if let Some(p) = v["measured"][d.display().to_string()]["psnr"].as_f64() {
                            ours[i].2 = Some(p);
                        }
                    }
                }
            }
        }
        let _ = std::fs::remove_dir_all(&scratch);
        let video_median = median(&video_runs);
        let png_median = median(&png_runs);
        let lerobot_median = (!lerobot_runs.is_empty()).then(|| median(&lerobot_runs));
        let ours_at = lerobot_psnr.and_then(|p| bytes_at(&ours, p));
        if lerobot_psnr.is_some() && ours_at.is_none() && note.is_none() {
            note = Some("LeRobot's PSNR lies outside the range our CRFs span".into());
        }
        rows.push(VideoBenchRow {
            input: label.into(),
            frames,
            video_median,
            png_median,
            encoder_only,
            ratio_lerobot: lerobot_median.map(|l| video_median / l),
            ratio_png: video_median / png_median,
            lerobot_median,
            video_runs,
            png_runs,
            lerobot_runs,
            size_ratio: ours_at.zip(lerobot_bytes).map(|(o, l)| o / l as f64),
            ours,
            lerobot_bytes,
            lerobot_psnr,
            ours_at_lerobot_psnr: ours_at,
            note,
        });
    }
    Ok(rows)
}

/// Frames per second of the encoder alone: every camera's frames read and resized first, then
/// fed to one encoder per camera at once, as the export does, and timed until the files close.
fn encoder_only(
    catalog: &Catalog,
    sel: &Selection,
    opts: &BenchOptions,
    scratch: &Path,
    video: &VideoOptions,
) -> Result<f64, ConvertError> {
    let resolved = sel.resolve(catalog)?;
    let mut per_camera: Vec<Vec<Vec<u8>>> = Vec::new();
    let mut fps = 5;
    for m in &resolved.members {
        let s = m.read_steps(&StepOptions {
            image_size: Some(opts.image_size),
            cameras: None,
        })?;
        fps = m.meta.fps.round() as u32;
        per_camera.resize(s.cameras.len(), Vec::new());
        for (c, frames) in per_camera.iter_mut().enumerate() {
            frames.extend((0..s.steps()).map(|k| s.image(c, k).to_vec()));
        }
    }
    let rows: usize = per_camera.first().map_or(0, Vec::len);
    let t = Instant::now();
    let mut encoders = per_camera
        .iter()
        .enumerate()
        .map(|(c, _)| {
            VideoEncoder::create(
                &scratch.join(format!("encoder-only/{c}.mp4")),
                opts.image_size,
                opts.image_size,
                fps,
                video,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    for k in 0..rows {
        for (e, frames) in encoders.iter_mut().zip(&per_camera) {
            e.push(frames[k].clone())?;
        }
    }
    for e in encoders {
        e.finish()?;
    }
    Ok(rows as f64 / t.elapsed().as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_is_interpolated_between_the_measured_crfs_only() {
        let pts = [
            (34, 800, Some(35.0)),
            (30, 1000, Some(36.0)),
            (26, 1400, Some(37.0)),
        ];
        assert_eq!(bytes_at(&pts, 36.5), Some(1200.0));
        assert_eq!(bytes_at(&pts, 35.0), Some(800.0));
        assert_eq!(bytes_at(&pts, 38.0), None);
        assert_eq!(bytes_at(&[(30, 1000, None)], 36.0), None);
    }
}
