//! Online finetuning on a rig (docs/learning-algorithm.md §5, online phase): each training
//! trial is one episode acted by the planner with its exploration noise, recorded through the
//! recorder into the catalog (source `online`, linked to the run, the checkpoint that acted and
//! the trial's index), appended to the online buffer, and followed by len(episode)·utd updates
//! on balanced offline/online batches; every K trials the model is evaluated at the task's fixed
//! positions. A checkpoint after every trial records how many trials it has seen, so `resume`
//! rebuilds the online buffer from the run's catalogued trials: none lost, none counted twice.
//! With `learn_while_acting` a trial's updates run on a learner thread while the next trial
//! acts (a real arm is slow, and the cores would idle); the paper's exact alternation stays the
//! default on the sim, and what reproduction uses.
//! With an operator (a real robot) each trial waits for Enter, and keys during a trial abort it
//! (it runs again), stop the run, or mark the outcome; the real rig's reset asks them to set the
//! scene by hand.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use fowm_catalog::lineage::OFFLINE_QUERY;
use fowm_catalog::{Catalog, Run, RunKind};
use fowm_convert::{BufferOptions, ReplayBuffer, Selection, StepOptions};
use fowm_record::observation::STATE_DIM;
use fowm_record::policy::supervised::{wait_between, Supervised, KEYS_HELP};
use fowm_record::policy::teleop::KeySource;
use fowm_record::policy::Policy;
use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::{Rig, Start};
use fowm_schemas::Source;
use fowm_sim::task::TaskSpec;

use crate::config::TrainConfig;
use crate::data::inputs::Layout;
use crate::data::replay::Prioritized;
use crate::data::trainer::Trainer;
use crate::diagnosis::report::HeldOut;
use crate::error::LearnError;
use crate::runs::checkpoint;
use crate::runs::diagnose::{held_env, report_now, InRun};
use crate::runs::evaluate::{evaluate, EvalOptions, EvalSummary, EVAL_TAG};
use crate::runs::metrics::Row;
use fowm_plot::{Chart, Series};

use crate::runs::plot::write_chart;
use crate::runs::scaffold::{
    acting_copy, catalog_checkpoint, eval_row, existing_checkpoints, load_buffer, new_agent,
    offline_notes, offline_subset, open_run, restore_loaded, save_checkpoint, RunDir,
};
use fowm_progress::ProgressBar;

/// What to finetune: what the user set, and the data, task and configuration resolved from it
/// (by [`FinetuneJob::from_parent`] or [`FinetuneJob::without_parent`]).
#[derive(Debug, Clone)]
pub struct FinetuneJob {
    /// Name, directory, variant, device, trials and schedule.
    pub settings: FinetuneSettings,
    /// The task.
    pub task: String,
    /// The offline data (the pretraining run's, or a query); `None` learns from scratch on
    /// online trials alone (the paper's "TD-MPC from scratch" baseline).
    pub selection: Option<Selection>,
    /// The configuration.
    pub cfg: TrainConfig,
    /// The pretraining run to start from.
    pub from: Option<FromRun>,
}

/// A run a finetuning job starts from.
#[derive(Debug, Clone)]
pub struct FromRun {
    /// Its name.
    pub run: String,
    /// The checkpoint (sidecar) to load: weights, optimiser moments, update count.
    pub checkpoint: PathBuf,
    /// Whether the job's offline data is the run's own (then it must still hash the same).
    pub same_data: bool,
}

/// Opens the operator's keyboard for one trial or one pause between trials (the terminal is in
/// raw mode only while what it returns lives, so progress lines print normally in between).
pub type OperatorKeys = dyn Fn() -> std::io::Result<Box<dyn KeySource>>;

/// What a finetuning run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FinetuneReport {
    /// The run.
    pub run: String,
    /// Trials seen in all (this process and before a resume).
    pub trials: u32,
    /// Of which in this process.
    pub trials_now: u32,
    /// Successful training trials, all of them.
    pub trial_successes: u32,
    /// Updates in all (the pretraining run's included when started from one).
    pub steps: u64,
    /// (trials seen, summary) for every evaluation in this process.
    pub evaluations: Vec<(u32, EvalSummary)>,
    /// The last checkpoint.
    pub checkpoint: PathBuf,
    /// Whether a stop request ended it early.
    pub stopped: bool,
}

/// The notes of a run learning from scratch (no offline data).
pub const SCRATCH_NOTE: &str = "from scratch: online trials only";

/// The query of a run's complete training trials.
pub fn trials_query(run: &str) -> String {
    format!("run={run} source=online status=complete")
}

