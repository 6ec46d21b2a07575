//! `fowm learn reproduce`: the paper's sim experiments as one resumable plan. Each step is what
//! a user would run by hand — record scripted and exploratory episodes into the catalog and tag
//! them, freeze subsets from tag queries, pretrain from a subset, finetune for 20 trials from a
//! pretraining run (or from scratch) — named so that a rerun finds what is already done in the
//! catalog and the run directories, resumes what a crash cut short, and runs only the rest. The
//! report (`results`) is rewritten after every finished finetuning run.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use fowm_catalog::{Catalog, Home, Query};
use fowm_convert::{BufferOptions, Selection};
use fowm_record::policy;
use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::{SimRig, SimRigConfig};
use fowm_schemas::Source;
use fowm_sim::task::TaskSpec;

use crate::checkpoint;
use crate::config::TrainConfig;
use crate::error::LearnError;
use crate::finetune::{finetune, from_run, FinetuneJob, FromRun};
use crate::pretrain::{pretrain, PretrainJob};
use crate::table::run_success;

/// The experiments of the paper this plan can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Part {
    /// Table 1: TD-MPC from scratch, TD-MPC (+offline) and ours on reach, pick and kitchen.
    Table1,
    /// Table 3: base against diverse offline data on reach, TD-MPC and ours.
    Table3,
    /// Table 2: ours finetuned to the unseen variants.
    Table2,
    /// The uncertainty coefficient λ ∈ {0, 1, 3, 20}, offline and after the trials, on reach.
    Lambda,
}

impl Part {
    /// Every part, in the order the plan runs them.
    pub const ALL: [Part; 4] = [Part::Table1, Part::Lambda, Part::Table3, Part::Table2];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Part::Table1 => "table1",
            Part::Table2 => "table2",
            Part::Table3 => "table3",
            Part::Lambda => "lambda",
        }
    }

    /// Parses `table1`, `table2`, `table3` or `lambda`.
    pub fn parse(s: &str) -> Result<Part, LearnError> {
        match s {
            "table1" => Ok(Part::Table1),
            "table2" => Ok(Part::Table2),
            "table3" => Ok(Part::Table3),
            "lambda" => Ok(Part::Lambda),
            other => Err(LearnError::Options(format!(
                "unknown part {other:?}: use table1, table2, table3 or lambda"
            ))),
        }
    }
}

/// A learner as the tables name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Method {
    /// TD-MPC trained on the online trials alone.
    Scratch,
    /// TD-MPC pretrained on the offline data, then finetuned.
    Tdmpc,
    /// The paper's method.
    Ours,
}

impl Method {
    /// The label in the tables.
    pub fn label(self) -> &'static str {
        match self {
            Method::Scratch => "TD-MPC (scratch)",
            Method::Tdmpc => "TD-MPC (+offline)",
            Method::Ours => "ours",
        }
    }

    /// In run names.
    pub fn slug(self) -> &'static str {
        match self {
            Method::Scratch => "scratch",
            Method::Tdmpc => "tdmpc",
            Method::Ours => "ours",
        }
    }

    fn algorithm(self) -> &'static str {
        match self {
            Method::Scratch | Method::Tdmpc => "tdmpc",
            Method::Ours => "fowm",
        }
    }
}

/// How big the reproduction is.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Profile {
    /// The configuration every run starts from (`cpu` on 2 cores, `xarm-sim` at paper size).
    pub config: String,
    /// Extra overrides for every run.
    pub set: Vec<String>,
    /// Offline pretraining updates.
    pub updates: u64,
    /// Seeds (each a `train.seed`: initial weights, batches, trial starts).
    pub seeds: Vec<u64>,
    /// Online trials per finetuning run.
    pub trials: u32,
    /// Evaluate before the first trial and after every this many.
    pub eval_every: u32,
    /// Episodes per evaluation (the fixed positions, in order).
    pub eval_episodes: usize,
    /// Simulated seconds per wall second while a model acts (slow enough that planning keeps up
    /// with the 5 Hz control rate, so steps do not overrun and every method sees the same
    /// dynamics).
    pub time_scale: f64,
    /// Multiplies every dataset's episode count (1: the paper's sizes; tests use less).
    pub data_scale: f64,
}

