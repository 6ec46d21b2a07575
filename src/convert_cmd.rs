//! `fowm convert ...`: LeRobot export, import and checks, replay buffers, the converter bench.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use fowm_catalog::Catalog;
use fowm_convert::bench::{self, BenchOptions};
use fowm_convert::cli::{ConvertArgs, ConvertCommand};
use fowm_convert::lerobot::check;
use fowm_convert::lerobot::export::{export, ExportMode, ExportOptions};
use fowm_convert::lerobot::import::{import_with_progress, ImportOptions};
use fowm_convert::video::VideoOptions;
use fowm_convert::{BufferOptions, ReplayBuffer, Selection};
use fowm_progress::Progress;
use fowm_schemas::Source;

use crate::cli::Globals;
use crate::output::{json, Table};

pub fn run(cli: &Globals, args: &ConvertArgs) -> anyhow::Result<ExitCode> {
    let home = cli.home()?;
    match &args.command {
        ConvertCommand::Lerobot {
            select,
            out,
            image_size,
            cameras,
            fps,
            skip_bad,
            threads,
            video,
            codec,
            crf,
        } => {
            let catalog = Catalog::open(&home)
                .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
            let selection = select.selection();
            let mut opts = ExportOptions::new(out);
            opts.image_size = *image_size;
            opts.cameras = cameras.clone();
            opts.fps = *fps;
            opts.skip_bad = *skip_bad;
            if let Some(t) = threads {
                opts.threads = *t;
            }
            if *video {
                let mut v = VideoOptions::new(codec.parse()?);
                if let Some(c) = crf {
                    v.crf = *c;
                }
                opts.video = Some(v);
            }
            let mut line = Progress::new("export", cli.quiet > 0);
            let rep = export(&catalog, &selection, &opts, &mut |done, total| {
                line.update(done as u64, total as u64, "episodes");
            })
            .with_context(|| format!("exporting {selection} to {}", out.display()))?;
            line.finish();
            if cli.json {
                json(&rep)?;
                return Ok(ExitCode::SUCCESS);
            }
            match &rep.mode {
                ExportMode::New => outln!("new dataset {}", out.display()),
                ExportMode::Appended { kept } => outln!(
                    "appended to {} ({kept} episodes were already there)",
                    out.display()
                ),
                ExportMode::Rewritten { reason } => {
                    outln!("rewrote {} from scratch: {reason}", out.display())
                }
                ExportMode::UpToDate => outln!(
                    "{} already holds exactly {selection}; nothing to do",
                    out.display()
                ),
            }
            if !rep.exported.is_empty() {
                let mut t =
                    Table::new(&["episode_index", "episode", "frames", "worst alignment ms"]);
                for e in &rep.exported {
                    t.row(vec![
                        e.episode_index.to_string(),
                        e.id.clone(),
                        e.frames.to_string(),
                        format!("{:.2}", e.worst_alignment_ms),
                    ]);
                }
                t.print();
                let worst = rep
                    .exported
                    .iter()
                    .map(|e| e.worst_alignment_ms)
                    .fold(0.0, f64::max);
                outln!("worst alignment over these episodes: {worst:.2} ms");
            }
            for s in &rep.skipped {
                outln!("skipped {}: {}", s.id, s.error);
            }
            outln!(
                "{} episodes, {} frames in the dataset; {} frames written in {:.2} s ({:.0} frames/s)",
                rep.total_episodes,
                rep.total_frames,
                rep.frames_written,
                rep.seconds,
                rep.frames_written as f64 / rep.seconds.max(1e-9)
            );
            Ok(ExitCode::SUCCESS)
        }
        ConvertCommand::Check { dir } => {
            let rep = check(dir).with_context(|| format!("checking {}", dir.display()))?;
            if cli.json {
                json(&rep)?;
            } else {
                for v in &rep.violations {
                    outln!("{v}");
                }
                for n in &rep.notes {
                    outln!("note: {n}");
                }
                if rep.ok() {
                    outln!("{}: a valid LeRobot v3.0 dataset ({} episodes, {} frames, {} images decoded)", dir.display(), rep.episodes, rep.frames, rep.images_decoded);
                } else {
                    outln!("{}: {} violation(s)", dir.display(), rep.violations.len());
                }
            }
            Ok(if rep.ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(crate::cli::EXIT_PROBLEMS)
            })
        }
        ConvertCommand::ImportLerobot {
            dir,
            source,
            task,
            variant,
            operator,
        } => {
            let source: Source = source
                .parse()
                .with_context(|| format!("--source {source}"))?;
            let mut catalog = Catalog::create(&home)
                .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
            let mut line = Progress::new("import", cli.quiet > 0);
            let rep = import_with_progress(
                &mut catalog,
                dir,
                &ImportOptions {
                    source,
                    task: task.clone(),
                    variant: variant.clone(),
                    operator: operator.clone(),
                },
                &mut |done, total| line.update(done, total, "episodes"),
            )
            .with_context(|| format!("importing {}", dir.display()))?;
            line.finish();
            if cli.json {
                json(&rep)?;
                return Ok(ExitCode::SUCCESS);
            }
            let mut t = Table::new(&["dataset episode", "id", "frames"]);
            for e in &rep.episodes {
                t.row(vec![
                    e.dataset_index.to_string(),
                    e.id.clone(),
                    e.frames.to_string(),
                ]);
            }
            t.print();
            if !rep.ignored_features.is_empty() {
                outln!(
                    "not imported (no place in an episode file): {}",
                    rep.ignored_features.join(", ")
                );
            }
            outln!(
                "imported {} episodes in {:.2} s",
                rep.episodes.len(),
                rep.seconds
            );
            Ok(ExitCode::SUCCESS)
        }
        ConvertCommand::Buffer {
            subset,
            query,
            lerobot,
            image_size,
            cameras,
            skip_bad,
            no_cache,
        } => {
            let mut opts =
                BufferOptions::new((!no_cache).then(|| home.root().join("cache/buffers")));
            opts.image_size = *image_size;
            opts.cameras = cameras.clone();
            opts.skip_bad = *skip_bad;
            let (b, info) = match (subset, query, lerobot) {
                (_, _, Some(dir)) => ReplayBuffer::from_lerobot(dir, &opts)
                    .with_context(|| format!("loading {}", dir.display()))?,
                (Some(s), _, _) | (None, Some(s), None) => {
                    let sel = if subset.is_some() {
                        Selection::Subset(s.clone())
                    } else {
                        Selection::Query(s.clone())
                    };
                    let catalog = Catalog::open(&home)
                        .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
                    let mut line = Progress::new("buffer", cli.quiet > 0);
                    let loaded = ReplayBuffer::from_selection_with_progress(
                        &catalog,
                        &sel,
                        &opts,
                        &mut |done, total| line.update(done, total, "episodes"),
                    )
                    .with_context(|| format!("loading {sel}"))?;
                    line.finish();
                    loaded
                }
                (None, None, None) => anyhow::bail!("name --subset, --query or --lerobot"),
            };
            if cli.json {
                json(
                    &serde_json::json!({"buffer": b, "transitions": b.transitions(), "observations": b.observations(), "load": info}),
                )?;
                return Ok(ExitCode::SUCCESS);
            }
            outln!(
                "{} episodes, {} transitions, {} observations; cameras {:?} at {}x{}; state {}, action {}",
                b.episodes.len(), b.transitions(), b.observations(), b.cameras, b.image_size, b.image_size, b.state_dim, b.action_dim
            );
            if let Some(s) = &b.stats {
                outln!(
                    "state mean {:?}",
                    s.state
                        .mean
                        .iter()
                        .map(|v| format!("{v:.3}"))
                        .collect::<Vec<_>>()
                );
                outln!(
                    "action mean {:?} std {:?}",
                    s.action
                        .mean
                        .iter()
                        .map(|v| format!("{v:.3}"))
                        .collect::<Vec<_>>(),
                    s.action
                        .std
                        .iter()
                        .map(|v| format!("{v:.3}"))
                        .collect::<Vec<_>>()
                );
                outln!("reward mean {:.3}", s.reward.mean[0]);
            }
            for (id, why) in &info.skipped {
                outln!("skipped {id}: {why}");
            }
            if let Some(n) = &info.cache_note {
                outln!("cache: {n}");
            }
            match &info.cache_file {
                Some(f) => outln!(
                    "{} {} in {:.3} s",
                    if info.cache_hit {
                        "loaded from cache"
                    } else {
                        "built and cached as"
                    },
                    f.display(),
                    info.seconds
                ),
                None => outln!("built in {:.3} s (no cache)", info.seconds),
            }
            Ok(ExitCode::SUCCESS)
        }
        ConvertCommand::Bench {
            episodes,
            repeats,
            image_size,
            dir,
            python,
            video,
        } => {
            let root = std::env::current_dir()?;
            let dir = dir
                .clone()
                .unwrap_or_else(|| home.root().join("bench/convert"));
            let (venv, script) = if *video {
                (".venv-lerobot", "bench-lerobot-video-writer.py")
            } else {
                (".venv", "bench-pyarrow-writer.py")
            };
            let python = python.clone().or_else(|| {
                let p = root.join(venv).join("bin/python");
                p.exists().then_some(p)
            });
            let opts = BenchOptions {
                dir,
                episodes: *episodes,
                repeats: (*repeats).max(1),
                image_size: *image_size,
                python,
                script: script_path(&root, script),
            };
            if *video {
                return video_bench(cli, &opts);
            }
            let rows = bench::run(&opts, &mut |m| eprintln!("{m}"))?;
            if cli.json {
                json(&rows)?;
                return Ok(ExitCode::SUCCESS);
            }
            outln!("\n{episodes} sim episodes per input, 224x224 JPEG recorded, {image_size}x{image_size} out; median of {repeats} runs");
            let mut t = Table::new(&[
                "input",
                "into",
                "frames",
                "fowm frames/s",
                "pyarrow frames/s",
                "ratio",
            ]);
            for r in &rows {
                t.row(vec![
                    r.input.clone(),
                    r.output.clone(),
                    r.frames.to_string(),
                    format!("{:.0}", r.median),
                    r.baseline_median.map_or("-".into(), |b| format!("{b:.0}")),
                    r.ratio.map_or("-".into(), |x| format!("{x:.2}x")),
                ]);
            }
            t.print();
            for r in rows.iter().filter(|r| r.output == "LeRobot") {
                if let Some(n) = &r.note {
                    outln!("{}: {n}", r.input);
                }
            }
            outln!("targets: >= 2000 frames/s into LeRobot, >= 3x the pyarrow writer");
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A baseline script `name` under `scripts/`, found beside the checkout the command runs in.
fn script_path(root: &std::path::Path, name: &str) -> PathBuf {
    let here = root.join("scripts").join(name);
    if here.exists() {
        return here;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scripts")
        .join(name)
}

/// `fowm convert bench --video`: prints the speed table and the size at equal PSNR.
fn video_bench(cli: &Globals, opts: &BenchOptions) -> anyhow::Result<ExitCode> {
    let rows = bench::video::run(opts, &mut |m| eprintln!("{m}"))?;
    let (episodes, repeats, image_size) = (opts.episodes, opts.repeats, opts.image_size);
    if cli.json {
        json(&rows)?;
        return Ok(ExitCode::SUCCESS);
    }
    outln!("\n{episodes} sim episodes per input, 224x224 JPEG recorded, {image_size}x{image_size} AV1 out (SVT-AV1, CRF 30, preset 12); median of {repeats} runs");
    let mut t = Table::new(&[
        "input",
        "frames",
        "fowm video frames/s",
        "LeRobot writer frames/s",
        "ratio",
        "fowm PNG frames/s",
        "video/PNG",
        "encoder alone frames/s",
    ]);
    let f = |x: Option<f64>, suffix: &str| x.map_or("-".into(), |v| format!("{v:.2}{suffix}"));
    for r in &rows {
        t.row(vec![
            r.input.clone(),
            r.frames.to_string(),
            format!("{:.0}", r.video_median),
            r.lerobot_median.map_or("-".into(), |v| format!("{v:.0}")),
            f(r.ratio_lerobot, "x"),
            format!("{:.0}", r.png_median),
            format!("{:.2}x", r.ratio_png),
            format!("{:.0}", r.encoder_only),
        ]);
    }
    t.print();
    outln!("");
    let mut s = Table::new(&[
        "input",
        "LeRobot bytes",
        "LeRobot PSNR dB",
        "fowm bytes (CRF 26 / 30 / 34)",
        "fowm PSNR dB (CRF 26 / 30 / 34)",
        "fowm bytes at LeRobot's PSNR",
        "size ratio",
    ]);
    for r in &rows {
        let bytes: Vec<String> = r.ours.iter().map(|o| o.1.to_string()).collect();
        let psnr: Vec<String> = r
            .ours
            .iter()
            .map(|o| o.2.map_or("-".into(), |p| format!("{p:.2}")))
            .collect();
        s.row(vec![
            r.input.clone(),
            r.lerobot_bytes.map_or("-".into(), |b| b.to_string()),
            f(r.lerobot_psnr, ""),
            bytes.join(" / "),
            psnr.join(" / "),
            r.ours_at_lerobot_psnr
                .map_or("-".into(), |b| format!("{b:.0}")),
            f(r.size_ratio, "x"),
        ]);
    }
    s.print();
    for r in &rows {
        if let Some(n) = &r.note {
            outln!("{}: {n}", r.input);
        }
    }
    outln!("targets: >= 3x LeRobot's AV1 writer; files no larger than LeRobot's at equal PSNR (size ratio <= 1)");
    Ok(ExitCode::SUCCESS)
}