/// Runs (or resumes) a finetuning job, acting and recording on `rig`.
pub fn finetune(
    job: &FinetuneJob,
    catalog: &mut Catalog,
    recorder: &mut Recorder,
    rig: &mut dyn Rig,
    operator: Option<&OperatorKeys>,
    stop: &AtomicBool,
) -> Result<FinetuneReport, LearnError> {
    let dir = RunDir::new(&job.settings.out);
    let existing = existing_checkpoints(&dir, job.settings.resume)?;
    let (mut buffer, mut held, subset_hash) = offline_buffer(job, catalog, rig)?;
    let parent = parent_checkpoint(job, catalog, subset_hash.as_deref())?;
    let last_ckpt = match existing.last() {
        Some((_, p)) => Some((p.clone(), checkpoint::load(p)?)),
        None => None,
    };
    let mut layout = model_inputs(job, &buffer, parent.as_ref(), last_ckpt.as_ref())?;
    layout.normalize_states(&mut buffer.states);
    if let Some(h) = held.as_mut() {
        layout.normalize_states(&mut h.buffer.states);
    }
    let held_env = held_env(
        catalog,
        held.as_ref().map(|h| &h.buffer),
        job.settings.quiet,
    );
    record_run(
        job,
        catalog,
        &dir,
        subset_hash,
        held.as_ref().map(|h| &h.split),
        parent.as_ref(),
    )?;

    let mut trainer = new_trainer(job, &layout, buffer)?;
    // Trials are read as the offline episodes were: the same cameras (none for a state-only
    // model) at the same size.
    let step_opts = StepOptions {
        image_size: Some(trainer.offline.buffer.image_size),
        cameras: Some(trainer.offline.buffer.cameras.clone()),
    };
    // Trials the catalog holds for this run, by index (complete ones only).
    let mut catalogued = run_trials(catalog, &job.settings.name)?;
    let (mut trials_done, successes_before) = restore(
        job,
        catalog,
        &mut trainer,
        &mut layout,
        &step_opts,
        &mut catalogued,
        last_ckpt.as_ref(),
        parent.as_ref(),
    )?;
    let metrics = dir.metrics();
    metrics.truncate_after(trainer.agent.step)?;
    let (mut ckpt_path, mut ckpt_id) = match &last_ckpt {
        Some((p, l)) => (p.clone(), format!("{}@{}", job.settings.name, l.meta.step)),
        None => save_checkpoint(&trainer, &job.settings.name, &dir, &layout, 0, catalog)?,
    };
    // Evaluations logged in full. An older release logged a cut-short one with fewer episodes:
    // that one is not done, and its resume runs the rest.
    let evaluated: Vec<u32> = metrics
        .rows("eval")?
        .iter()
        .filter(|r| r.get("episodes").and_then(|v| v.as_u64()) >= Some(job.eval_episodes() as u64))
        .filter_map(|r| r.get("trials").and_then(|v| v.as_u64()))
        .map(|t| t as u32)
        .collect();
    let every = job.settings.eval_every.max(1);
    let start_trials = trials_done;
    let mut report = FinetuneReport {
        run: job.settings.name.clone(),
        trials: trials_done,
        trials_now: 0,
        trial_successes: successes_before,
        steps: trainer.agent.step,
        evaluations: Vec::new(),
        checkpoint: ckpt_path.clone(),
        stopped: false,
    };
    let mut bar = ProgressBar::new(
        "finetune",
        trials_done as u64,
        job.settings.trials as u64,
        job.settings.quiet,
    );
    let started = Instant::now();
    let spec = rig.spec();
    // With `learn_while_acting`, a trial's updates run on a learner thread during the next
    // trial instead of between the two; `pending` is the trial recorded but not yet trained on.
    let mut pending: Option<Pending> = None;
    // Books a trial whose updates have run: its log row, then the checkpoint that has seen it.
    macro_rules! settle {
        ($trial:expr, $loss:expr) => {
            (ckpt_path, ckpt_id) = settle(
                $trial,
                $loss,
                &mut Settle {
                    job,
                    trainer: &trainer,
                    dir: &dir,
                    layout: &layout,
                    catalog,
                    metrics: &metrics,
                    bar: &mut bar,
                    report: &mut report,
                    started,
                    trials_done: &mut trials_done,
                },
            )?
        };
    }
    loop {
        if stop.load(Ordering::SeqCst) {
            // A pending trial stays in the catalog untrained: a resume adopts it.
            report.stopped = true;
            break;
        }
        let t = trials_done + u32::from(pending.is_some());
        let evaluate_here = t % every == 0 && !evaluated.contains(&t) && job.eval_episodes() > 0;
        if let (Some(p), true) = (&pending, evaluate_here || t >= job.settings.trials) {
            // An evaluation, and the end of the run, see every trial before them trained on.
            let loss = trainer.update_after_episode(p.steps, p.updates);
            settle!(pending.take().expect("pending"), loss);
        }
        if evaluate_here {
            let s = evaluate_now(
                job, &trainer, &layout, &ckpt_id, t, catalog, recorder, rig, stop,
            )?;
            if s.stopped {
                // Cut short: no row, so that a resume runs the rest of it (and only the rest).
                bar.note(&format!(
                    "eval after {t} trials stopped after {} of {} episodes",
                    s.episodes,
                    job.eval_episodes()
                ));
                report.stopped = true;
                break;
            }
            bar.note(&format!(
                "eval after {t} trials: {}/{} successful ({:.0} %)",
                s.successes, s.episodes, s.success_rate
            ));
            metrics.append(&eval_row(
                trainer.agent.step,
                t,
                &s,
                job.cfg.planner.lambda,
                &ckpt_id,
            ))?;
            let in_run = InRun {
                cfg: &job.cfg,
                task: &job.task,
                layout: &layout,
                held: held.as_ref().map(|h| HeldOut {
                    episodes: &h.buffer,
                    env: held_env.as_ref(),
                }),
                dir: &dir,
            };
            let step = trainer.agent.step;
            // A report that cannot be made is said, not fatal: the run and its evaluation stand.
            match report_now(
                catalog,
                &in_run,
                &trainer.agent.model,
                &ckpt_id,
                step,
                &s.ids,
            ) {
                Ok(r) => bar.note(&r.summary()),
                Err(e) => bar.note(&format!("no model report after {t} trials: {e}")),
            }
            report.evaluations.push((t, s));
            write_finetune_plots(&dir)?;
        }
        if t >= job.settings.trials {
            break;
        }
        // The operator sets the pace: each trial after this process's first waits for Enter.
        if let (Some(open), true) = (operator, t > start_trials) {
            eprint!("\r\ntrial {t} next: Enter to start it, q to stop\r\n");
            let mut keys = open().map_err(LearnError::io(Path::new("the terminal")))?;
            if !wait_between(keys.as_mut()) {
                report.stopped = true;
                break;
            }
        }
        // A trial recorded before a crash, but not yet trained on, is adopted, not redone.
        let id = match catalogued.iter().find(|(i, _)| *i == t) {
            Some((_, id)) => id.clone(),
            None => {
                let mut actor = acting_copy(&trainer, &job.cfg, &layout, &ckpt_id, false)?;
                let options = trial_options(job, spec, t, &ckpt_id);
                let mut keys = match operator {
                    Some(open) => {
                        eprint!("\r\ntrial {t}: {KEYS_HELP}\r\n");
                        Some(open().map_err(LearnError::io(Path::new("the terminal")))?)
                    }
                    None => None,
                };
                let mut watched;
                let policy: &mut dyn Policy = match keys.as_mut() {
                    Some(k) => {
                        watched = Supervised::new(&mut actor, k.as_mut());
                        &mut watched
                    }
                    None => &mut actor,
                };
                // The previous trial's updates on the learner thread while this one acts.
                let learner = &mut trainer;
                let (out, learned) = std::thread::scope(|scope| {
                    let updates = pending.as_ref().map(|p| {
                        let (steps, updates) = (p.steps, p.updates);
                        scope.spawn(move || {
                            crate::runtime::enter_thread();
                            learner.update_after_episode(steps, updates)
                        })
                    });
                    let out = recorder.record(rig, policy, &options, stop);
                    let learned = updates.map(|h| h.join().expect("the learner thread"));
                    (out, learned)
                });
                if let (Some(loss), Some(p)) = (learned, pending.take()) {
                    settle!(p, loss);
                }
                let out = out?;
                if let Some(why) = &out.aborted {
                    if stop.load(Ordering::SeqCst) || out.quit {
                        report.stopped = true;
                        break;
                    }
                    // An aborted trial is not a trial: the same index runs again.
                    bar.note(&format!("trial {t} aborted ({why}); running it again"));
                    continue;
                }
                out.id
            }
        };
        // From scratch, the first trial's states fix the standardisation, once.
        let learn_stats = job.selection.is_none()
            && job.cfg.model.normalize_state
            && layout.state_shift.is_empty();
        let (steps, success) = push_trial(
            catalog,
            &id,
            t,
            &step_opts,
            &mut layout,
            learn_stats,
            &mut trainer,
        )?;
        let updates = ((steps as f64) * job.cfg.train.utd).ceil() as u64;
        let trial = Pending {
            trial: t,
            id,
            steps,
            success,
            updates,
        };
        if job.settings.learn_while_acting {
            pending = Some(trial);
        } else {
            // Exact alternation, as the paper: all of a trial's updates before the next acts.
            let loss = trainer.update_after_episode(steps, updates);
            settle!(trial, loss);
        }
    }
    bar.finish();
    write_finetune_plots(&dir)?;
    report.trials = trials_done;
    report.trials_now = trials_done - start_trials;
    report.steps = trainer.agent.step;
    report.checkpoint = ckpt_path;
    Ok(report)
}