impl Profile {
    /// The 2-core profile: the `cpu` configuration, 3,000 pretraining updates, seeds 1 and 2,
    /// 20 trials evaluated at 0, 10 and 20 on the 18 fixed positions.
    pub fn cpu() -> Self {
        Profile {
            config: "cpu".into(),
            set: Vec::new(),
            updates: 3000,
            seeds: vec![1, 2],
            trials: 20,
            eval_every: 10,
            eval_episodes: 18,
            time_scale: 2.0,
            data_scale: 1.0,
        }
    }
}

/// What to reproduce, where.
#[derive(Debug, Clone)]
pub struct ReproduceJob {
    /// The catalog home the episodes and runs go into (outside the checkout: it grows).
    pub home: Home,
    /// Where run directories go.
    pub runs: PathBuf,
    /// Where `results.md` and its plots go.
    pub docs: PathBuf,
    /// The size of it all.
    pub profile: Profile,
    /// Which experiments.
    pub parts: Vec<Part>,
    /// Which tasks (of reach, pick, kitchen; Table 3 and λ need reach).
    pub tasks: Vec<String>,
    /// Where tensors live.
    pub device: tch::Device,
    /// No progress output.
    pub quiet: bool,
}

/// One group of recorded episodes: a tag on `count` episodes of `policy` from `seed` on.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Recording {
    /// The task.
    pub task: String,
    /// The tag the episodes carry (and the subsets select by).
    pub tag: String,
    /// `scripted` (the noisy expert, about half successful) or `explore`.
    pub policy: String,
    /// Episodes.
    pub count: u64,
    /// The first episode's start seed.
    pub seed: u64,
}

/// One step of the plan.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum Step {
    /// Record (the rest of) a group of episodes.
    Record(Recording),
    /// Freeze a subset from a query.
    Subset {
        /// Its name.
        name: String,
        /// Its query.
        query: String,
    },
    /// Offline pretraining on a subset.
    Pretrain {
        /// The run.
        name: String,
        /// The task.
        task: String,
        /// The subset.
        subset: String,
        /// The learner.
        method: Method,
        /// `train.seed`.
        seed: u64,
    },
    /// Online finetuning.
    Finetune {
        /// The run.
        name: String,
        /// The task.
        task: String,
        /// The variant trials and evaluations run on.
        variant: String,
        /// The pretraining run it starts from (`None`: from scratch).
        from: Option<String>,
        /// `train.seed` (from scratch; otherwise the parent's).
        seed: u64,
        /// The planner's λ, when not the configuration's.
        lambda: Option<f64>,
    },
}

impl Step {
    /// What it makes, for progress lines.
    pub fn describe(&self) -> String {
        match self {
            Step::Record(r) => format!(
                "record {} {} episodes of {} ({})",
                r.count, r.policy, r.task, r.tag
            ),
            Step::Subset { name, query } => format!("subset {name} = {query}"),
            Step::Pretrain { name, .. } => format!("pretrain {name}"),
            Step::Finetune { name, .. } => format!("finetune {name}"),
        }
    }
}

/// The offline datasets of a task: (subset name, tags it unites).
pub fn datasets(task: &str) -> Vec<(String, Vec<String>)> {
    let s = |name: &str, tags: &[&str]| {
        (
            format!("repro-{task}-{name}"),
            tags.iter().map(|t| format!("repro-{task}-{t}")).collect(),
        )
    };
    match task {
        "reach" => vec![
            s("base50", &["bc-a"]),
            s("base100", &["bc-a", "bc-b"]),
            s("diverse70", &["bc-a", "explore"]),
            s("diverse120", &["bc-a", "bc-b", "explore"]),
        ],
        "pick" => vec![s("data", &["bc"])],
        _ => vec![s("data", &["bc", "explore"])],
    }
}

/// The dataset Table 1 (and Table 2, λ) trains on: the paper's 120 reach trajectories (100 of a
/// noisy policy, 20 exploratory), 200 for pick, 216 for kitchen.
pub fn main_dataset(task: &str) -> String {
    match task {
        "reach" => "repro-reach-diverse120".into(),
        t => format!("repro-{t}-data"),
    }
}

