//! Offline pretraining from a catalog selection: the replay buffer of the subset or query, the
//! configured number of updates with a live progress line, periodic evaluation on a rig,
//! metrics (CSV and JSONL) and plots (PNG), and checkpoints (safetensors with the configuration
//! beside them) recorded in the catalog under the run, which names the subset and its content
//! hash. `resume` continues a crashed or stopped run from its latest checkpoint with the same
//! data, weights, optimiser moments, priorities and random draws it would have had.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use tch::{Device, Kind, Tensor};

use fowm_catalog::lineage::OFFLINE_QUERY;
use fowm_catalog::{Catalog, Run, RunKind};
use fowm_convert::{BufferOptions, ReplayBuffer, Selection};
use fowm_record::recorder::Recorder;
use fowm_record::rig::Rig;

use crate::actor::{Acting, Actor};
use crate::agent::Agent;
use crate::checkpoint::{self, CheckpointMeta};
use crate::config::TrainConfig;
use crate::error::LearnError;
use crate::evaluate::{evaluate, EvalOptions, EvalSummary};
use crate::inputs::Layout;
use crate::metrics::{Metrics, Row};
use crate::plot::{Chart, Series};
use crate::progress::ProgressBar;
use crate::replay::Prioritized;
use crate::trainer::Trainer;

/// What to pretrain.
#[derive(Debug, Clone)]
pub struct PretrainJob {
    /// The run's name (catalog and metadata).
    pub name: String,
    /// The run directory.
    pub out: PathBuf,
    /// The task trained for; every selected episode must be of it.
    pub task: String,
    /// The offline data.
    pub selection: Selection,
    /// The configuration.
    pub cfg: TrainConfig,
    /// Where tensors live.
    pub device: Device,
    /// Continue the run in `out` from its latest checkpoint.
    pub resume: bool,
    /// How the buffer is loaded (its image size and cameras are set from the configuration).
    pub buffer: BufferOptions,
    /// No progress line.
    pub quiet: bool,
}

/// Where evaluation runs during training.
pub struct Evaluation<'a> {
    /// Records the evaluation episodes.
    pub recorder: &'a mut Recorder,
    /// The rig, set up for the task.
    pub rig: &'a mut dyn Rig,
    /// Episodes per evaluation.
    pub episodes: usize,
}

/// What a pretraining run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PretrainReport {
    /// The run.
    pub run: String,
    /// Updates done in total.
    pub steps: u64,
    /// Updates this invocation did.
    pub steps_now: u64,
    /// Updates per second this invocation.
    pub updates_per_s: f64,
    /// The latest checkpoint's sidecar.
    pub checkpoint: PathBuf,
    /// Every evaluation: (updates, summary).
    pub evaluations: Vec<(u64, EvalSummary)>,
    /// The data's content hash.
    pub subset_hash: String,
    /// Transitions in the offline buffer.
    pub transitions: usize,
    /// Whether a stop request ended it before `offline_steps`.
    pub stopped: bool,
}

/// The files of a run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// Its root.
    pub root: PathBuf,
}

impl RunDir {
    /// The run directory at `root`.
    pub fn new(root: &Path) -> Self {
        RunDir {
            root: root.to_path_buf(),
        }
    }
    /// Checkpoints.
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }
    /// Plots.
    pub fn plots(&self) -> PathBuf {
        self.root.join("plots")
    }
    /// The configuration as run.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    /// Metrics files.
    pub fn metrics(&self) -> Metrics {
        Metrics::new(&self.root)
    }
}

/// Loads the buffer of `selection` for `cfg`'s inputs, checking every episode is of `task`.
pub fn load_buffer(
    catalog: &Catalog,
    selection: &Selection,
    task: &str,
    cfg: &TrainConfig,
    opts: &BufferOptions,
) -> Result<(ReplayBuffer, fowm_convert::LoadInfo), LearnError> {
    let resolved = selection.resolve(catalog)?;
    let other: Vec<String> = resolved
        .members
        .iter()
        .filter(|m| m.meta.task != task)
        .map(|m| format!("{} ({})", m.id, m.meta.task))
        .collect();
    if !other.is_empty() {
        return Err(LearnError::Data(format!(
            "{selection} holds episodes of other tasks than {task}: {}",
            other.join(", ")
        )));
    }
    let opts = BufferOptions {
        image_size: cfg.model.image_size as usize,
        cameras: (!cfg.model.use_images).then(Vec::new),
        ..opts.clone()
    };
    Ok(ReplayBuffer::from_selection(catalog, selection, &opts)?)
}

