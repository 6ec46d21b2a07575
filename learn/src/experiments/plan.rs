//! The plan of `fowm learn reproduce`: the paper's experiments, methods and the profile they run
//! at, the datasets each task records and tags, the names of every run, and the ordered steps
//! (`plan`). `reproduce` executes these steps; `results` reads the runs they name.

use std::path::PathBuf;

use fowm_catalog::Home;

use crate::error::LearnError;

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
    /// Updates per online step (`train.utd` ∈ {1, 4}) while finetuning ours and TD-MPC
    /// (+offline), on every task:
    /// not in the paper, which runs 1 (docs/results-discussion.md says why we measure it).
    Utd,
    /// The `utd` part's finetuning runs again in lockstep: the sim waits for the model, each
    /// control step exactly one period of simulated time however long planning took, so no step
    /// overruns its slot. Not in the paper (its robot runs in real time); it takes the time a
    /// method needs to plan out of the comparison between methods.
    Lockstep,
}

impl Part {
    /// Every part, in the order the plan runs them.
    pub const ALL: [Part; 6] = [
        Part::Table1,
        Part::Lambda,
        Part::Table3,
        Part::Table2,
        Part::Utd,
        Part::Lockstep,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Part::Table1 => "table1",
            Part::Table2 => "table2",
            Part::Table3 => "table3",
            Part::Lambda => "lambda",
            Part::Utd => "utd",
            Part::Lockstep => "lockstep",
        }
    }

    /// Parses `table1`, `table2`, `table3`, `lambda`, `utd` or `lockstep`.
    pub fn parse(s: &str) -> Result<Part, LearnError> {
        match s {
            "table1" => Ok(Part::Table1),
            "table2" => Ok(Part::Table2),
            "table3" => Ok(Part::Table3),
            "lambda" => Ok(Part::Lambda),
            "utd" => Ok(Part::Utd),
            "lockstep" => Ok(Part::Lockstep),
            other => Err(LearnError::Options(format!(
                "unknown part {other:?}: use table1, table2, table3, lambda, utd or lockstep"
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
    /// The paper's method on proprioception plus the detectors' environment state, no images:
    /// not in the paper, a separate row beside its image rows.
    OursEnv,
}

impl Method {
    /// The label in the tables.
    pub fn label(self) -> &'static str {
        match self {
            Method::Scratch => "TD-MPC (scratch)",
            Method::Tdmpc => "TD-MPC (+offline)",
            Method::Ours => "ours",
            Method::OursEnv => "ours (env. state)",
        }
    }

    /// In run names.
    pub fn slug(self) -> &'static str {
        match self {
            Method::Scratch => "scratch",
            Method::Tdmpc => "tdmpc",
            Method::Ours => "ours",
            Method::OursEnv => "ours-env",
        }
    }

    /// The `train.algorithm` this method's runs are configured with.
    pub fn algorithm(self) -> &'static str {
        match self {
            Method::Scratch | Method::Tdmpc => "tdmpc",
            Method::Ours | Method::OursEnv => "fowm",
        }
    }

    /// Every method, in the order the tables list them.
    pub const ALL: [Method; 4] = [
        Method::Scratch,
        Method::Tdmpc,
        Method::Ours,
        Method::OursEnv,
    ];

    /// Parses a slug: `scratch`, `tdmpc`, `ours` or `ours-env`.
    pub fn parse(s: &str) -> Result<Method, LearnError> {
        Method::ALL
            .into_iter()
            .find(|m| m.slug() == s)
            .ok_or_else(|| {
                LearnError::Options(format!(
                    "unknown method {s:?}: use scratch, tdmpc, ours or ours-env"
                ))
            })
    }

    /// The settings besides `train.algorithm` that define the method (they go after the
    /// profile's own, so they win).
    pub fn overrides(self) -> &'static [&'static str] {
        match self {
            Method::OursEnv => &["model.use_images=false", "model.use_env_state=true"],
            _ => &[],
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
    /// Which learners' runs (the λ ablation and Table 2 are ours alone): to run the fast
    /// environment-state rows first, say, or to split a plan between two machines.
    pub methods: Vec<Method>,
    /// Where tensors live.
    pub device: tch::Device,
    /// No progress output.
    pub quiet: bool,
    /// The ledger finished runs are kept in and restored from (see [`crate::experiments::ledger`]).
    pub ledger: Option<PathBuf>,
    /// Record the data and restore what the ledger holds, but train nothing (to rebuild the
    /// results page in a fresh home).
    pub restore_only: bool,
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
        /// Updates per online step (`train.utd`), when not the configuration's.
        utd: Option<f64>,
        /// Trials and evaluations run in lockstep (the sim waits for the model) instead of on
        /// the profile's scaled wall clock.
        lockstep: bool,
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
/// when not base, λ when set and the updates per online step when set.
pub fn finetune_name(parent: &str, variant: &str, lambda: Option<f64>, utd: Option<f64>) -> String {
    let mut s = format!("{parent}-ft");
    if variant != "base" {
        s.push('-');
        s.push_str(variant);
    }
    if let Some(l) = lambda {
        s.push_str(&format!("-lambda{l}"));
    }
    if let Some(u) = utd {
        s.push_str(&format!("-utd{u}"));
    }
    s
}

/// The name of the run that repeats finetuning run `name` in lockstep.
pub fn lockstep_name(name: &str) -> String {
    format!("{name}-lockstep")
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

/// The updates per online step of the `utd` part (1 is Table 1's own run, the paper's; 4 gives
/// each online step as many sampled transitions as the paper's batch of 256 does, at the `cpu`
/// configuration's 64).
pub const UTDS: [f64; 2] = [1.0, 4.0];

/// The methods the `utd` part finetunes at every [`UTDS`] value, from Table 1's pretrained
/// models: ours, and TD-MPC (+offline) to tell whether a gain is our method's or finetuning's.
pub const UTD_METHODS: [Method; 2] = [Method::Ours, Method::Tdmpc];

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
    let wants = |m: Method| job.methods.contains(&m);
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
    let ft_with = |task: &str,
                   from: Option<String>,
                   variant: &str,
                   seed: u64,
                   lambda: Option<f64>,
                   utd: Option<f64>,
                   lockstep: bool| {
        let stem = from.clone().unwrap_or_else(|| scratch_stem(task, seed));
        let name = finetune_name(&stem, variant, lambda, utd);
        Step::Finetune {
            name: if lockstep { lockstep_name(&name) } else { name },
            task: task.to_string(),
            variant: variant.to_string(),
            from,
            seed,
            lambda,
            utd,
            lockstep,
        }
    };
    let ft = |task: &str, from: Option<String>, variant: &str, seed: u64, lambda: Option<f64>| {
        ft_with(task, from, variant, seed, lambda, None, false)
    };
    let seeds = &job.profile.seeds;
    let table1 = |task: &str, steps: &mut Vec<Step>| {
        let main = main_dataset(task);
        data(task, &main, steps);
        for &seed in seeds {
            for m in [Method::Ours, Method::Tdmpc, Method::OursEnv] {
                if !wants(m) {
                    continue;
                }
                let p = pre(task, &main, m, seed);
                let name = pretrain_name(task, &main, m, seed);
                push(p, steps);
                push(ft(task, Some(name), "base", seed, None), steps);
            }
            if wants(Method::Scratch) {
                push(ft(task, None, "base", seed, None), steps);
            }
        }
    };
    if has(Part::Table1) && reach {
        table1("reach", &mut steps);
    }
    if has(Part::Lambda) && reach && wants(Method::Ours) {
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
        for (subset, _) in cells.iter().filter(|(_, m)| wants(*m)) {
            data("reach", subset, &mut steps);
        }
        for &seed in seeds {
            for (subset, m) in cells.into_iter().filter(|(_, m)| wants(*m)) {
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
    // Finetuning runs that start from Table 1's pretrained models of `method`, every task and
    // seed.
    let from_pretrained = |method: Method,
                           children: &dyn Fn(&str, String, u64) -> Vec<Step>,
                           steps: &mut Vec<Step>| {
        for task in &job.tasks {
            let main = main_dataset(task);
            data(task, &main, steps);
            for &seed in seeds {
                push(pre(task, &main, method, seed), steps);
                let parent = pretrain_name(task, &main, method, seed);
                for s in children(task, parent, seed) {
                    push(s, steps);
                }
            }
        }
    };
    if has(Part::Table2) && wants(Method::Ours) {
        let table2 = |task: &str, parent: String, seed: u64| -> Vec<Step> {
            variants(task)
                .iter()
                .map(|v| ft(task, Some(parent.clone()), v, seed, None))
                .collect()
        };
        from_pretrained(Method::Ours, &table2, &mut steps);
    }
    if has(Part::Utd) {
        let utd = |task: &str, parent: String, seed: u64| -> Vec<Step> {
            UTDS.iter()
                .map(|&u| {
                    let utd = (u != 1.0).then_some(u);
                    ft_with(task, Some(parent.clone()), "base", seed, None, utd, false)
                })
                .collect()
        };
        for m in UTD_METHODS.into_iter().filter(|&m| wants(m)) {
            from_pretrained(m, &utd, &mut steps);
        }
    }
    if has(Part::Lockstep) {
        // The highest utd first, where the method comparison rests; seeds before the next utd
        // and the methods side by side within a seed, so a plan cut short still compares them.
        for task in &job.tasks {
            let main = main_dataset(task);
            data(task, &main, &mut steps);
            for &u in UTDS.iter().rev() {
                let utd = (u != 1.0).then_some(u);
                for &seed in seeds {
                    for m in UTD_METHODS.into_iter().filter(|&m| wants(m)) {
                        push(pre(task, &main, m, seed), &mut steps);
                        let parent = pretrain_name(task, &main, m, seed);
                        let s = ft_with(task, Some(parent), "base", seed, None, utd, true);
                        push(s, &mut steps);
                    }
                }
            }
        }
    }
    steps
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
            methods: Method::ALL.to_vec(),
            device: tch::Device::Cpu,
            quiet: true,
            ledger: None,
            restore_only: false,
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
        // Pretraining: Table 1's 3 tasks × 3 learners (TD-MPC, ours, ours on the environment
        // state) × 2 seeds, and Table 3's 4 more cells (its TD-MPC and ours on diverse120 are
        // Table 1's) × 2 seeds.
        assert_eq!(count(|s| matches!(s, Step::Pretrain { .. })), 18 + 8);
        // Finetuning: Table 1 3 × 4 × 2, λ 3 × 2 (λ 1 is Table 1's), Table 3 4 × 2, Table 2
        // 5 variants × 2, utd 4 on 3 tasks × 2 for ours and TD-MPC (utd 1 is Table 1's), and
        // in lockstep both utds of both methods on 3 tasks × 2.
        assert_eq!(
            count(|s| matches!(s, Step::Finetune { .. })),
            24 + 6 + 8 + 10 + 12 + 24
        );
        assert_eq!(
            count(|s| matches!(s, Step::Finetune { lockstep: true, .. })),
            24
        );
        // The utd runs start from Table 1's pretrained models of ours and TD-MPC.
        assert!(steps.iter().all(|s| match s {
            Step::Finetune {
                utd: Some(_),
                from: Some(p),
                ..
            } => p.contains("-ours-s") || p.contains("-tdmpc-s"),
            Step::Finetune { utd: Some(_), .. } => false,
            _ => true,
        }));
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
        assert_eq!(steps.len(), 1 + 1 + 6 + 8);
        // utd on pick: the data, then for ours and for TD-MPC their pretraining per seed, and per
        // seed Table 1's finetuning run (utd 1) and the utd 4 one from the same parent.
        let utd = plan(&job(&[Part::Utd], &["pick"]));
        assert_eq!(utd.len(), 1 + 1 + 2 * (2 + 2 * 2));
        let names: Vec<&str> = utd
            .iter()
            .filter_map(|s| match s {
                Step::Finetune { name, .. } => Some(name.as_str()),
                _ => None,
            })
            .collect();
        assert_eq!(
            names,
            [
                "repro-pick-data-ours-s1-ft",
                "repro-pick-data-ours-s1-ft-utd4",
                "repro-pick-data-ours-s2-ft",
                "repro-pick-data-ours-s2-ft-utd4",
                "repro-pick-data-tdmpc-s1-ft",
                "repro-pick-data-tdmpc-s1-ft-utd4",
                "repro-pick-data-tdmpc-s2-ft",
                "repro-pick-data-tdmpc-s2-ft-utd4"
            ]
        );
        // lockstep on pick: the same parents as the utd part, utd 4 first, the methods side by
        // side within a seed; every run named after its real-time twin.
        let lock = plan(&job(&[Part::Lockstep], &["pick"]));
        let runs: Vec<(&str, &Option<String>, bool)> = lock
            .iter()
            .filter_map(|s| match s {
                Step::Finetune {
                    name,
                    from,
                    lockstep,
                    ..
                } => Some((name.as_str(), from, *lockstep)),
                _ => None,
            })
            .collect();
        assert_eq!(
            runs.iter().map(|r| r.0).collect::<Vec<_>>(),
            [
                "repro-pick-data-ours-s1-ft-utd4-lockstep",
                "repro-pick-data-tdmpc-s1-ft-utd4-lockstep",
                "repro-pick-data-ours-s2-ft-utd4-lockstep",
                "repro-pick-data-tdmpc-s2-ft-utd4-lockstep",
                "repro-pick-data-ours-s1-ft-lockstep",
                "repro-pick-data-tdmpc-s1-ft-lockstep",
                "repro-pick-data-ours-s2-ft-lockstep",
                "repro-pick-data-tdmpc-s2-ft-lockstep"
            ]
        );
        assert!(runs.iter().all(|r| r.2));
        assert_eq!(runs[1].1.as_deref(), Some("repro-pick-data-tdmpc-s1"));
        // Nothing else plans a lockstep run.
        assert!(!utd
            .iter()
            .chain(&steps)
            .any(|s| matches!(s, Step::Finetune { lockstep: true, .. })));
        // Table 3 and λ are reach experiments: without reach they plan nothing.
        assert!(plan(&job(&[Part::Table3, Part::Lambda], &["pick"])).is_empty());
    }

    #[test]
    fn the_methods_asked_for_bound_the_plan_and_keep_its_order() {
        let all = plan(&job(&Part::ALL, &["reach", "pick"]));
        let mut j = job(&Part::ALL, &["reach", "pick"]);
        j.methods = vec![Method::OursEnv];
        let env = plan(&j);
        let method_of = |s: &Step| -> Option<Method> {
            match s {
                Step::Pretrain { method, .. } => Some(*method),
                Step::Finetune { from: None, .. } => Some(Method::Scratch),
                Step::Finetune { from: Some(p), .. } => all.iter().find_map(|b| match b {
                    Step::Pretrain { name, method, .. } if name == p => Some(*method),
                    _ => None,
                }),
                _ => None,
            }
        };
        // Only the environment-state runs (2 seeds of 2 tasks, pretrained and finetuned), after
        // the data they need, in the full plan's order.
        let trained: Vec<&Step> = env.iter().filter(|s| method_of(s).is_some()).collect();
        assert_eq!(trained.len(), 2 * 2 * 2);
        assert!(trained
            .iter()
            .all(|s| method_of(s) == Some(Method::OursEnv)));
        let pos = |s: &Step| all.iter().position(|a| a == s).unwrap();
        assert!(env.windows(2).all(|w| pos(&w[0]) < pos(&w[1])));
        assert!(env
            .iter()
            .any(|s| matches!(s, Step::Subset { name, .. } if name == "repro-pick-data")));

        // No Scratch: no finetune without a parent. No ours: no λ, no Table 2, and utd runs
        // only from TD-MPC's pretrained models.
        j.methods = vec![Method::Tdmpc, Method::OursEnv];
        let p = plan(&j);
        assert!(!p
            .iter()
            .any(|s| matches!(s, Step::Finetune { from: None, .. })));
        assert!(!p.iter().any(|s| match s {
            Step::Finetune {
                lambda, variant, ..
            } => lambda.is_some() || variant != "base",
            _ => false,
        }));
        let utd_parents: Vec<&str> = p
            .iter()
            .filter_map(|s| match s {
                Step::Finetune {
                    utd: Some(_),
                    from: Some(f),
                    lockstep: false,
                    ..
                } => Some(f.as_str()),
                _ => None,
            })
            .collect();
        assert_eq!(utd_parents.len(), 2 * 2);
        assert!(utd_parents.iter().all(|f| f.contains("-tdmpc-s")));
        for m in Method::ALL {
            assert_eq!(Method::parse(m.slug()).unwrap(), m);
        }
        assert!(Method::parse("iql").is_err());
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
            finetune_name(&p, "base", None, None),
            "repro-reach-base50-ours-s2-ft"
        );
        assert_eq!(
            finetune_name(&p, "shape", Some(3.0), None),
            "repro-reach-base50-ours-s2-ft-shape-lambda3"
        );
        assert_eq!(
            finetune_name(&p, "base", None, Some(4.0)),
            "repro-reach-base50-ours-s2-ft-utd4"
        );
        assert_eq!(
            finetune_name(&scratch_stem("pick", 1), "base", None, None),
            "repro-pick-scratch-s1-ft"
        );
        assert_eq!(
            lockstep_name(&finetune_name(&p, "base", None, Some(4.0))),
            "repro-reach-base50-ours-s2-ft-utd4-lockstep"
        );
        assert!(Part::parse("table4").is_err());
        for p in Part::ALL {
            assert_eq!(Part::parse(p.name()).unwrap(), p);
        }
    }
}
