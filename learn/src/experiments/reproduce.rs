//! `fowm learn reproduce`: the paper's sim experiments as one resumable plan. Each step is what
//! a user would run by hand — record scripted and exploratory episodes into the catalog and tag
//! them, freeze subsets from tag queries, pretrain from a subset, finetune for 20 trials from a
//! pretraining run (or from scratch) — named so that a rerun finds what is already done in the
//! catalog and the run directories, resumes what a crash cut short, and runs only the rest. The
//! report (`results`) is rewritten after every finished finetuning run.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use fowm_catalog::{Catalog, CatalogError, Query};
use fowm_convert::{BufferOptions, Selection};
use fowm_record::policy;
use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::{SimRig, SimRigConfig};
use fowm_schemas::{EpisodeId, EpisodeStatus, Source};
use fowm_sim::task::TaskSpec;

use crate::config::TrainConfig;
use crate::error::LearnError;
use crate::experiments::ledger::{run_of, Ledger};
use crate::experiments::plan::{plan, Profile, ReproduceJob, Step};
use crate::experiments::table::run_success;
use crate::runs::checkpoint;
use crate::runs::finetune::{finetune, FinetuneJob, FinetuneSettings, OfflineData};
use crate::runs::pretrain::{pretrain, PretrainJob};

/// Whether `step` is already done.
pub fn is_done(job: &ReproduceJob, catalog: &Catalog, step: &Step) -> Result<bool, LearnError> {
    Ok(match step {
        Step::Record(r) => recorded(catalog, &r.tag)? >= r.count,
        Step::Subset { name, .. } => catalog.subset(name).is_ok(),
        Step::Pretrain { name, .. } => {
            let dir = job.runs.join(name).join("checkpoints");
            checkpoint::list(&dir)?
                .last()
                .is_some_and(|(s, _)| *s >= job.profile.updates)
        }
        Step::Finetune { name, .. } => {
            catalog.run(name).is_ok()
                && run_success(catalog, name, job.profile.trials)?
                    .is_some_and(|r| r.episodes >= job.profile.eval_episodes)
        }
    })
}

/// Makes way for the ledger's finished `run` where this home began it too (a pretraining run
/// stopped here, then resumed and finished in another home): the finished run replaces this
/// one. Its folder is moved aside, to `RUN.superseded` (or `RUN.superseded-N`), and kept; its
/// catalog record goes. Returns where the folder went, or `None` when this home had no folder.
/// A run that recorded episodes here (a finetuning run's trials and evaluations) is refused:
/// those episodes are this home's data and must keep the run they came from.
fn set_aside(
    job: &ReproduceJob,
    catalog: &mut Catalog,
    ledger: &Ledger,
    run: &str,
) -> Result<Option<PathBuf>, LearnError> {
    let dir = job.runs.join(run);
    let recorded = catalog.run(run).is_ok();
    if !recorded && !dir.exists() {
        return Ok(None);
    }
    let aside = (1u32..)
        .map(|n| match n {
            1 => job.runs.join(format!("{run}.superseded")),
            n => job.runs.join(format!("{run}.superseded-{n}")),
        })
        .find(|p| !p.exists())
        .expect("a free name");
    let moved = dir.exists();
    if moved {
        std::fs::rename(&dir, &aside).map_err(LearnError::io(&dir))?;
    }
    if recorded {
        if let Err(e) = catalog.delete_run(run) {
            // Leave the home as it was.
            if moved {
                std::fs::rename(&aside, &dir).map_err(LearnError::io(&aside))?;
            }
            return Err(match e {
                CatalogError::RunInUse { why, .. } => LearnError::Run(format!(
                    "this home holds run {run} unfinished and the ledger {} holds it finished, \
                     trained in another home; this home's run cannot give way to it ({why}). \
                     Run the plan in a fresh home to use the ledger's run, or go on here \
                     without --ledger to finish this one",
                    ledger.dir().display()
                )),
                e => e.into(),
            });
        }
    }
    // A record without a folder leaves no files to point to.
    Ok(moved.then_some(aside))
}

/// The id the episode of `tag` from start `seed` is recorded under, or `None` when it is
/// already recorded. The id is derived from the tag and seed, so every home that runs the plan
/// names the same episodes the same (the held-out split and a carried run's subset depend on
/// it); an attempt a stop cut short keeps its id, and the next attempt takes the next one.
fn recording_id(catalog: &Catalog, tag: &str, seed: u64) -> Result<Option<EpisodeId>, LearnError> {
    for attempt in 0u32.. {
        let name = match attempt {
            0 => format!("{tag}/{seed}"),
            n => format!("{tag}/{seed}/{n}"),
        };
        let id = EpisodeId::derived(&name);
        match catalog.get(id.as_str()) {
            Err(CatalogError::NoSuchEpisode(_)) => return Ok(Some(id)),
            Err(e) => return Err(e.into()),
            Ok(r) if r.meta.status == EpisodeStatus::Complete => return Ok(None),
            Ok(_) => continue,
        }
    }
    unreachable!("some attempt is free")
}