/// The recordings of a task at `scale` (the paper's sizes at 1).
pub fn recordings(task: &str, scale: f64) -> Vec<Recording> {
    let n = |c: u64| ((c as f64 * scale).round() as u64).max(1);
    let r = |tag: &str, policy: &str, count: u64, seed: u64| Recording {
        task: task.to_string(),
        tag: format!("repro-{task}-{tag}"),
        policy: policy.to_string(),
        count: n(count),
        seed,
    };
    match task {
        "reach" => vec![
            r("bc-a", "scripted", 50, 10_000),
            r("bc-b", "scripted", 50, 10_500),
            r("explore", "explore", 20, 20_000),
        ],
        "pick" => vec![r("bc", "scripted", 200, 10_000)],
        _ => vec![
            r("bc", "scripted", 196, 10_000),
            r("explore", "explore", 20, 20_000),
        ],
    }
}

/// A pretraining run's name.
pub fn pretrain_name(task: &str, dataset: &str, method: Method, seed: u64) -> String {
    let data = dataset
        .strip_prefix(&format!("repro-{task}-"))
        .unwrap_or(dataset);
    format!("repro-{task}-{data}-{}-s{seed}", method.slug())
}

/// A finetuning run's name: its parent's (or `repro-TASK-scratch-sSEED`) with `-ft`, the variant
/// when not base, and λ when set.
pub fn finetune_name(parent: &str, variant: &str, lambda: Option<f64>) -> String {
    let mut s = format!("{parent}-ft");
    if variant != "base" {
        s.push('-');
        s.push_str(variant);
    }
    if let Some(l) = lambda {
        s.push_str(&format!("-lambda{l}"));
    }
    s
}

/// The scratch baseline's stem (a finetuning run without a parent).
pub fn scratch_stem(task: &str, seed: u64) -> String {
    format!("repro-{task}-scratch-s{seed}")
}

/// The unseen variants of each task (Table 2).
pub fn variants(task: &str) -> &'static [&'static str] {
    match task {
        "reach" => &["distractor", "shape"],
        "pick" => &["distractor", "colour"],
        _ => &["distractor"],
    }
}

/// The λ values of the ablation (1 is Table 1's own run).
pub const LAMBDAS: [f64; 4] = [0.0, 1.0, 3.0, 20.0];