/// The pretraining run a job starts from: its checkpoint, loaded, and whether the job's offline
/// data is the one that run trained on (then its priorities carry over).
struct Parent {
    run: String,
    path: PathBuf,
    loaded: checkpoint::Loaded,
    same_data: bool,
}

/// The offline buffer of `job`'s selection and its content hash, or, from scratch, an empty
/// buffer shaped by the rig.
fn offline_buffer(
    job: &FinetuneJob,
    catalog: &Catalog,
    rig: &dyn Rig,
) -> Result<(ReplayBuffer, Option<Held>, Option<String>), LearnError> {
    Ok(match &job.selection {
        Some(sel) => {
            let l = load_buffer(
                catalog,
                sel,
                &job.task,
                &job.cfg,
                &job.settings.buffer,
                job.settings.quiet,
            )?;
            let h = l.train.content_hash.clone().unwrap_or_default();
            (
                l.train,
                Some(Held {
                    buffer: l.held_out,
                    split: l.holdout,
                }),
                Some(h),
            )
        }
        None => (scratch_buffer(rig, &job.cfg), None, None),
    })
}

/// The offline episodes a run holds out, and the split the catalog records.
struct Held {
    buffer: ReplayBuffer,
    split: fowm_catalog::Holdout,
}

/// The parent run's checkpoint, refused when the parent's own data now selects other episodes.
fn parent_checkpoint(
    job: &FinetuneJob,
    catalog: &Catalog,
    subset_hash: Option<&str>,
) -> Result<Option<Parent>, LearnError> {
    // A pretrained model keeps the inputs it learned on (its state statistics above all).
    Ok(match &job.from {
        Some(f) => {
            let hash = subset_hash.unwrap_or_default();
            let trained_on = catalog.run(&f.run)?.subset_hash;
            if f.same_data && trained_on.as_deref().is_some_and(|h| h != hash) {
                return Err(LearnError::Data(format!(
                    "run {} trained on {} when it hashed to {}; it now selects other episodes \
                 (hash {hash}). Freeze the data as a subset, or pass \
                 --offline-query or --offline-subset",
                    f.run,
                    data_name(job),
                    trained_on.unwrap_or_default()
                )));
            }
            Some(Parent {
                run: f.run.clone(),
                path: f.checkpoint.clone(),
                loaded: checkpoint::load(&f.checkpoint)?,
                same_data: trained_on.as_deref() == Some(hash),
            })
        }
        None => None,
    })
}