fn recorded(catalog: &Catalog, tag: &str) -> Result<u64, LearnError> {
    Ok(catalog.count(&Query::parse(&format!("tag={tag} status=complete"))?)?)
}

/// What a reproduction did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReproduceReport {
    /// Steps in the plan.
    pub planned: usize,
    /// Of which already done before this call.
    pub already_done: usize,
    /// Of which taken from the ledger.
    pub restored: usize,
    /// Of which still to do after this call: the runs a restore-only call does not train, and
    /// when a stop ends it, the step it cut short and every one after.
    pub left: usize,
    /// Of which run now.
    pub ran: usize,
    /// Whether a stop request ended it early.
    pub stopped: bool,
    /// The report written.
    pub results: PathBuf,
}

/// Runs every step of the plan not yet done, rewriting the report after each finetuning run.
pub fn reproduce(job: &ReproduceJob, stop: &AtomicBool) -> Result<ReproduceReport, LearnError> {
    check_profile(job, true)?;
    let steps = plan(job);
    let (mut recorder, _) = Recorder::open(&job.home)?;
    let mut catalog = Catalog::open(&job.home)?;
    let ledger = job
        .ledger
        .as_deref()
        .map(|d| Ledger::open(d, &job.profile))
        .transpose()?;
    let mut report = ReproduceReport {
        planned: steps.len(),
        already_done: 0,
        restored: 0,
        left: 0,
        ran: 0,
        stopped: false,
        results: job.docs.join("results.md"),
    };
    // Steps run to their end by this call (`ran` also counts one a stop cut short).
    let mut finished = 0;
    for (i, step) in steps.iter().enumerate() {
        if stop.load(Ordering::SeqCst) {
            report.stopped = true;
            break;
        }
        let run = run_of(step);
        if is_done(job, &catalog, step)? {
            report.already_done += 1;
            // A run finished before the ledger was named goes into it too.
            if let (Some(l), Some(run)) = (&ledger, run) {
                if !l.has(run) {
                    l.keep(&catalog, run, &job.runs.join(run), false)?;
                }
            }
            continue;
        }
        if let Some(run) = run {
            if let Some(l) = ledger.as_ref().filter(|l| l.has(run)) {
                let replaced = set_aside(job, &mut catalog, l, run)?;
                if let (Some(p), false) = (&replaced, job.quiet) {
                    eprintln!(
                        "[{}/{}] {run}: this home's unfinished run is replaced by the ledger's \
                         finished one; its files are kept in {}",
                        i + 1,
                        steps.len(),
                        p.display()
                    );
                }
                l.restore(&mut catalog, run, &job.runs.join(run), replaced.as_deref())?;
                report.restored += 1;
                if !job.quiet {
                    eprintln!(
                        "[{}/{}] {} restored from the ledger",
                        i + 1,
                        steps.len(),
                        step.describe()
                    );
                }
                continue;
            }
            if job.restore_only {
                continue;
            }
            // A pretraining run cut short elsewhere resumes from where it got to.
            if let Some(l) = ledger.as_ref().filter(|l| l.has_partial(run)) {
                if catalog.run(run).is_err() {
                    l.restore(&mut catalog, run, &job.runs.join(run), None)?;
                }
            }
        }
        if !job.quiet {
            eprintln!("[{}/{}] {}", i + 1, steps.len(), step.describe());
        }
        let started = Instant::now();
        let stopped = run_step(job, &mut catalog, &mut recorder, step, stop)?;
        report.ran += 1;
        if !stopped {
            finished += 1;
        }
        if !job.quiet {
            eprintln!(
                "[{}/{}] {} {} in {:.0} s",
                i + 1,
                steps.len(),
                step.describe(),
                if stopped { "stopped" } else { "done" },
                started.elapsed().as_secs_f64()
            );
        }
        if let (Some(l), Some(run)) = (&ledger, run) {
            match step {
                // Where a stopped pretraining run got to is kept, to resume elsewhere; a stopped
                // finetuning run starts again (its trials' files would not travel).
                Step::Pretrain { .. } if stopped => {
                    let dir = job.runs.join(run);
                    if !checkpoint::list(&dir.join("checkpoints"))?.is_empty() {
                        l.keep(&catalog, run, &dir, true)?;
                    }
                }
                _ if stopped => {}
                _ => l.keep(&catalog, run, &job.runs.join(run), false)?,
            }
        }
        if stopped {
            report.stopped = true;
            break;
        }
        if matches!(step, Step::Finetune { .. }) {
            crate::experiments::results::write(job, &catalog)?;
        }
    }
    report.left = report.planned - report.already_done - report.restored - finished;
    crate::experiments::results::write(job, &catalog)?;
    Ok(report)
}