/// A fresh agent for `layout` under `cfg`, seeded by the configuration.
pub fn new_agent(cfg: &TrainConfig, layout: &Layout, device: Device) -> Result<Agent, LearnError> {
    tch::manual_seed(cfg.train.seed as i64);
    let mc = cfg.model_config(
        layout.cameras.len(),
        (layout.state_dim > 0).then_some(layout.state_dim as i64),
        layout.action_dim as i64,
    );
    Ok(Agent::new(mc, cfg.agent_config(), device)?)
}

/// How the configuration acts.
pub fn acting_of(cfg: &TrainConfig) -> Acting {
    if cfg.train.algorithm.plans() {
        Acting::Plan(cfg.planner_config())
    } else {
        Acting::Policy
    }
}

/// Saves a checkpoint of `trainer` and records it in the catalog; returns the sidecar path and
/// the checkpoint's catalog id.
pub fn save_checkpoint(
    trainer: &Trainer,
    run: &str,
    dir: &RunDir,
    layout: &Layout,
    trials: u64,
    catalog: &mut Catalog,
) -> Result<(PathBuf, String), LearnError> {
    let mut tensors = trainer.agent.state();
    tensors.push((
        "replay.offline.priorities".into(),
        Tensor::from_slice(trainer.offline.priorities()),
    ));
    if let Some(o) = &trainer.online {
        tensors.push((
            "replay.online.priorities".into(),
            Tensor::from_slice(o.priorities()),
        ));
    }
    let meta = CheckpointMeta {
        format: checkpoint::FORMAT.into(),
        run: run.to_string(),
        step: trainer.agent.step,
        trials,
        layout: layout.clone(),
        config: toml::to_string(&trainer.cfg).expect("config serialises"),
        tensors: String::new(),
        content_hash: String::new(),
        saved_at: fowm_schemas::Timestamp::now().to_string(),
    };
    let (path, meta) = checkpoint::save(&dir.checkpoints(), &meta, &tensors)?;
    let id = catalog_checkpoint(catalog, &path, &meta)?;
    Ok((path, id))
}

/// Records the checkpoint `meta` (sidecar at `path`) in the catalog unless it is there already;
/// returns its id. A resume calls it for the checkpoint it starts from: a crash between writing
/// the sidecar and its catalog row would otherwise leave a checkpoint that trials and later
/// checkpoints follow but the catalog does not know.
pub fn catalog_checkpoint(
    catalog: &mut Catalog,
    path: &Path,
    meta: &CheckpointMeta,
) -> Result<String, LearnError> {
    let id = format!("{}@{}", meta.run, meta.step);
    let known = catalog
        .checkpoints(&meta.run)?
        .into_iter()
        .any(|c| c.id == id);
    if !known {
        catalog.add_checkpoint(
            &meta.run,
            meta.step,
            &path.to_string_lossy(),
            Some(&meta.content_hash),
            Some(&id),
        )?;
    }
    Ok(id)
}

/// Restores a trainer from checkpoint `l` (read from `path`, which errors name): weights,
/// moments and step always; the offline and online buffers' priorities when asked and saved.
pub fn restore_loaded(
    trainer: &mut Trainer,
    l: &checkpoint::Loaded,
    path: &Path,
    offline_priorities: bool,
    online_priorities: bool,
) -> Result<(), LearnError> {
    let at = |e: String| LearnError::Run(format!("{}: {e}", path.display()));
    trainer.agent.load_state(&l.tensors, false).map_err(at)?;
    let prio = |t: &Tensor| Vec::<f64>::try_from(t.to_kind(Kind::Double)).expect("priorities");
    if let (true, Some(p)) = (
        offline_priorities,
        l.tensors.get("replay.offline.priorities"),
    ) {
        trainer.offline.set_priorities(prio(p)).map_err(at)?;
    }
    if let (true, Some(p), Some(o)) = (
        online_priorities,
        l.tensors.get("replay.online.priorities"),
        trainer.online.as_mut(),
    ) {
        o.set_priorities(prio(p)).map_err(at)?;
    }
    Ok(())
}