/// The model's inputs: a parent's (checked against the offline data), a resumed run's, or the
/// offline data's own.
fn model_inputs(
    job: &FinetuneJob,
    buffer: &ReplayBuffer,
    parent: Option<&Parent>,
    last_ckpt: Option<&(PathBuf, checkpoint::Loaded)>,
) -> Result<Layout, LearnError> {
    Ok(match (parent, last_ckpt, &job.selection) {
        (
            Some(Parent {
                path, loaded: l, ..
            }),
            _,
            _,
        ) => {
            let fresh = Layout::of_buffer(buffer, job.cfg.model.use_images, false);
            let p = &l.meta.layout;
            if (p.cameras.clone(), p.state_dim, p.env_dim, p.action_dim)
                != (
                    fresh.cameras.clone(),
                    fresh.state_dim,
                    fresh.env_dim,
                    fresh.action_dim,
                )
            {
                return Err(LearnError::Data(format!(
                    "{} was trained on cameras {:?}, state {}, actions {}; the offline data has \
                 cameras {:?}, state {}, actions {}",
                    path.display(),
                    p.cameras,
                    p.state_dim,
                    p.action_dim,
                    fresh.cameras,
                    fresh.state_dim,
                    fresh.action_dim
                )));
            }
            p.clone()
        }
        // From scratch the state statistics come from the first trial; a resumed run keeps
        // the ones its checkpoint was trained with.
        (None, Some((_, l)), None) => l.meta.layout.clone(),
        _ => Layout::of_buffer(
            buffer,
            job.cfg.model.use_images,
            job.cfg.model.normalize_state,
        ),
    })
}

