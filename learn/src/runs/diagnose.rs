//! A run's model report on disk: measured for a checkpoint from the catalog (`fowm learn
//! diagnose RUN[@STEP]`, and the summary line of `learn eval`) or for the model in memory at each
//! evaluation of pretraining and finetuning, and written under the run as `reports/STEP/`
//! (`report.md`, `report.json` and PNG plots). The held-out episodes are those the catalog
//! recorded with the run; the evaluation episodes are the checkpoint's (tagged `eval`).

use std::path::{Path, PathBuf};

use tch::Device;

use fowm_catalog::Catalog;
use fowm_convert::{BufferOptions, ReplayBuffer, Selection, StepOptions};
use fowm_record::detect::environment::distance_to_go;
use fowm_sim::task::TaskSpec;

use crate::config::TrainConfig;
use crate::data::inputs::Layout;
use crate::diagnosis::readout::EnvTargets;
use crate::diagnosis::report::{HeldOut, ModelReport, ReportSettings};
use crate::diagnosis::starts::{starts_figure, StartOutcome, StartsFigure};
use crate::error::LearnError;
use crate::model::told::Told;
use crate::runs::actor::{Acting, Actor};
use crate::runs::checkpoint;
use fowm_plot::{Chart, Series};

use crate::runs::plot;
use crate::runs::scaffold::{acting_of, RunDir};

/// Replan every this many steps of an evaluation episode by default.
pub const PLAN_STRIDE: usize = 5;

/// The settings a run's configuration implies for its report, acting as `acting`.
pub fn settings_of(
    cfg: &TrainConfig,
    task: &str,
    acting: Acting,
) -> Result<ReportSettings, LearnError> {
    let spec = TaskSpec::parse(task, "base")?;
    Ok(ReportSettings {
        levels: spec.reward_levels().to_vec(),
        discount: cfg.loss.discount,
        absorbing_success: cfg.loss.absorbing_success,
        rollout_steps: (cfg.optim.horizon as usize).max(PLAN_STRIDE),
        planner: match acting {
            Acting::Plan(p) => Some(p),
            Acting::Policy => None,
        },
        plan_stride: PLAN_STRIDE,
        seed: 0,
        learns_v: cfg.objectives().learns_v(),
    })
}

/// The buffer of the episodes `ids` laid out and normalised as `layout` (`None` for no ids).
pub fn episodes_buffer(
    catalog: &Catalog,
    ids: &[String],
    layout: &Layout,
) -> Result<Option<ReplayBuffer>, LearnError> {
    if ids.is_empty() {
        return Ok(None);
    }
    let opts = BufferOptions {
        image_size: layout.image_size,
        cameras: Some(layout.cameras.clone()),
        skip_bad: false,
        cache_dir: None,
        threads: BufferOptions::new(None).threads,
        env_state: layout.env_dim > 0,
    };
    let sel = Selection::Query(format!("id={}", ids.join(",")));
    let (mut b, _) = ReplayBuffer::from_selection(catalog, &sel, &opts)?;
    layout.normalize_states(&mut b.states);
    Ok(Some(b))
}

/// The starts figure of `task`'s evaluation episodes `ids`: each one's distance to go at its
/// first and last observation, read from its file's environment state (no images decoded).
pub fn starts_of(
    catalog: &Catalog,
    task: &str,
    ids: &[String],
) -> Result<StartsFigure, LearnError> {
    let spec = TaskSpec::parse(task, "base")?;
    let opts = StepOptions {
        image_size: None,
        cameras: Some(Vec::new()),
    };
    let mut outcomes = Vec::with_capacity(ids.len());
    if !ids.is_empty() {
        let sel = Selection::Query(format!("id={}", ids.join(",")));
        for m in sel.resolve(catalog)?.members {
            let steps = m.read_steps(&opts)?;
            let to_go = |obs: usize| {
                let s = steps.state(obs);
                distance_to_go(
                    spec.kind,
                    &steps.env_names,
                    [s[0], s[1]],
                    steps.env_state(obs),
                )
            };
            let last = steps.observations.saturating_sub(1);
            outcomes.push(match (steps.observations, steps.env_dim()) {
                (0, _) | (_, 0) => None,
                _ => to_go(0).zip(to_go(last)).map(|(start, end)| StartOutcome {
                    start_mm: start.get().into(),
                    end_mm: end.get().into(),
                    success: m.meta.success == Some(true),
                    steps: steps.steps(),
                }),
            });
        }
    }
    Ok(starts_figure(&outcomes, spec.episode_steps()))
}