/// The settings that shape the numbers must stay those of the first call in this home: a rerun
/// with other ones would mix, say, 3,000-update and 12,000-update models in one table. Seeds may
/// be added. The first call that runs the plan (`record`) records them in
/// `HOME/reproduce-profile.json`; `--plan` and `--report-only` only check them, so a report
/// never states other settings than those its numbers came from.
pub fn check_profile(job: &ReproduceJob, record: bool) -> Result<(), LearnError> {
    let path = job.home.root().join("reproduce-profile.json");
    same_settings(&path, &job.profile, record, |d| {
        format!(
            "this home was reproduced with other settings ({d}; see {}); pass the same \
             settings, or use another --home",
            path.display()
        )
    })
}

/// Checks `profile` (seeds aside) against the one kept at `path`, refusing with
/// `mismatch(difference)` when they differ, `difference` naming the first setting that does
/// (`updates: 25000 there, 3000 here`); when none is kept there, writes it if `record`. Shared
/// by the home's profile and a ledger's. The profile is kept with the configuration its runs
/// resolve to, so an edit to a built-in configuration's file between two commits is caught as
/// surely as a different `--config` name. The overrides themselves (`set`) are kept but not
/// compared: their effect is in that configuration, so `--set K=V` where a config file now
/// says V is the same experiment as the file alone.
pub(crate) fn same_settings(
    path: &Path,
    profile: &Profile,
    record: bool,
    mismatch: impl FnOnce(&str) -> String,
) -> Result<(), LearnError> {
    let mut now = serde_json::to_value(profile).expect("profile serialises");
    let resolved = TrainConfig::resolve(&profile.config, &profile.set)?;
    let obj = now.as_object_mut().expect("an object");
    obj.remove("seeds");
    obj.insert(
        "configuration".into(),
        serde_json::to_value(&resolved).expect("config serialises"),
    );
    match std::fs::read_to_string(path) {
        Ok(text) => {
            let mut was: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
                LearnError::Run(format!("{} is not a profile: {e}", path.display()))
            })?;
            for v in [&mut was, &mut now] {
                if let Some(o) = v.as_object_mut() {
                    o.remove("set");
                }
            }
            if let Some(d) = first_difference("", &was, &now) {
                return Err(LearnError::Run(mismatch(&d)));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && !record => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(LearnError::io(dir))?;
            }
            let text = serde_json::to_string_pretty(&now).expect("json") + "\n";
            std::fs::write(path, text).map_err(LearnError::io(path))
        }
        Err(e) => Err(LearnError::io(path)(e)),
    }
}