/// Opens (or, resuming, reopens) the run's catalog record: its data, its hash and its parent.
fn record_run(
    job: &FinetuneJob,
    catalog: &mut Catalog,
    dir: &RunDir,
    subset_hash: Option<String>,
    holdout: Option<&fowm_catalog::Holdout>,
    parent: Option<&Parent>,
) -> Result<(), LearnError> {
    open_run(
        catalog,
        dir,
        &Run {
            name: job.settings.name.clone(),
            kind: RunKind::Finetune,
            task: Some(job.task.clone()),
            config: Some(toml::to_string(&job.cfg).expect("config serialises")),
            offline_subset: job.selection.as_ref().and_then(offline_subset),
            subset_hash,
            parent_run: parent.map(|p| p.run.clone()),
            created_at: String::new(),
            notes: match &job.selection {
                Some(sel) => offline_notes(sel),
                None => Some(SCRATCH_NOTE.to_string()),
            },
        },
        holdout,
        job.settings.resume,
        &data_name(job),
    )
}

/// A trainer of a fresh agent on `buffer`, with an empty online buffer beside it.
fn new_trainer(
    job: &FinetuneJob,
    layout: &Layout,
    buffer: ReplayBuffer,
) -> Result<Trainer, LearnError> {
    let agent = new_agent(&job.cfg, layout, job.settings.device)?;
    let online_buffer = buffer.empty_like();
    let mut trainer = Trainer::new(
        agent,
        Prioritized::offline(buffer, &job.cfg.replay),
        job.cfg.clone(),
    );
    trainer.online = Some(Prioritized::online(online_buffer, &job.cfg.replay));
    Ok(trainer)
}

/// Restores the run's state: a resumed run's online buffer, weights and priorities from its
/// latest checkpoint (refused when the catalog lacks trials it has seen), or the parent's
/// weights; forgets catalogued trials that a fresh start will not adopt. Returns the trials done
/// and how many of them succeeded.
#[allow(clippy::too_many_arguments)]
fn restore(
    job: &FinetuneJob,
    catalog: &mut Catalog,
    trainer: &mut Trainer,
    layout: &mut Layout,
    step_opts: &StepOptions,
    catalogued: &mut Vec<(u32, String)>,
    last_ckpt: Option<&(PathBuf, checkpoint::Loaded)>,
    parent: Option<&Parent>,
) -> Result<(u32, u32), LearnError> {
    let mut trials_done = 0u32;
    let mut successes_before = 0u32;
    match (last_ckpt, parent) {
        (Some((path, l)), _) => {
            let seen = l.meta.trials as u32;
            // The online buffer as it was at the checkpoint, then the weights and priorities.
            for (t, id) in catalogued.iter().filter(|(t, _)| *t < seen) {
                let (_, ok) = push_trial(catalog, id, *t, step_opts, layout, false, trainer)?;
                successes_before += u32::from(ok);
            }
            let have = catalogued.iter().filter(|(t, _)| *t < seen).count() as u32;
            if have != seen {
                return Err(LearnError::Run(format!(
                    "{} has seen {seen} trials but the catalog holds {have} complete trials of \
                     run {} before it; was an episode removed?",
                    path.display(),
                    job.settings.name
                )));
            }
            restore_loaded(trainer, l, path, true, true)?;
            catalog_checkpoint(catalog, path, &l.meta)?;
            trials_done = seen;
            if !job.settings.quiet {
                eprintln!(
                    "resuming {} after trial {seen} from {}",
                    job.settings.name,
                    path.display()
                );
            }
        }
        (None, Some(p)) => {
            // The pretrained weights, moments and update count; its offline priorities only
            // when the offline data is the one they belong to.
            restore_loaded(trainer, &p.loaded, &p.path, p.same_data, false)?;
            catalogued.clear();
        }
        (None, None) => catalogued.clear(),
    }
    Ok((trials_done, successes_before))
}

/// The recorder's options for trial `t`, acted by checkpoint `ckpt_id`.
fn trial_options(job: &FinetuneJob, spec: TaskSpec, t: u32, ckpt_id: &str) -> EpisodeOptions {
    EpisodeOptions {
        source: Source::Online,
        operator: None,
        start: Start::Seed(trial_seed(job.cfg.train.seed, t)),
        seed: trial_seed(job.cfg.train.seed, t),
        max_steps: spec.episode_steps(),
        end_on_success: true,
        run: Some(job.settings.name.clone()),
        checkpoint: Some(ckpt_id.to_string()),
        trial: Some(t),
        extra: serde_json::Map::new(),
        id: None,
    }
}