/// The detectors' environment state of every observation of `held`, read from its episodes'
/// files (no images decoded), for the report's read-out. `None` when an episode recorded none,
/// or its file's observations do not line up with the buffer's.
pub fn env_targets(
    catalog: &Catalog,
    held: &ReplayBuffer,
) -> Result<Option<EnvTargets>, LearnError> {
    if held.episodes.is_empty() {
        return Ok(None);
    }
    let ids: Vec<&str> = held.episodes.iter().map(|e| e.id.as_str()).collect();
    let sel = Selection::Query(format!("id={}", ids.join(",")));
    let opts = StepOptions {
        image_size: None,
        cameras: Some(Vec::new()),
    };
    let mut by_id = std::collections::HashMap::new();
    for m in sel.resolve(catalog)?.members {
        let steps = m.read_steps(&opts)?;
        by_id.insert(m.id.clone(), steps);
    }
    let mut names: Option<Vec<String>> = None;
    let mut values = Vec::with_capacity(held.observations() * 4);
    for e in &held.episodes {
        let Some(steps) = by_id.get(&e.id) else {
            return Ok(None);
        };
        if steps.env_dim() == 0 || steps.observations != e.steps + 1 {
            return Ok(None);
        }
        match &names {
            Some(n) if *n != steps.env_names => return Ok(None),
            Some(_) => {}
            None => names = Some(steps.env_names.clone()),
        }
        for o in 0..steps.observations {
            values.extend_from_slice(steps.env_state(o));
        }
    }
    Ok(names.map(|names| EnvTargets { names, values }))
}

/// [`env_targets`] of a run's held-out episodes, read once when the run starts. A failure costs
/// the run's reports their read-out, said on stderr unless `quiet`, not the run.
pub fn held_env(catalog: &Catalog, held: Option<&ReplayBuffer>, quiet: bool) -> Option<EnvTargets> {
    match env_targets(catalog, held?) {
        Ok(env) => env,
        Err(e) => {
            if !quiet {
                eprintln!("the model reports will have no read-out of the objects: {e}");
            }
            None
        }
    }
}

/// The complete evaluation episodes of checkpoint `ckpt_id` (`RUN@STEP`) in the catalog whose
/// files are in this home (a run restored from a reproduction ledger has its episodes'
/// metadata here, but their files stayed in the home that recorded them).
pub fn evaluation_ids(catalog: &Catalog, ckpt_id: &str) -> Result<Vec<String>, LearnError> {
    let q = fowm_catalog::Query::parse(&format!("checkpoint={ckpt_id} tag=eval status=complete"))?;
    let mut ids = Vec::new();
    for r in catalog.query(&q, None)? {
        let file = catalog.get(&r.id)?.meta.file;
        if catalog.resolve_path(&file).is_file() {
            ids.push(r.id);
        }
    }
    Ok(ids)
}

/// The report of the checkpoint at `path` (a sidecar) on the held-out episodes its run
/// recorded and on every evaluation episode of it in the catalog, planning with λ `lambda` when
/// given, written under its run. Returns the report and its folder.
pub fn diagnose_checkpoint(
    catalog: &Catalog,
    path: &Path,
    device: Device,
    lambda: Option<f64>,
) -> Result<(ModelReport, PathBuf), LearnError> {
    let actor = Actor::from_checkpoint(path, device, lambda, true)?;
    report_on(catalog, &actor, path, None)
}

/// The report of `actor`, the checkpoint at `path` acting as it did, on the held-out episodes
/// its run recorded and on evaluation episodes `evals` (default: every evaluation episode of the
/// checkpoint in the catalog), written under its run. A policy's episodes get no planning
/// figure. Returns the report and its folder.
pub fn report_on(
    catalog: &Catalog,
    actor: &Actor,
    path: &Path,
    evals: Option<&[String]>,
) -> Result<(ModelReport, PathBuf), LearnError> {
    // The weights are in the actor; the run, step and configuration in the sidecar.
    let (meta, config) = checkpoint::sidecar(path)?;
    let run = catalog.run(&meta.run)?;
    let task = run
        .task
        .clone()
        .ok_or_else(|| LearnError::Run(format!("run {} names no task to report on", run.name)))?;
    let settings = settings_of(&config, &task, actor.acting())?;
    let held_ids = catalog
        .holdout(&run.name)?
        .map(|h| h.episodes)
        .unwrap_or_default();
    let held = episodes_buffer(catalog, &held_ids, &meta.layout)?;
    let env = match &held {
        Some(b) => env_targets(catalog, b)?,
        None => None,
    };
    let ckpt_id = format!("{}@{}", meta.run, meta.step);
    let eval_ids = match evals {
        Some(ids) => ids.to_vec(),
        None => evaluation_ids(catalog, &ckpt_id)?,
    };
    let ev = episodes_buffer(catalog, &eval_ids, &meta.layout)?;
    let model = &actor.agent().model;
    let report = ModelReport::measure(
        model,
        &ckpt_id,
        &task,
        held.as_ref().map(|episodes| HeldOut {
            episodes,
            env: env.as_ref(),
        }),
        ev.as_ref(),
        &settings,
        model.vars.device(),
    )
    .with_starts(starts_of(catalog, &task, &eval_ids)?);
    let root = path
        .parent()
        .and_then(Path::parent)
        .unwrap_or(Path::new("."));
    let out = write_report(&report, &RunDir::new(root), meta.step)?;
    Ok((report, out))
}