/// The plan: every step, in the order they run (most informative first: reach's Table 1 for all
/// seeds, then the λ ablation, Table 3, the other tasks, the variants), each once.
pub fn plan(job: &ReproduceJob) -> Vec<Step> {
    let mut steps: Vec<Step> = Vec::new();
    let push = |s: Step, steps: &mut Vec<Step>| {
        if !steps.contains(&s) {
            steps.push(s);
        }
    };
    let has = |p: Part| job.parts.contains(&p);
    let reach = job.tasks.iter().any(|t| t == "reach");
    let data = |task: &str, subset: &str, steps: &mut Vec<Step>| {
        for r in recordings(task, job.profile.data_scale) {
            let s = Step::Record(r);
            if !steps.contains(&s) {
                steps.push(s);
            }
        }
        for (name, tags) in datasets(task) {
            if name == subset {
                let s = Step::Subset {
                    query: format!("task={task} status=complete tag={}", tags.join(",")),
                    name,
                };
                if !steps.contains(&s) {
                    steps.push(s);
                }
            }
        }
    };
    let pre = |task: &str, subset: &str, method: Method, seed: u64| Step::Pretrain {
        name: pretrain_name(task, subset, method, seed),
        task: task.to_string(),
        subset: subset.to_string(),
        method,
        seed,
    };
    let ft = |task: &str, from: Option<String>, variant: &str, seed: u64, lambda: Option<f64>| {
        let stem = from.clone().unwrap_or_else(|| scratch_stem(task, seed));
        Step::Finetune {
            name: finetune_name(&stem, variant, lambda),
            task: task.to_string(),
            variant: variant.to_string(),
            from,
            seed,
            lambda,
        }
    };
    let seeds = &job.profile.seeds;
    let table1 = |task: &str, steps: &mut Vec<Step>| {
        let main = main_dataset(task);
        data(task, &main, steps);
        for &seed in seeds {
            for m in [Method::Ours, Method::Tdmpc] {
                let p = pre(task, &main, m, seed);
                let name = pretrain_name(task, &main, m, seed);
                push(p, steps);
                push(ft(task, Some(name), "base", seed, None), steps);
            }
            push(ft(task, None, "base", seed, None), steps);
        }
    };
    if has(Part::Table1) && reach {
        table1("reach", &mut steps);
    }
    if has(Part::Lambda) && reach {
        let main = main_dataset("reach");
        data("reach", &main, &mut steps);
        for &seed in seeds {
            let parent = pretrain_name("reach", &main, Method::Ours, seed);
            push(pre("reach", &main, Method::Ours, seed), &mut steps);
            for l in LAMBDAS {
                let lambda = (l != 1.0).then_some(l);
                push(
                    ft("reach", Some(parent.clone()), "base", seed, lambda),
                    &mut steps,
                );
            }
        }
    }
    if has(Part::Table3) && reach {
        let cells: [(&str, Method); 6] = [
            ("repro-reach-base100", Method::Tdmpc),
            ("repro-reach-diverse120", Method::Tdmpc),
            ("repro-reach-base50", Method::Ours),
            ("repro-reach-base100", Method::Ours),
            ("repro-reach-diverse70", Method::Ours),
            ("repro-reach-diverse120", Method::Ours),
        ];
        for (subset, _) in &cells {
            data("reach", subset, &mut steps);
        }
        for &seed in seeds {
            for (subset, m) in cells {
                push(pre("reach", subset, m, seed), &mut steps);
                let name = pretrain_name("reach", subset, m, seed);
                push(ft("reach", Some(name), "base", seed, None), &mut steps);
            }
        }
    }
    if has(Part::Table1) {
        for task in job.tasks.iter().filter(|t| *t != "reach") {
            table1(task, &mut steps);
        }
    }
    if has(Part::Table2) {
        for task in &job.tasks {
            let main = main_dataset(task);
            data(task, &main, &mut steps);
            for &seed in seeds {
                let parent = pretrain_name(task, &main, Method::Ours, seed);
                push(pre(task, &main, Method::Ours, seed), &mut steps);
                for v in variants(task) {
                    push(ft(task, Some(parent.clone()), v, seed, None), &mut steps);
                }
            }
        }
    }
    steps
}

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
                    .is_some_and(|(_, n)| n >= job.profile.eval_episodes)
        }
    })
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
    let mut report = ReproduceReport {
        planned: steps.len(),
        already_done: 0,
        ran: 0,
        stopped: false,
        results: job.docs.join("results.md"),
    };
    for (i, step) in steps.iter().enumerate() {
        if stop.load(Ordering::SeqCst) {
            report.stopped = true;
            break;
        }
        if is_done(job, &catalog, step)? {
            report.already_done += 1;
            continue;
        }
        if !job.quiet {
            eprintln!("[{}/{}] {}", i + 1, steps.len(), step.describe());
        }
        let started = Instant::now();
        let stopped = run_step(job, &mut catalog, &mut recorder, step, stop)?;
        report.ran += 1;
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
        if stopped {
            report.stopped = true;
            break;
        }
        if matches!(step, Step::Finetune { .. }) {
            crate::results::write(job, &catalog)?;
        }
    }
    crate::results::write(job, &catalog)?;
    Ok(report)
}