/// The start seed of training trial `t` (distinct from evaluation starts, the same on a rerun).
pub fn trial_seed(seed: u64, t: u32) -> u64 {
    1_000_000 + seed * 100_000 + t as u64
}

/// A trial recorded and in the online buffer whose updates have not run yet.
#[derive(Debug)]
struct Pending {
    trial: u32,
    id: String,
    steps: u64,
    success: bool,
    updates: u64,
}

/// What [`settle`] writes to.
struct Settle<'a> {
    job: &'a FinetuneJob,
    trainer: &'a Trainer,
    dir: &'a RunDir,
    layout: &'a Layout,
    catalog: &'a mut Catalog,
    metrics: &'a crate::runs::metrics::Metrics,
    bar: &'a mut ProgressBar,
    report: &'a mut FinetuneReport,
    started: Instant,
    trials_done: &'a mut u32,
}

/// Books a trial whose updates have run (mean loss `loss`): its log row, then the checkpoint
/// that has seen it. Returns the checkpoint's path and id.
fn settle(trial: Pending, loss: f64, c: &mut Settle) -> Result<(PathBuf, String), LearnError> {
    *c.trials_done = trial.trial + 1;
    if trial.success {
        c.report.trial_successes += 1;
    }
    // The log row first: a crash before the checkpoint leaves a row past the last checkpoint,
    // which a resume truncates and writes again; the other order could lose it.
    c.metrics.append(&Row {
        kind: "trial",
        step: c.trainer.agent.step,
        fields: vec![
            ("trial", trial.trial.into()),
            ("episode", trial.id.clone().into()),
            ("success", trial.success.into()),
            ("steps", trial.steps.into()),
            ("updates", trial.updates.into()),
            ("loss", loss.into()),
            ("wall_s", c.started.elapsed().as_secs_f64().into()),
        ],
    })?;
    let saved = save_checkpoint(
        c.trainer,
        &c.job.settings.name,
        c.dir,
        c.layout,
        *c.trials_done as u64,
        c.catalog,
    )?;
    c.bar.update(
        *c.trials_done as u64,
        &format!(
            "trial {}: {} in {} steps, {} updates",
            trial.trial,
            if trial.success { "success" } else { "failure" },
            trial.steps,
            trial.updates
        ),
    );
    Ok(saved)
}

