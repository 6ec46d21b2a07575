//! What every run (pretraining, finetuning, cloning) is made of: its directory, the replay
//! buffer of its offline selection, a fresh agent, checkpoints saved and catalogued, a loaded
//! checkpoint restored, an acting copy of the model for evaluation, plots of its metrics, the
//! catalog run it writes into, and the evaluation row its metrics record.

use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

use fowm_catalog::lineage::OFFLINE_QUERY;
use fowm_catalog::{Catalog, Holdout, Run};
use fowm_convert::{BufferOptions, ReplayBuffer, Selection};

use crate::config::TrainConfig;
use crate::data::holdout;
use crate::data::inputs::Layout;
use crate::data::trainer::Trainer;
use crate::error::LearnError;
use crate::model::agent::Agent;
use crate::runs::actor::{Acting, Actor};
use crate::runs::checkpoint::{self, CheckpointMeta};
use crate::runs::evaluate::EvalSummary;
use crate::runs::metrics::{Metrics, Row};
use fowm_plot::{Chart, Series};

use crate::runs::plot::write_chart;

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

/// A run's offline data: the episodes it trains on and those it holds out.
#[derive(Debug)]
pub struct LoadedData {
    /// The episodes to train on.
    pub train: ReplayBuffer,
    /// The held-out episodes (`train.holdout` of them by id hash), for the model report.
    pub held_out: ReplayBuffer,
    /// The split as the catalog records it.
    pub holdout: Holdout,
    /// How the load went.
    pub info: fowm_convert::LoadInfo,
}

/// Loads the buffer of `selection` for `cfg`'s inputs, checking every episode is of `task`, and
/// splits off its held-out episodes. A selection whose every episode would be held out is
/// refused, naming it. The progress line of the load shows unless `quiet`.
pub fn load_buffer(
    catalog: &Catalog,
    selection: &Selection,
    task: &str,
    cfg: &TrainConfig,
    opts: &BufferOptions,
    quiet: bool,
) -> Result<LoadedData, LearnError> {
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
        env_state: cfg.model.use_env_state,
        ..opts.clone()
    };
    // Reading a few hundred episode files takes a while the first time (the cache makes later
    // runs instant): show it like every other long job.
    let mut line = fowm_progress::Progress::new("buffer", quiet);
    let (mut train, info) = ReplayBuffer::from_selection_with_progress(
        catalog,
        selection,
        &opts,
        &mut |done, total| line.update(done, total, "episodes"),
    )?;
    line.finish();
    let (held_out, holdout) = holdout::split(&mut train, cfg.train.holdout);
    if train.episodes.is_empty() {
        return Err(LearnError::Data(format!(
            "every episode of {selection} ({}) falls in the held-out share train.holdout = {}; \
             select more episodes or lower it",
            holdout.episodes.len(),
            cfg.train.holdout
        )));
    }
    Ok(LoadedData {
        train,
        held_out,
        holdout,
        info,
    })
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
        Acting::Plan(cfg.planner)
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

/// Redraws the run's plots from its metrics: `losses` (log scale) and `eval_success`, each as
/// SVG and PNG under `plots/`.
pub fn write_plots(dir: &RunDir, x_key: &str, x_label: &str) -> Result<(), LearnError> {
    let m = dir.metrics();
    let train = m.rows("train")?;
    let num = |o: &serde_json::Map<String, serde_json::Value>, k: &str| {
        o.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN)
    };
    let series = |rows: &[serde_json::Map<String, serde_json::Value>], x: &str, k: &str| {
        Series::new(k, rows.iter().map(|r| (num(r, x), num(r, k))).collect())
    };
    if !train.is_empty() {
        let mut chart = Chart::new("training losses", "updates", "loss (log)")
            .size(760, 340)
            .log_y();
        for k in ["consistency", "reward", "q_value", "v_value", "pi", "total"] {
            chart = chart.with(series(&train, "step", k));
        }
        write_chart(&chart, &dir.plots().join("losses"))?;
    }
    let eval = m.rows("eval")?;
    if !eval.is_empty() {
        let chart = Chart::new("evaluation success", x_label, "success (%)")
            .size(760, 340)
            .y_range(0.0, 100.0)
            .with(series(&eval, x_key, "success_rate"));
        write_chart(&chart, &dir.plots().join("eval_success"))?;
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

/// Records `run` in the catalog with its held-out split, or when resuming checks that the
/// catalogued run of that name used offline data with the same hash and held out the same
/// episodes; then creates the run directory with its
/// `config.toml`. A name already taken is refused unless resuming.
pub fn open_run(
    catalog: &mut Catalog,
    dir: &RunDir,
    run: &Run,
    holdout: Option<&Holdout>,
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
            if let Some(h) = holdout {
                catalog.set_holdout(&run.name, h)?;
            }
        }
        Err(e) => return Err(e.into()),
    }
    if let (true, Some(now)) = (resume, holdout) {
        match catalog.holdout(&run.name)? {
            Some(was) if was.episodes != now.episodes => {
                return Err(LearnError::Run(format!(
                    "run {} held out {} episodes (train.holdout = {}), but now {} \
                     (train.holdout = {}): resuming would train on episodes its report is \
                     measured on; start a new run",
                    run.name,
                    was.episodes.len(),
                    was.share,
                    now.episodes.len(),
                    now.share
                )))
            }
            Some(_) => {}
            None => catalog.set_holdout(&run.name, now)?,
        }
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