/// A copy of the trainer's current model that acts as `cfg` says (planning or the policy;
/// `eval` drops the exploration noise), named after checkpoint `ckpt_id`. It comes from the
/// weights in memory, so training and acting never share a model.
pub fn acting_copy(
    trainer: &Trainer,
    cfg: &TrainConfig,
    layout: &Layout,
    ckpt_id: &str,
    eval: bool,
) -> Result<Actor, LearnError> {
    let device = trainer.agent.model.vars.device();
    let mut agent = Agent::new(trainer.agent.model.cfg.clone(), cfg.agent_config(), device)?;
    let weights = trainer.agent.state().into_iter().collect();
    agent
        .load_state(&weights, true)
        .map_err(|e| LearnError::Options(format!("copying the model to act: {e}")))?;
    Ok(Actor::new(
        agent,
        layout.clone(),
        acting_of(cfg),
        eval,
        format!("checkpoint:{ckpt_id}"),
    ))
}

/// Redraws the run's plots from its metrics: `losses.png` and `eval_success.png`.
pub fn write_plots(dir: &RunDir, x_key: &str, x_label: &str) -> Result<(), LearnError> {
    let m = dir.metrics();
    let train = m.rows("train")?;
    let num = |o: &serde_json::Map<String, serde_json::Value>, k: &str| {
        o.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN)
    };
    let series = |rows: &[serde_json::Map<String, serde_json::Value>], x: &str, keys: &[&str]| {
        keys.iter()
            .map(|k| Series {
                name: k.to_string(),
                points: rows.iter().map(|r| (num(r, x), num(r, k))).collect(),
            })
            .collect::<Vec<_>>()
    };
    if !train.is_empty() {
        Chart {
            title: "training losses".into(),
            x_label: "updates".into(),
            y_label: "loss (log)".into(),
            log_y: true,
            y_range: None,
            series: series(
                &train,
                "step",
                &["consistency", "reward", "q_value", "v_value", "pi", "total"],
            ),
        }
        .write_png(&dir.plots().join("losses.png"))?;
    }
    let eval = m.rows("eval")?;
    if !eval.is_empty() {
        Chart {
            title: "evaluation success".into(),
            x_label: x_label.into(),
            y_label: "success %".into(),
            log_y: false,
            y_range: Some((0.0, 100.0)),
            series: series(&eval, x_key, &["success_rate"]),
        }
        .write_png(&dir.plots().join("eval_success.png"))?;
    }
    Ok(())
}

/// The checkpoints in a run directory; a directory that already holds a run is refused unless
/// `resume`.
pub fn existing_checkpoints(dir: &RunDir, resume: bool) -> Result<Vec<(u64, PathBuf)>, LearnError> {
    let existing = checkpoint::list(&dir.checkpoints())?;
    if !resume && (!existing.is_empty() || dir.metrics().jsonl_path().exists()) {
        return Err(LearnError::Run(format!(
            "{} already holds a run; pass --resume to continue it, or choose another --out",
            dir.root.display()
        )));
    }
    Ok(existing)
}

/// Records `run` in the catalog, or when resuming checks that the catalogued run of that name
/// used offline data with the same hash; then creates the run directory with its
/// `config.toml`. A name already taken is refused unless resuming.
pub fn open_run(
    catalog: &mut Catalog,
    dir: &RunDir,
    run: &Run,
    resume: bool,
    data: &dyn std::fmt::Display,
) -> Result<(), LearnError> {
    match catalog.run(&run.name) {
        Ok(_) if !resume => {
            return Err(LearnError::Run(format!(
                "the catalog already has a run named {}; choose another name or --resume",
                run.name
            )))
        }
        Ok(r) => {
            if let (Some(was), Some(now)) = (&r.subset_hash, &run.subset_hash) {
                if was != now {
                    return Err(LearnError::Run(format!(
                        "run {} used data with hash {was}, but {data} now hashes to {now}: \
                         resuming would mix data; start a new run",
                        run.name
                    )));
                }
            }
        }
        Err(fowm_catalog::CatalogError::NoSuchRun(_)) => {
            catalog.create_run(run)?;
        }
        Err(e) => return Err(e.into()),
    }
    std::fs::create_dir_all(&dir.root).map_err(LearnError::io(&dir.root))?;
    let text = run.config.clone().unwrap_or_default();
    std::fs::write(dir.config(), text).map_err(LearnError::io(&dir.config()))?;
    Ok(())
}