/// The run's complete training trials in the catalog, (index, episode id), by index; an index
/// recorded twice keeps its first complete episode.
fn run_trials(catalog: &Catalog, run: &str) -> Result<Vec<(u32, String)>, LearnError> {
    let q = fowm_catalog::Query::parse(&trials_query(run))?;
    let mut out: Vec<(u32, String)> = Vec::new();
    for id in catalog.query_ids(&q)? {
        if let Some(t) = catalog.get(&id)?.meta.trial {
            if !out.iter().any(|(i, _)| *i == t) {
                out.push((t, id));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Reads trial `t` (episode `id`) back from its file and appends it to the online buffer,
/// standardised by `layout` (which first takes the trial's own statistics when
/// `learn_stats`); returns its steps and whether it succeeded.
#[allow(clippy::too_many_arguments)]
fn push_trial(
    catalog: &Catalog,
    id: &str,
    t: u32,
    opts: &StepOptions,
    layout: &mut Layout,
    learn_stats: bool,
    trainer: &mut Trainer,
) -> Result<(u64, bool), LearnError> {
    let resolved = Selection::Query(format!("id={id}")).resolve(catalog)?;
    let member = resolved
        .members
        .first()
        .ok_or_else(|| LearnError::Run(format!("trial {t}: episode {id} is not in the catalog")))?;
    let mut steps = member.read_steps(opts)?;
    if learn_stats {
        *layout = layout.with_state_statistics(&steps.states);
    }
    layout.normalize_states(&mut steps.states);
    let success = member.meta.success == Some(true);
    let n = steps.steps() as u64;
    let online = trainer
        .online
        .as_mut()
        .expect("finetuning has an online buffer");
    online.push_episode(&steps)?;
    Ok((n, success))
}

/// The empty buffer a run from scratch learns into: the rig's cameras (none for a state-only
/// model) at the model's image size, its state and action sizes.
fn scratch_buffer(rig: &dyn Rig, cfg: &TrainConfig) -> ReplayBuffer {
    let cameras = if cfg.model.use_images {
        rig.cameras().into_iter().map(|c| c.name).collect()
    } else {
        Vec::new()
    };
    let env = if cfg.model.use_env_state {
        fowm_record::detect::environment::names(rig.spec().kind).len()
    } else {
        0
    };
    ReplayBuffer::empty(
        cameras,
        cfg.model.image_size as usize,
        STATE_DIM + env,
        rig.spec().action_dim(),
        rig.fps(),
    )
    .with_env_dim(env)
}

/// How the job's offline data reads in messages.
fn data_name(job: &FinetuneJob) -> String {
    match &job.selection {
        Some(sel) => sel.to_string(),
        None => "no offline data (from scratch)".to_string(),
    }
}

/// Evaluates the current model after `trials` trials. An evaluation of the same checkpoint that
/// was cut short (a stop, a crash) is continued: its complete episodes count, and only the rest
/// run, each from its own start and seed, so the result is the one an uninterrupted run gives.
#[allow(clippy::too_many_arguments)]
fn evaluate_now(
    job: &FinetuneJob,
    trainer: &Trainer,
    layout: &Layout,
    ckpt_id: &str,
    trials: u32,
    catalog: &Catalog,
    recorder: &mut Recorder,
    rig: &mut dyn Rig,
    stop: &AtomicBool,
) -> Result<EvalSummary, LearnError> {
    let earlier = earlier_evaluation(catalog, &job.settings.name, ckpt_id, trials)?;
    let first = earlier.len().min(job.eval_episodes());
    let mut actor = acting_copy(trainer, &job.cfg, layout, ckpt_id, true)?;
    let mut extra = serde_json::Map::new();
    extra.insert("lambda".into(), job.cfg.planner.lambda.into());
    extra.insert("trials".into(), trials.into());
    let mut s = evaluate(
        recorder,
        rig,
        &mut actor,
        &EvalOptions::of_checkpoint(
            &job.settings.name,
            ckpt_id,
            job.eval_episodes(),
            first,
            extra,
        ),
        stop,
    )?;
    if first > 0 {
        let before = &earlier[..first];
        let returns = s.mean_return * s.episodes as f64 + before.iter().map(|e| e.2).sum::<f64>();
        s.episodes += first;
        s.successes += before.iter().filter(|e| e.1).count();
        s.success_rate = 100.0 * s.successes as f64 / s.episodes as f64;
        s.mean_return = returns / s.episodes as f64;
        s.ids = before.iter().map(|e| e.0.clone()).chain(s.ids).collect();
    }
    Ok(s)
}

/// The complete evaluation episodes of `run` by `checkpoint` after `trials` trials, in the order
/// they ran: (id, success, return).
fn earlier_evaluation(
    catalog: &Catalog,
    run: &str,
    checkpoint: &str,
    trials: u32,
) -> Result<Vec<(String, bool, f64)>, LearnError> {
    let q = fowm_catalog::Query::parse(&format!("run={run} tag={EVAL_TAG} status=complete"))?;
    let mut out = Vec::new();
    for id in catalog.query_ids(&q)? {
        let meta = catalog.get(&id)?.meta;
        let seen = meta.extra.get("trials").and_then(|v| v.as_u64());
        if meta.checkpoint.as_deref() == Some(checkpoint) && seen == Some(u64::from(trials)) {
            out.push((id, meta.success == Some(true), meta.return_.unwrap_or(0.0)));
        }
    }
    Ok(out)
}

/// `plots/success_vs_trials` (evaluation success against trials seen) and `plots/losses`, each as
/// SVG and PNG.
fn write_finetune_plots(dir: &RunDir) -> Result<(), LearnError> {
    let m = dir.metrics();
    let num = |o: &serde_json::Map<String, serde_json::Value>, k: &str| {
        o.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN)
    };
    // One point per evaluation: the last row for a trial count (an older release also logged
    // an evaluation that was cut short, which its resume then completed).
    let mut eval = m.rows("eval")?;
    let mut seen = Vec::new();
    eval.reverse();
    eval.retain(|r| {
        let t = num(r, "trials").to_bits();
        let first = !seen.contains(&t);
        seen.push(t);
        first
    });
    eval.reverse();
    if !eval.is_empty() {
        let points = eval
            .iter()
            .map(|r| (num(r, "trials"), num(r, "success_rate")))
            .collect();
        let chart = Chart::new(
            "evaluation success during finetuning",
            "online trials",
            "success (%)",
        )
        .size(760, 340)
        .y_range(0.0, 100.0)
        .with(Series::new("success_rate", points));
        write_chart(&chart, &dir.plots().join("success_vs_trials"))?;
    }
    let trials = m.rows("trial")?;
    if !trials.is_empty() {
        let points = trials
            .iter()
            .map(|r| (num(r, "trial") + 1.0, num(r, "loss")))
            .collect();
        let chart = Chart::new("finetuning loss per trial", "online trials", "loss (log)")
            .size(760, 340)
            .log_y()
            .with(Series::new("loss", points));
        write_chart(&chart, &dir.plots().join("losses"))?;
    }
    Ok(())
}

/// The pretraining run `run`'s offline selection (its subset, else the query in its notes), its
/// task and its latest checkpoint.
fn from_run(catalog: &Catalog, run: &str) -> Result<(Selection, String, PathBuf), LearnError> {
    let r = catalog.run(run)?;
    let selection = match (&r.offline_subset, &r.notes) {
        (Some(s), _) => Selection::Subset(s.clone()),
        (None, Some(n)) if n.starts_with(OFFLINE_QUERY) => {
            Selection::Query(n[OFFLINE_QUERY.len()..].to_string())
        }
        _ => {
            return Err(LearnError::Run(format!(
                "run {run} names no offline subset or query; pass --offline-query"
            )))
        }
    };
    let task = r
        .task
        .clone()
        .ok_or_else(|| LearnError::Run(format!("run {run} names no task; pass --task")))?;
    let ckpts = catalog.checkpoints(run)?;
    let last = ckpts
        .iter()
        .max_by_key(|c| c.step)
        .ok_or_else(|| LearnError::Run(format!("run {run} has no checkpoint to start from")))?;
    Ok((selection, task, Path::new(&last.path).to_path_buf()))
}

/// The offline data of a job that starts from a pretraining run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OfflineData {
    /// The parent run's own selection (which must still hash as it did).
    Parent,
    /// Another subset or query.
    Other(Selection),
    /// None: learn from the online trials alone.
    Nothing,
}

/// What a finetuning job needs besides its data, task, configuration and parent.
#[derive(Debug, Clone)]
pub struct FinetuneSettings {
    /// The run's name in the catalog.
    pub name: String,
    /// The run directory.
    pub out: PathBuf,
    /// The variant trials and evaluations run on.
    pub variant: String,
    /// Where the tensors live.
    pub device: tch::Device,
    /// Continue the run in `out`.
    pub resume: bool,
    /// How the offline buffer is built.
    pub buffer: BufferOptions,
    /// No progress output.
    pub quiet: bool,
    /// Training trials to run in all.
    pub trials: u32,
    /// Evaluate before trial 0 and after every this many trials.
    pub eval_every: u32,
    /// Episodes per evaluation (default: the configuration's `train.eval_episodes`).
    pub eval_episodes: Option<usize>,
    /// Run each trial's updates on a learner thread while the next trial acts, instead of
    /// between the two (the paper alternates). The acting checkpoint is still recorded with each
    /// trial; the draws of the two threads interleave, so a run is not reproducible bit for bit.
    pub learn_while_acting: bool,
}

impl FinetuneJob {
    /// Episodes per evaluation: the settings', else the configuration's `train.eval_episodes`.
    pub fn eval_episodes(&self) -> usize {
        self.settings
            .eval_episodes
            .unwrap_or(self.cfg.train.eval_episodes)
    }

    /// A job that starts from the pretraining run `parent` in `catalog`: from its latest
    /// checkpoint (weights, optimiser moments, update count), with `offline` data, on `task`
    /// (default: the parent's), configured by `config` (default: the configuration the parent's
    /// checkpoint was trained with), `set` overrides applied last.
    pub fn from_parent(
        catalog: &Catalog,
        parent: &str,
        offline: OfflineData,
        task: Option<String>,
        config: Option<&str>,
        set: &[String],
        settings: FinetuneSettings,
    ) -> Result<Self, LearnError> {
        let (parent_data, parent_task, checkpoint) = from_run(catalog, parent)?;
        let cfg = match config {
            Some(c) => TrainConfig::resolve(c, set)?,
            None => checkpoint::sidecar(&checkpoint)?.1.with_overrides(set)?,
        };
        let from = FromRun {
            run: parent.to_string(),
            checkpoint,
            same_data: offline == OfflineData::Parent,
        };
        let selection = match offline {
            OfflineData::Parent => Some(parent_data),
            OfflineData::Other(s) => Some(s),
            OfflineData::Nothing => None,
        };
        let mut job = Self::without_parent(selection, task.unwrap_or(parent_task), cfg, settings);
        job.from = Some(from);
        Ok(job)
    }

    /// A job with a freshly initialised model: from `selection` (`None`: the online trials
    /// alone, the paper's "from scratch" baseline), on `task`, configured by `cfg`.
    pub fn without_parent(
        selection: Option<Selection>,
        task: String,
        cfg: TrainConfig,
        settings: FinetuneSettings,
    ) -> Self {
        FinetuneJob {
            settings,
            task,
            selection,
            cfg,
            from: None,
        }
    }
}