/// The first setting (as a dotted key path) whose value differs between `was` and `now`, as
/// `key: WAS there, NOW here` (`absent` for a missing key); `None` when they are equal.
fn first_difference(at: &str, was: &serde_json::Value, now: &serde_json::Value) -> Option<String> {
    use serde_json::Value;
    let show = |v: Option<&Value>| match v {
        None => "absent".to_string(),
        Some(Value::Object(_)) => "present".to_string(),
        Some(v) => v.to_string(),
    };
    let (Value::Object(a), Value::Object(b)) = (was, now) else {
        let name = if at.is_empty() { "profile" } else { at };
        return (was != now).then(|| format!("{name}: {was} there, {now} here"));
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter().find_map(|k| {
        let path = if at.is_empty() {
            k.clone()
        } else {
            format!("{at}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(x), Some(y)) => first_difference(&path, x, y),
            (x, y) => Some(format!("{path}: {} there, {} here", show(x), show(y))),
        }
    })
}

fn sim_rig(
    job: &ReproduceJob,
    task: &str,
    variant: &str,
    clock: SimTime,
) -> Result<SimRig, LearnError> {
    let spec = TaskSpec::parse(task, variant)?;
    let cfg = TrainConfig::resolve(&job.profile.config, &job.profile.set)?;
    let (time_scale, lockstep) = match clock {
        SimTime::Scaled(s) => (s, false),
        SimTime::Lockstep => (1.0, true),
    };
    SimRig::start(SimRigConfig {
        image_size: cfg.model.image_size as usize,
        time_scale,
        lockstep,
        ..SimRigConfig::new(spec)
    })
    .map_err(|source| LearnError::Rig {
        context: format!("starting the sim rig for {task} {variant}"),
        source,
    })
}

/// How the sim rig keeps time.
#[derive(Debug, Clone, Copy)]
enum SimTime {
    /// The wall clock times a factor: a model must plan within its slot, as on the robot.
    Scaled(f64),
    /// One control period per step, however long the step took.
    Lockstep,
}

/// Runs one step; true when a stop request cut it short.
fn run_step(
    job: &ReproduceJob,
    catalog: &mut Catalog,
    recorder: &mut Recorder,
    step: &Step,
    stop: &AtomicBool,
) -> Result<bool, LearnError> {
    let buffer = BufferOptions::new(Some(job.home.root().join("cache/buffers")));
    match step {
        Step::Record(r) => {
            let spec = TaskSpec::parse(&r.task, "base")?;
            // Scripted policies need no time to think, and the data must not depend on how busy
            // the machine is: the sim runs in lockstep, each step exactly one control period.
            let mut rig = sim_rig(job, &r.task, "base", SimTime::Lockstep)?;
            let mut pol = policy::parse(&r.policy, spec)?;
            for i in 0..r.count {
                if stop.load(Ordering::SeqCst) {
                    return Ok(true);
                }
                let seed = r.seed + i;
                let Some(id) = recording_id(catalog, &r.tag, seed)? else {
                    continue;
                };
                let opts = EpisodeOptions {
                    id: Some(id),
                    ..EpisodeOptions::seeded(Source::Scripted, seed, spec.episode_steps())
                };
                let out = recorder.record(&mut rig, pol.as_mut(), &opts, stop)?;
                if out.aborted.is_some() {
                    return Ok(true);
                }
                catalog.tag(&[out.id], std::slice::from_ref(&r.tag), &[])?;
            }
            Ok(false)
        }
        Step::Subset { name, query } => {
            catalog.create_subset(name, query)?;
            Ok(false)
        }
        Step::Pretrain {
            name,
            task,
            subset,
            method,
            seed,
        } => {
            let mut set = vec![
                format!("train.algorithm={}", method.algorithm()),
                format!("train.seed={seed}"),
                format!("train.offline_steps={}", job.profile.updates),
                format!("train.eval_every={}", job.profile.updates),
            ];
            set.extend(job.profile.set.iter().cloned());
            set.extend(method.overrides().iter().map(|s| s.to_string()));
            let out = job.runs.join(name);
            let resume = catalog.run(name).is_ok() || out.exists();
            let r = pretrain(
                &PretrainJob {
                    name: name.clone(),
                    out,
                    task: task.clone(),
                    selection: Selection::Subset(subset.clone()),
                    cfg: TrainConfig::resolve(&job.profile.config, &set)?,
                    device: job.device,
                    resume,
                    buffer,
                    quiet: job.quiet,
                },
                catalog,
                None,
                stop,
            )?;
            Ok(r.stopped)
        }
        Step::Finetune {
            name,
            task,
            variant,
            from,
            seed,
            lambda,
            utd,
            lockstep,
        } => {
            let mut set: Vec<String> = Vec::new();
            if let Some(l) = lambda {
                set.push(format!("planner.lambda={l}"));
            }
            if let Some(u) = utd {
                set.push(format!("train.utd={u}"));
            }
            let out = job.runs.join(name);
            let settings = FinetuneSettings {
                name: name.clone(),
                resume: catalog.run(name).is_ok() || out.exists(),
                out,
                variant: variant.clone(),
                device: job.device,
                buffer,
                quiet: job.quiet,
                trials: job.profile.trials,
                eval_every: job.profile.eval_every,
                eval_episodes: Some(job.profile.eval_episodes),
                // Reproduction alternates exactly, as the paper.
                learn_while_acting: false,
            };
            let ft = match from {
                Some(run) => FinetuneJob::from_parent(
                    catalog,
                    run,
                    OfflineData::Parent,
                    Some(task.clone()),
                    None,
                    &set,
                    settings,
                )?,
                None => {
                    set.insert(0, "train.algorithm=tdmpc".into());
                    set.insert(1, format!("train.seed={seed}"));
                    set.extend(job.profile.set.iter().cloned());
                    let cfg = TrainConfig::resolve(&job.profile.config, &set)?;
                    FinetuneJob::without_parent(None, task.clone(), cfg, settings)
                }
            };
            let clock = if *lockstep {
                SimTime::Lockstep
            } else {
                SimTime::Scaled(job.profile.time_scale)
            };
            let mut rig = sim_rig(job, task, variant, clock)?;
            let r = finetune(&ft, catalog, recorder, &mut rig, None, stop)?;
            Ok(r.stopped)
        }
    }
}