/// The settings that shape the numbers must stay those of the first call in this home: a rerun
/// with other ones would mix, say, 3,000-update and 12,000-update models in one table. Seeds may
/// be added. The first call that runs the plan (`record`) records them in
/// `HOME/reproduce-profile.json`; `--plan` and `--report-only` only check them, so a report
/// never states other settings than those its numbers came from.
pub fn check_profile(job: &ReproduceJob, record: bool) -> Result<(), LearnError> {
    let path = job.home.root().join("reproduce-profile.json");
    let shape = |p: &Profile| {
        let mut v = serde_json::to_value(p).expect("profile serialises");
        v.as_object_mut().expect("an object").remove("seeds");
        v
    };
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let was: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
                LearnError::Run(format!("{} is not a profile: {e}", path.display()))
            })?;
            let now = shape(&job.profile);
            if was != now {
                return Err(LearnError::Run(format!(
                    "this home was reproduced with {was}, not {now} ({}); pass the same \
                     settings, or use another --home",
                    path.display()
                )));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && !record => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(job.home.root()).map_err(LearnError::io(job.home.root()))?;
            let text = serde_json::to_string_pretty(&shape(&job.profile)).expect("json");
            std::fs::write(&path, text).map_err(LearnError::io(&path))
        }
        Err(e) => Err(LearnError::io(&path)(e)),
    }
}