/// What a run measures its model in memory with, at each evaluation.
#[derive(Debug, Clone, Copy)]
pub struct InRun<'a> {
    /// The run's configuration.
    pub cfg: &'a TrainConfig,
    /// Its task.
    pub task: &'a str,
    /// The model's inputs.
    pub layout: &'a Layout,
    /// Its held-out episodes, laid out as `layout`, with their environment state read once
    /// ([`held_env`]) (`None`: it holds none out).
    pub held: Option<HeldOut<'a>>,
    /// Its run directory.
    pub dir: &'a RunDir,
}

/// Measures `model` (checkpoint `ckpt_id`, after `step` updates) on the run's held-out episodes
/// and the evaluation episodes `eval_ids`, and writes the report under the run; returns it.
pub fn report_now(
    catalog: &Catalog,
    run: &InRun<'_>,
    model: &Told,
    ckpt_id: &str,
    step: u64,
    eval_ids: &[String],
) -> Result<ModelReport, LearnError> {
    let settings = settings_of(run.cfg, run.task, acting_of(run.cfg))?;
    let ev = episodes_buffer(catalog, eval_ids, run.layout)?;
    let report = ModelReport::measure(
        model,
        ckpt_id,
        run.task,
        run.held,
        ev.as_ref(),
        &settings,
        model.vars.device(),
    )
    .with_starts(starts_of(catalog, run.task, eval_ids)?);
    write_report(&report, run.dir, step)?;
    Ok(report)
}

/// The report's folder under `dir`: `reports/STEP`.
pub fn report_dir(dir: &RunDir, step: u64) -> PathBuf {
    dir.root.join("reports").join(step.to_string())
}

/// Writes `report` as `report.json`, `report.md` and its plots into `reports/STEP` under `dir`;
/// returns the folder.
pub fn write_report(report: &ModelReport, dir: &RunDir, step: u64) -> Result<PathBuf, LearnError> {
    let out = report_dir(dir, step);
    std::fs::create_dir_all(&out).map_err(LearnError::io(&out))?;
    let mut plots: Vec<(&str, &str)> = Vec::new();
    let diagonal = |lo: f64, hi: f64| Series::new("ideal", vec![(lo, lo), (hi, hi)]);
    let range = |pts: &[(f64, f64)]| {
        let lo = pts
            .iter()
            .flat_map(|p| [p.0, p.1])
            .fold(f64::INFINITY, f64::min);
        let hi = pts
            .iter()
            .flat_map(|p| [p.0, p.1])
            .fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    let bins = |c: &crate::diagnosis::figures::Calibration| -> Vec<(f64, f64)> {
        c.bins.iter().map(|b| (b.predicted, b.obtained)).collect()
    };
    let mut values = Vec::new();
    if let Some(q) = &report.q {
        values.push(Series::new("mean Q", bins(q)));
    }
    if let Some(v) = &report.v {
        values.push(Series::new("V", bins(v)));
    }
    if !values.is_empty() {
        let all: Vec<(f64, f64)> = values.iter().flat_map(|s| s.points.clone()).collect();
        let (lo, hi) = range(&all);
        values.push(diagonal(lo, hi));
        write_chart(
            &out,
            "values.png",
            "values against the return obtained",
            "predicted (bin mean)",
            "obtained (bin mean)",
            values,
        )?;
        plots.push(("values", "values.png"));
    }
    if !report.dynamics.is_empty() {
        let s = Series::new(
            "latent MSE / variance",
            report
                .dynamics
                .iter()
                .map(|c| (c.steps as f64, c.relative))
                .collect(),
        );
        write_chart(
            &out,
            "dynamics.png",
            "latent consistency error",
            "steps predicted",
            "relative error",
            vec![s],
        )?;
        plots.push(("dynamics", "dynamics.png"));
    }
    if let Some(p) = &report.planning {
        let pts = bins(&p.calibration);
        let (lo, hi) = range(&pts);
        let s = Series::new("expected G", pts);
        write_chart(
            &out,
            "planning.png",
            "plans: expected against obtained",
            "expected (bin mean)",
            "obtained (bin mean)",
            vec![s, diagonal(lo, hi)],
        )?;
        plots.push(("planning", "planning.png"));
    }
    let md = out.join("report.md");
    std::fs::write(&md, report.markdown(&plots)).map_err(LearnError::io(&md))?;
    let js = out.join("report.json");
    let text = serde_json::to_string_pretty(report).expect("a report serialises");
    std::fs::write(&js, text).map_err(LearnError::io(&js))?;
    Ok(out)
}

/// Writes one of the report's charts as `FILE` (PNG, which `report.md` shows) and as SVG beside
/// it (which the web application's run page shows).
fn write_chart(
    out: &Path,
    file: &str,
    title: &str,
    x: &str,
    y: &str,
    series: Vec<Series>,
) -> Result<(), LearnError> {
    let mut chart = Chart::new(title, x, y).size(640, 360);
    chart.series = series;
    plot::write_chart(&chart, &out.join(file).with_extension(""))?;
    Ok(())
}