/// The subset a run's offline data is, if it is one.
pub fn offline_subset(selection: &Selection) -> Option<String> {
    match selection {
        Selection::Subset(s) => Some(s.clone()),
        Selection::Query(_) => None,
    }
}

/// A run's notes for its offline data: a query is recorded there (a subset has its own column),
/// so that lineage and `finetune --from` can read it back.
pub fn offline_notes(selection: &Selection) -> Option<String> {
    match selection {
        Selection::Query(q) => Some(format!("{OFFLINE_QUERY}{q}")),
        Selection::Subset(_) => None,
    }
}

/// The metrics row of an evaluation after `trials` online trials (0 offline).
pub fn eval_row(step: u64, trials: u32, s: &EvalSummary, lambda: f64, checkpoint: &str) -> Row {
    Row {
        kind: "eval",
        step,
        fields: vec![
            ("trials", trials.into()),
            ("episodes", s.episodes.into()),
            ("successes", s.successes.into()),
            ("success_rate", s.success_rate.into()),
            ("mean_return", s.mean_return.into()),
            ("lambda", lambda.into()),
            ("checkpoint", checkpoint.into()),
        ],
    }
}

/// Runs (or resumes) a pretraining job.
pub fn pretrain(
    job: &PretrainJob,
    catalog: &mut Catalog,
    mut eval: Option<Evaluation<'_>>,
    stop: &AtomicBool,
) -> Result<PretrainReport, LearnError> {
    let dir = RunDir::new(&job.out);
    let existing = existing_checkpoints(&dir, job.resume)?;
    let (mut buffer, info) =
        load_buffer(catalog, &job.selection, &job.task, &job.cfg, &job.buffer)?;
    let subset_hash = buffer.content_hash.clone().unwrap_or_default();
    let layout = Layout::of_buffer(
        &buffer,
        job.cfg.model.use_images,
        job.cfg.model.normalize_state,
    );
    layout.normalize_states(&mut buffer.states);
    if !job.quiet {
        eprintln!(
            "data: {} ({} episodes, {} transitions, {}{}), hash {}",
            job.selection,
            buffer.episodes.len(),
            buffer.transitions(),
            if layout.cameras.is_empty() {
                "state only".to_string()
            } else {
                format!(
                    "cameras {} at {} px",
                    layout.cameras.join("+"),
                    layout.image_size
                )
            },
            if info.cache_hit {
                ", from the cache"
            } else {
                ""
            },
            subset_hash
        );
    }
    open_run(
        catalog,
        &dir,
        &Run {
            name: job.name.clone(),
            kind: RunKind::Pretrain,
            task: Some(job.task.clone()),
            config: Some(toml::to_string(&job.cfg).expect("config serialises")),
            offline_subset: offline_subset(&job.selection),
            subset_hash: Some(subset_hash.clone()),
            parent_run: None,
            created_at: String::new(),
            notes: offline_notes(&job.selection),
        },
        job.resume,
        &job.selection,
    )?;

    let agent = new_agent(&job.cfg, &layout, job.device)?;
    let transitions = buffer.transitions();
    let offline = Prioritized::offline(buffer, &job.cfg.replay);
    let mut trainer = Trainer::new(agent, offline, job.cfg.clone());
    let mut last_ckpt = None;
    if job.resume {
        if let Some((step, path)) = existing.last() {
            let l = checkpoint::load(path)?;
            restore_loaded(&mut trainer, &l, path, true, true)?;
            catalog_checkpoint(catalog, path, &l.meta)?;
            dir.metrics().truncate_after(*step)?;
            last_ckpt = Some(path.clone());
            if !job.quiet {
                eprintln!("resuming {} from {}", job.name, path.display());
            }
        }
    }
    let total = job.cfg.train.offline_steps;
    let start = trainer.agent.step;
    let every = job.cfg.train.eval_every.max(1);
    let metrics = dir.metrics();
    let mut bar = ProgressBar::new("pretrain", start, total, job.quiet);
    let started = Instant::now();
    let mut evaluations = Vec::new();
    let mut window: Vec<f64> = Vec::new();
    let mut stopped = false;
    let eval_at = |trainer: &Trainer,
                   ckpt_id: &str,
                   bar: &ProgressBar,
                   eval: &mut Option<Evaluation<'_>>|
     -> Result<Option<EvalSummary>, LearnError> {
        let Some(ev) = eval.as_mut() else {
            return Ok(None);
        };
        let mut actor = acting_copy(trainer, &job.cfg, &layout, ckpt_id, true)?;
        let mut extra = serde_json::Map::new();
        extra.insert("lambda".into(), job.cfg.planner.lambda.into());
        let s = evaluate(
            ev.recorder,
            ev.rig,
            &mut actor,
            &EvalOptions {
                episodes: ev.episodes,
                first: 0,
                run: Some(job.name.clone()),
                checkpoint: Some(ckpt_id.to_string()),
                max_steps: None,
                seed: 0,
                extra,
            },
            stop,
        )?;
        if s.stopped {
            // A partial evaluation is not logged as if it were a success rate at the full count.
            bar.note(&format!(
                "eval at {} updates stopped after {} of {} episodes; not logged",
                trainer.agent.step, s.episodes, ev.episodes
            ));
            return Ok(None);
        }
        bar.note(&format!(
            "eval at {} updates: {}/{} successful ({:.0} %), mean return {:.2}",
            trainer.agent.step, s.successes, s.episodes, s.success_rate, s.mean_return
        ));
        metrics.append(&eval_row(
            trainer.agent.step,
            0,
            &s,
            job.cfg.planner.lambda,
            ckpt_id,
        ))?;
        Ok(Some(s))
    };
    while trainer.agent.step < total {
        if stop.load(Ordering::SeqCst) {
            stopped = true;
            break;
        }
        let s = trainer.update();
        let step = trainer.agent.step;
        window.push(s.total);
        let log_every = (every / 10).clamp(1, 100);
        if step % log_every == 0 || step == total {
            let ups = bar.rate(step);
            metrics.append(&Row {
                kind: "train",
                step,
                fields: vec![
                    ("wall_s", started.elapsed().as_secs_f64().into()),
                    ("updates_per_s", ups.into()),
                    ("consistency", s.consistency.into()),
                    ("reward", s.reward.into()),
                    ("q_value", s.q_value.into()),
                    ("v_value", s.v_value.into()),
                    ("pi", s.pi.into()),
                    ("total", s.total.into()),
                    ("grad_norm", s.grad_norm.into()),
                ],
            })?;
            let mean = window.iter().sum::<f64>() / window.len().max(1) as f64;
            window.clear();
            bar.update(step, &format!("loss {mean:.4}"));
        }
        if step % every == 0 || step == total {
            let (path, id) = save_checkpoint(&trainer, &job.name, &dir, &layout, 0, catalog)?;
            last_ckpt = Some(path);
            if let Some(s) = eval_at(&trainer, &id, &bar, &mut eval)? {
                evaluations.push((step, s));
            }
            write_plots(&dir, "step", "updates")?;
        }
    }
    bar.finish();
    let step = trainer.agent.step;
    if last_ckpt.is_none() || stopped {
        let (path, _) = save_checkpoint(&trainer, &job.name, &dir, &layout, 0, catalog)?;
        last_ckpt = Some(path);
    }
    write_plots(&dir, "step", "updates")?;
    let secs = started.elapsed().as_secs_f64();
    Ok(PretrainReport {
        run: job.name.clone(),
        steps: step,
        steps_now: step - start,
        updates_per_s: (step - start) as f64 / secs.max(1e-9),
        checkpoint: last_ckpt.expect("a checkpoint was written"),
        evaluations,
        subset_hash,
        transitions,
        stopped,
    })
}