fn sim_rig(
    job: &ReproduceJob,
    task: &str,
    variant: &str,
    time_scale: f64,
) -> Result<SimRig, LearnError> {
    let spec = TaskSpec::parse(task, variant)?;
    let cfg = TrainConfig::resolve(&job.profile.config, &job.profile.set)?;
    SimRig::start(SimRigConfig {
        image_size: cfg.model.image_size as usize,
        time_scale,
        ..SimRigConfig::new(spec)
    })
    .map_err(|source| LearnError::Rig {
        context: format!("starting the sim rig for {task} {variant}"),
        source,
    })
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
            // Scripted policies need no time to think: the sim runs 50 times faster than real.
            let mut rig = sim_rig(job, &r.task, "base", 50.0)?;
            let mut pol = policy::parse(&r.policy, spec)?;
            let have = recorded(catalog, &r.tag)?;
            for i in have..r.count {
                if stop.load(Ordering::SeqCst) {
                    return Ok(true);
                }
                let seed = r.seed + i;
                let opts = EpisodeOptions::seeded(Source::Scripted, seed, spec.episode_steps());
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
        } => {
            let mut set: Vec<String> = Vec::new();
            if let Some(l) = lambda {
                set.push(format!("planner.lambda={l}"));
            }
            let (selection, cfg, from) = match from {
                Some(run) => {
                    let (sel, _, path) = from_run(catalog, run)?;
                    let cfg = checkpoint::load(&path)?.config.with_overrides(&set)?;
                    let f = FromRun {
                        run: run.clone(),
                        checkpoint: path,
                        same_data: true,
                    };
                    (Some(sel), cfg, Some(f))
                }
                None => {
                    set.insert(0, "train.algorithm=tdmpc".into());
                    set.insert(1, format!("train.seed={seed}"));
                    set.extend(job.profile.set.iter().cloned());
                    (None, TrainConfig::resolve(&job.profile.config, &set)?, None)
                }
            };
            let out = job.runs.join(name);
            let resume = catalog.run(name).is_ok() || out.exists();
            let mut rig = sim_rig(job, task, variant, job.profile.time_scale)?;
            let r = finetune(
                &FinetuneJob {
                    name: name.clone(),
                    out,
                    task: task.clone(),
                    variant: variant.clone(),
                    selection,
                    cfg,
                    device: job.device,
                    resume,
                    buffer,
                    quiet: job.quiet,
                    trials: job.profile.trials,
                    eval_every: job.profile.eval_every,
                    eval_episodes: job.profile.eval_episodes,
                    from,
                    // Reproduction alternates exactly, as the paper.
                    learn_while_acting: false,
                },
                catalog,
                recorder,
                &mut rig,
                None,
                stop,
            )?;
            Ok(r.stopped)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(parts: &[Part], tasks: &[&str]) -> ReproduceJob {
        ReproduceJob {
            home: Home::new("/nonexistent"),
            runs: "/nonexistent/runs".into(),
            docs: "/nonexistent/docs".into(),
            profile: Profile::cpu(),
            parts: parts.to_vec(),
            tasks: tasks.iter().map(|t| t.to_string()).collect(),
            device: tch::Device::Cpu,
            quiet: true,
        }
    }

    #[test]
    fn every_step_comes_after_what_it_needs_and_none_twice() {
        let steps = plan(&job(&Part::ALL, &["reach", "pick", "kitchen"]));
        for (i, s) in steps.iter().enumerate() {
            assert!(!steps[..i].contains(s), "{s:?} twice");
            let before = &steps[..i];
            match s {
                Step::Subset { query, .. } => {
                    let tags = query.rsplit("tag=").next().unwrap();
                    for t in tags.split(',') {
                        assert!(
                            before
                                .iter()
                                .any(|b| matches!(b, Step::Record(r) if r.tag == t)),
                            "{t} is not recorded before {query}"
                        );
                    }
                }
                Step::Pretrain { subset, .. } => assert!(
                    before
                        .iter()
                        .any(|b| matches!(b, Step::Subset { name, .. } if name == subset)),
                    "{subset} is not made before {s:?}"
                ),
                Step::Finetune {
                    from: Some(p),
                    name,
                    ..
                } => assert!(
                    before
                        .iter()
                        .any(|b| matches!(b, Step::Pretrain { name, .. } if name == p)),
                    "{p} is not pretrained before {name}"
                ),
                _ => {}
            }
        }
        let count = |f: fn(&Step) -> bool| steps.iter().filter(|s| f(s)).count();
        // Pretraining: Table 1's 3 tasks × 2 learners × 2 seeds, and Table 3's 4 more cells
        // (its TD-MPC and ours on diverse120 are Table 1's) × 2 seeds.
        assert_eq!(count(|s| matches!(s, Step::Pretrain { .. })), 12 + 8);
        // Finetuning: Table 1 3 × 3 × 2, λ 3 × 2 (λ 1 is Table 1's), Table 3 4 × 2, Table 2
        // 5 variants × 2.
        assert_eq!(
            count(|s| matches!(s, Step::Finetune { .. })),
            18 + 6 + 8 + 10
        );
        assert_eq!(
            count(|s| matches!(s, Step::Finetune { from: None, .. })),
            6,
            "one scratch run per task and seed"
        );
    }

    #[test]
    fn the_parts_and_tasks_asked_for_bound_the_plan() {
        let steps = plan(&job(&[Part::Table1], &["pick"]));
        assert!(steps.iter().all(|s| match s {
            Step::Record(r) => r.task == "pick",
            Step::Pretrain { task, .. } | Step::Finetune { task, .. } => task == "pick",
            Step::Subset { name, .. } => name == "repro-pick-data",
        }));
        assert_eq!(steps.len(), 1 + 1 + 4 + 6);
        // Table 3 and λ are reach experiments: without reach they plan nothing.
        assert!(plan(&job(&[Part::Table3, Part::Lambda], &["pick"])).is_empty());
    }

    #[test]
    fn datasets_are_the_papers_sizes_at_scale_one_and_shrink_with_the_scale() {
        let count = |task: &str, scale: f64| -> u64 {
            recordings(task, scale).iter().map(|r| r.count).sum()
        };
        assert_eq!(count("reach", 1.0), 120);
        assert_eq!(count("pick", 1.0), 200);
        assert_eq!(count("kitchen", 1.0), 216);
        assert_eq!(count("reach", 0.04), 2 + 2 + 1);
        // Distinct start seeds across a task's groups: no episode is recorded twice.
        let r = recordings("reach", 1.0);
        for (i, a) in r.iter().enumerate() {
            for b in &r[i + 1..] {
                assert!(a.seed + a.count <= b.seed || b.seed + b.count <= a.seed);
            }
        }
    }

    #[test]
    fn run_names_say_what_they_are() {
        let p = pretrain_name("reach", "repro-reach-base50", Method::Ours, 2);
        assert_eq!(p, "repro-reach-base50-ours-s2");
        assert_eq!(
            finetune_name(&p, "base", None),
            "repro-reach-base50-ours-s2-ft"
        );
        assert_eq!(
            finetune_name(&p, "shape", Some(3.0)),
            "repro-reach-base50-ours-s2-ft-shape-lambda3"
        );
        assert_eq!(
            finetune_name(&scratch_stem("pick", 1), "base", None),
            "repro-pick-scratch-s1-ft"
        );
        assert!(Part::parse("table4").is_err());
        for p in Part::ALL {
            assert_eq!(Part::parse(p.name()).unwrap(), p);
        }
    }
}
