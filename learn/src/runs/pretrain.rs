//! Offline pretraining from a catalog selection: the replay buffer of the subset or query, the
//! configured number of updates with a live progress line, periodic evaluation on a rig,
//! metrics (CSV and JSONL) and plots (PNG), and checkpoints (safetensors with the configuration
//! beside them) recorded in the catalog under the run, which names the subset and its content
//! hash. `resume` continues a crashed or stopped run from its latest checkpoint with the same
//! data, weights, optimiser moments, priorities and random draws it would have had.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use tch::Device;

use fowm_catalog::{Catalog, Run, RunKind};
use fowm_convert::{BufferOptions, Selection};
use fowm_record::acting::{lock_path, TrainingYield};
use fowm_record::recorder::Recorder;
use fowm_record::rig::Rig;

use crate::config::TrainConfig;
use crate::data::inputs::Layout;
use crate::data::replay::Prioritized;
use crate::data::trainer::Trainer;
use crate::diagnosis::report::HeldOut;
use crate::error::LearnError;
use crate::runs::checkpoint::{self};
use crate::runs::diagnose::{held_env, report_now, InRun};
use crate::runs::evaluate::{evaluate, EvalOptions, EvalSummary};
use crate::runs::metrics::Row;
use crate::runs::scaffold::{
    acting_copy, catalog_checkpoint, eval_row, existing_checkpoints, load_buffer, new_agent,
    offline_notes, offline_subset, open_run, restore_loaded, save_checkpoint, write_plots, RunDir,
};
use fowm_progress::ProgressBar;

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

/// Runs (or resumes) a pretraining job.
pub fn pretrain(
    job: &PretrainJob,
    catalog: &mut Catalog,
    mut eval: Option<Evaluation<'_>>,
    stop: &AtomicBool,
) -> Result<PretrainReport, LearnError> {
    let dir = RunDir::new(&job.out);
    let existing = existing_checkpoints(&dir, job.resume)?;
    let loaded = load_buffer(
        catalog,
        &job.selection,
        &job.task,
        &job.cfg,
        &job.buffer,
        job.quiet,
    )?;
    let (mut buffer, info, mut held_out) = (loaded.train, loaded.info, loaded.held_out);
    let subset_hash = buffer.content_hash.clone().unwrap_or_default();
    let layout = Layout::of_buffer(
        &buffer,
        job.cfg.model.use_images,
        job.cfg.model.normalize_state,
    );
    layout.normalize_states(&mut buffer.states);
    layout.normalize_states(&mut held_out.states);
    let held_env = held_env(catalog, Some(&held_out), job.quiet);
    if !job.quiet {
        eprintln!(
            "data: {} ({} episodes, {} held out, {} transitions, {}{}), hash {}",
            job.selection,
            buffer.episodes.len(),
            held_out.episodes.len(),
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
        Some(&loaded.holdout),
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
            &EvalOptions::of_checkpoint(&job.name, ckpt_id, ev.episodes, 0, extra),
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
        let in_run = InRun {
            cfg: &job.cfg,
            task: &job.task,
            layout: &layout,
            held: Some(HeldOut {
                episodes: &held_out,
                env: held_env.as_ref(),
            }),
            dir: &dir,
        };
        let step = trainer.agent.step;
        // A report that cannot be made is said, not fatal: the run and its evaluation stand.
        match report_now(
            ev.recorder.catalog(),
            &in_run,
            &trainer.agent.model,
            ckpt_id,
            step,
            &s.ids,
        ) {
            Ok(r) => bar.note(&r.summary()),
            Err(e) => bar.note(&format!("no model report at {step} updates: {e}")),
        }
        Ok(Some(s))
    };
    // Pretraining is batch work: it gives way to any episode acting in real time on this
    // machine (record/src/acting.rs), whose control steps would otherwise overrun.
    let mut yielding = TrainingYield::new(lock_path().as_deref());
    while trainer.agent.step < total {
        if stop.load(Ordering::SeqCst) {
            stopped = true;
            break;
        }
        let waited = yielding.wait(stop, || {
            bar.note("pretraining waits: another process is acting in real time on this machine")
        });
        if !waited.is_zero() {
            bar.note(&format!(
                "pretraining goes on after {:.0} s",
                waited.as_secs_f64()
            ));
            continue;
        }
        let s = trainer.update();
        let step = trainer.agent.step;
        window.push(s.total);
        let log_every = (every / 10).clamp(1, 100);
        if step.is_multiple_of(log_every) || step == total {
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
        if step.is_multiple_of(every) || step == total {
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
