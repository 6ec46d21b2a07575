//! The reproduction's report: `results.md` beside plots in `results/`, written from the catalog
//! alone (the evaluation episodes of the plan's finetuning runs, the subsets' members), so it can
//! be regenerated at any time and shows exactly what has been measured: a cell not yet run reads
//! "—", one with fewer seeds than planned says how many it has. The paper's figures stand beside
//! ours, and each of its findings is checked against what was measured. A hand-written
//! discussion, `results-discussion.md` beside the report, is included as it is.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use fowm_catalog::{Catalog, Query};

use crate::config::TrainConfig;
use crate::error::LearnError;
use crate::experiments::interval::{Difference, RunDifference, RunRates};
use crate::experiments::plan::{
    datasets, finetune_name, lockstep_name, main_dataset, plan, pretrain_name, scratch_stem,
    variants, Method, Part, ReproduceJob, Step, LAMBDAS, UTDS, UTD_METHODS,
};
use crate::experiments::table::{run_success, Cell};

/// A measured cell of the page: one method's runs over the seeds (see [`Cell`]).
pub type Measured = Cell;

/// The columns of every table: online trials seen (0, 10, 20 for the paper's 20 trials
/// evaluated every 10).
fn columns(job: &ReproduceJob) -> Vec<u32> {
    let every = job.profile.eval_every.max(1) as usize;
    (0..=job.profile.trials).step_by(every).collect()
}

/// The success of `runs` after `trials` trials, over those evaluated there in full (at least
/// `episodes` complete evaluation episodes): an evaluation still under way is not a result.
pub fn measure(
    catalog: &Catalog,
    runs: &[String],
    episodes: usize,
    trials: u32,
) -> Result<Option<Measured>, LearnError> {
    let mut rates = Vec::new();
    for r in runs {
        if catalog.run(r).is_err() {
            continue;
        }
        if let Some(rate) = run_success(catalog, r, trials)? {
            if rate.episodes >= episodes {
                rates.push(rate);
            }
        }
    }
    Ok(Cell::of(&rates))
}

/// A published cell: (mean, std) in percent.
type Published = (f64, f64);
/// A published row: the cells at 0, 10 and 20 trials.
type PublishedRow = [Published; 3];

/// The paper's Table 1 (real robot): task, then per method (scratch, +offline, ours) the
/// (mean, std) at 0, 10, 20 trials.
const PAPER_TABLE1: [(&str, [PublishedRow; 3]); 3] = [
    (
        "reach",
        [
            [(0., 0.), (0., 0.), (0., 0.)],
            [(50., 18.), (67., 12.), (78., 12.)],
            [(72., 6.), (94., 6.), (89., 0.)],
        ],
    ),
    (
        "pick",
        [
            [(0., 0.), (0., 0.), (0., 0.)],
            [(0., 0.), (28., 6.), (28., 6.)],
            [(0., 0.), (33., 0.), (50., 6.)],
        ],
    ),
    (
        "kitchen",
        [
            [(0., 0.), (0., 0.), (0., 0.)],
            [(0., 0.), (33., 11.), (61., 17.)],
            [(11., 11.), (56., 11.), (78., 0.)],
        ],
    ),
];

/// The paper's Table 3 (reach): (method, dataset, [(mean, std) at 0, 10, 20]).
const PAPER_TABLE3: [(Method, &str, PublishedRow); 6] = [
    (Method::Tdmpc, "base100", [(0., 0.), (44., 12.), (83., 6.)]),
    (
        Method::Tdmpc,
        "diverse120",
        [(50., 18.), (67., 12.), (78., 12.)],
    ),
    (Method::Ours, "base50", [(0., 0.), (50., 0.), (61., 6.)]),
    (Method::Ours, "base100", [(0., 0.), (61., 6.), (89., 0.)]),
    (Method::Ours, "diverse70", [(33., 0.), (61., 6.), (89., 0.)]),
    (
        Method::Ours,
        "diverse120",
        [(72., 6.), (94., 6.), (89., 0.)],
    ),
];

/// The paper's Table 2: (task, variant as our sim names it, [(mean, std) at 0, 10, 20]).
const PAPER_TABLE2: [(&str, &str, PublishedRow); 5] = [
    ("reach", "distractor", [(22., 0.), (22., 11.), (62., 6.)]),
    ("reach", "shape", [(44., 11.), (44., 0.), (78., 11.)]),
    ("pick", "distractor", [(22., 11.), (56., 0.), (67., 11.)]),
    ("pick", "colour", [(0., 0.), (0., 0.), (0., 0.)]),
    ("kitchen", "distractor", [(0., 0.), (50., 28.), (67., 11.)]),
];

fn cell(m: Option<Measured>, planned: usize) -> String {
    match m {
        None => "—".into(),
        Some(m) => format!(
            "{:.0} ± {:.0} [{:.0}–{:.0}]{}",
            m.mean,
            m.std,
            m.pooled.lo,
            m.pooled.hi,
            if m.runs < planned {
                format!(" ({} seed{})", m.runs, if m.runs == 1 { "" } else { "s" })
            } else {
                String::new()
            }
        ),
    }
}

fn paper(p: Published) -> String {
    format!("{:.0} ± {:.0}", p.0, p.1)
}

/// The runs of one method over the job's seeds.
fn runs_of(
    job: &ReproduceJob,
    task: &str,
    dataset: &str,
    m: Method,
    variant: &str,
    lambda: Option<f64>,
    utd: Option<f64>,
) -> Vec<String> {
    job.profile
        .seeds
        .iter()
        .map(|&s| {
            let stem = match m {
                Method::Scratch => scratch_stem(task, s),
                _ => pretrain_name(task, dataset, m, s),
            };
            finetune_name(&stem, variant, lambda, utd)
        })
        .collect()
}

/// A finding of the paper and whether our numbers show it.
struct Finding {
    claim: String,
    verdict: Option<bool>,
    evidence: String,
    /// The comparisons it rests on, (claimed higher, claimed lower), for the noise column.
    gaps: Vec<(Measured, Measured)>,
}

/// The gaps a finding rests on, each as Δ with its 95 % interval (Newcombe's, from the pooled
/// episodes of each side), and whether it clears the interval.
fn noise_text(f: &Finding) -> String {
    if f.gaps.is_empty() {
        return "—".into();
    }
    let parts: Vec<String> = f
        .gaps
        .iter()
        .map(|&(a, b)| format!("Δ {}", gap_text(a, b)))
        .collect();
    parts.join("; ")
}

/// The runs behind a cell, for the interval over runs.
fn run_rates(c: Measured) -> RunRates {
    RunRates {
        mean: c.mean,
        std: c.std,
        runs: c.runs,
    }
}

/// `a` − `b` in points with its 95 % interval (Newcombe's, from the pooled episodes of each
/// side) and, where both sides have 2 runs or more, Welch's over the runs' rates; marked when
/// either includes 0.
fn gap_text(a: Measured, b: Measured) -> String {
    let d = Difference::of(a.pooled, b.pooled);
    let r = RunDifference::of(run_rates(a), run_rates(b));
    // A difference that rounds to 0 reads +0, not -0.
    let shown = |x: f64| if x.abs() < 0.5 { 0.0 } else { x };
    let mut text = format!(
        "{:+.0} [{:+.0}, {:+.0}]",
        shown(d.delta),
        shown(d.lo),
        shown(d.hi)
    );
    if let Some(r) = r {
        let _ = write!(
            text,
            ", over runs [{:+.0}, {:+.0}]",
            shown(r.lo),
            shown(r.hi)
        );
    }
    let beyond = d.excludes_zero() && r.is_none_or(|r| r.excludes_zero());
    if !beyond {
        text.push_str(" (within noise)");
    }
    text
}

/// Whether `a` is above `b` beyond both intervals of [`gap_text`].
fn gap_clears(a: Measured, b: Measured) -> bool {
    Difference::of(a.pooled, b.pooled).clears()
        && RunDifference::of(run_rates(a), run_rates(b)).is_none_or(|r| r.clears())
}

/// A finding holds only where its claim is true of the measured rates and every gap it rests on
/// clears its 95 % intervals, the episodes' and the runs'; a true claim whose gaps do not is
/// within noise, evidence either way.
fn verdict(f: &Finding) -> &'static str {
    let clear = f.gaps.iter().all(|&(a, b)| gap_clears(a, b));
    match f.verdict {
        Some(true) if clear => "holds",
        Some(true) => "within noise",
        Some(false) => "does not hold",
        None => "not measured yet",
    }
}

/// Writes `results.md` and its plots for `job` from what `catalog` holds.
pub fn write(job: &ReproduceJob, catalog: &Catalog) -> Result<(), LearnError> {
    let plots = job.docs.join("results");
    std::fs::create_dir_all(&plots).map_err(LearnError::io(&plots))?;
    let n = job.profile.seeds.len();
    let at = columns(job);
    let last = *at.last().expect("trial 0 is a column");
    // The paper's figures stand beside ours only where the columns are its own.
    let paper_shaped = at == [0, 10, 20];
    let mut page = Page {
        job,
        catalog,
        plots,
        n,
        at,
        last,
        paper_shaped,
        md: String::new(),
        findings: Vec::new(),
    };
    setup_section(&mut page)?;
    data_section(&mut page)?;
    let reach = job.tasks.iter().any(|t| t == "reach");
    if job.parts.contains(&Part::Table1) {
        table1(&mut page)?;
        crate::experiments::reports::section(&mut page.md, job);
    }
    if job.parts.contains(&Part::Table3) && reach {
        table3(&mut page)?;
    }
    if job.parts.contains(&Part::Table2) {
        table2(&mut page)?;
    }
    if job.parts.contains(&Part::Lambda) && reach {
        lambda_section(&mut page)?;
    }
    if job.parts.contains(&Part::Utd) {
        utd_section(&mut page)?;
    }
    if job.parts.contains(&Part::Lockstep) {
        lockstep_section(&mut page)?;
    }
    findings_section(&mut page)?;
    write_atomically(&job.docs.join("results.md"), page.md.as_bytes())
}

/// The page as it is written, section by section, and what every section needs.
struct Page<'a> {
    job: &'a ReproduceJob,
    catalog: &'a Catalog,
    /// The folder of the page's plots.
    plots: PathBuf,
    /// Seeds planned per cell.
    n: usize,
    /// The table columns (online trials seen).
    at: Vec<u32>,
    /// The last column.
    last: u32,
    /// The columns are the paper's own, so its figures can stand beside ours.
    paper_shaped: bool,
    /// The Markdown so far.
    md: String,
    /// The findings the tables checked.
    findings: Vec<Finding>,
}

/// The page's title, how it was made, and the settings every number was measured with.
fn setup_section(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog) = (page.job, page.catalog);
    let p = &job.profile;
    let md = &mut page.md;
    let seeds: Vec<String> = p.seeds.iter().map(|s| s.to_string()).collect();
    let _ = writeln!(
        md,
        "# Reproducing the paper's findings on the simulated rig\n\n\
         Generated from the catalog by\n\n```\n{command}\n```\n\n\
         Rerun it to continue the plan where it stopped and to regenerate this page \
         (`--report-only` rewrites the page without running anything, `--plan` lists the steps, \
         each done or to do). Every number is the success rate (%) over {eval} evaluation \
         episodes per run (the task's 18 fixed positions, then seeded ones), mean ± std over \
         seeds with the 95 % interval of the pooled episodes; \"—\" is a cell not run yet, and \
         \"(1 seed)\" or \"(2 seeds)\" one with fewer seeds than planned. The paper's real-robot figures stand \
         beside ours for shape; our rig is the simulated one, our models the `{config}` \
         configuration.\n",
        command = command_line(job),
        eval = p.eval_episodes,
        config = p.config,
    );
    if let Some(l) = &job.ledger {
        let restored = catalog
            .runs()?
            .iter()
            .filter(|r| {
                r.notes
                    .as_deref()
                    .is_some_and(|n| n.contains("restored from the ledger"))
            })
            .count();
        let _ = writeln!(
            md,
            "The plan runs over many sessions, each in a fresh home: every finished run is kept \
             in the ledger `{}` (its record, its episodes' metadata, its model reports, a \
             pretraining run's checkpoint), and each session records the offline data again \
             (the same episodes under the same ids) and restores the runs kept before it. \
             {restored} of the runs behind this page were restored that way (their catalog notes \
             say so; `results/README.md` says what the ledger holds).\n",
            l.display()
        );
    }
    let _ = writeln!(md, "## Setup\n");
    let _ = writeln!(md, "| setting | value |\n|---|---|");
    let _ = writeln!(
        md,
        "| configuration | `{}`{} |",
        p.config,
        if p.set.is_empty() {
            String::new()
        } else {
            format!(" with `{}`", p.set.join(" "))
        }
    );
    let _ = writeln!(md, "| offline pretraining | {} updates |", p.updates);
    let _ = writeln!(md, "| seeds (`train.seed`) | {} |", seeds.join(", "));
    let _ = writeln!(
        md,
        "| online trials | {}, evaluated every {} |",
        p.trials, p.eval_every
    );
    let fixed = fowm_sim::task::EVAL_STARTS;
    let evaluation = if p.eval_episodes > fixed {
        format!(
            "{} episodes: the task's {fixed} fixed positions, then seeded starts",
            p.eval_episodes
        )
    } else {
        format!("{} episodes at the task's fixed positions", p.eval_episodes)
    };
    let _ = writeln!(md, "| evaluation | {evaluation} |");
    let _ = writeln!(
        md,
        "| sim clock while recording the offline data | lockstep: one control period per step |"
    );
    let _ = writeln!(
        md,
        "| sim time scale while acting | {}{} |",
        p.time_scale,
        if job.parts.contains(&Part::Lockstep) {
            " (the lockstep section's runs: lockstep)"
        } else {
            ""
        }
    );
    let (t, by_method) = acting_timing(job, catalog)?;
    let _ = writeln!(
        md,
        "| control steps that overran their slot while acting | evaluation {}, online trials {} |",
        share(t.eval),
        share(t.trials)
    );
    // Planners differ in cost, so the share differs by method: each acts under its own timing.
    let each: Vec<String> = by_method
        .iter()
        .map(|(m, t)| {
            format!(
                "{}: evaluation {}, online trials {}",
                m.label(),
                share(t.eval),
                share(t.trials)
            )
        })
        .collect();
    if !each.is_empty() {
        let _ = writeln!(md, "| the same, by method | {} |", each.join("; "));
    }
    let _ = writeln!(md, "| data scale | {} |", p.data_scale);
    let holdout = TrainConfig::resolve(&p.config, &p.set)?.train.holdout;
    let _ = writeln!(
        md,
        "| offline episodes held out of training | {:.0} % by id hash (`train.holdout`), for the \
         model report (docs/model-report.md); the paper trains on all of them |",
        100.0 * holdout
    );
    let _ = writeln!(md, "| machine | {} |", machine(job.device));
    let _ = writeln!(md);
    let _ = writeln!(
        md,
        "Runs: TD-MPC is `train.algorithm=tdmpc` (2 Qs, λ 0, TD-MPC's value target and policy \
         loss), ours `train.algorithm=fowm`. TD-MPC (scratch) is `fowm learn finetune --scratch`: \
         random weights, online trials only, states standardised by its first trial. Each \
         finetuning run acts its trials with the planner's exploration noise, records them into \
         the catalog (source `online`) and learns from balanced offline/online batches, \
         len(trial) updates per trial (the paper's utd 1){}.\n",
        if job.parts.contains(&Part::Utd) {
            format!(
                "; the utd section's rows make {} × len(trial)",
                UTDS[UTDS.len() - 1]
            )
        } else {
            String::new()
        }
    );

    Ok(())
}

/// The offline data each task recorded, as the catalog holds it.
fn data_section(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog) = (page.job, page.catalog);
    let md = &mut page.md;
    let _ = writeln!(md, "## Offline data\n");
    let _ = writeln!(md, "Recorded on the sim rig in lockstep (`fowm record policy --lockstep`: each step exactly one control period of the sim, so the same seeds give the same episodes on any machine) with `--policy scripted` (the noisy expert at its default noise, standing in for the paper's behaviour-cloning data: about half of its reach episodes succeed, more of its pick and kitchen ones, as the table shows) and `--policy explore` (random exploration, the paper's \"diverse\" trajectories), tagged, and frozen as subsets with `fowm catalog subset create NAME --query \"task=T status=complete tag=...\"`. The content hash is this home's: it covers the episode files, which carry the wall-clock time of their recording, so each home's differs; what the ledger checks is that the episodes (ids, lengths, returns, successes) are the same.\n");
    let _ = writeln!(
        md,
        "| subset | episodes | successful | transitions | content hash |\n|---|---|---|---|---|"
    );
    for task in &job.tasks {
        for (name, _) in datasets(task) {
            match catalog.subset(&name) {
                Ok(d) => {
                    let (mut ok, mut steps) = (0, 0u64);
                    for id in &d.members {
                        let m = catalog.get(id)?.meta;
                        ok += usize::from(m.success == Some(true));
                        steps += m.length;
                    }
                    let _ = writeln!(
                        md,
                        "| `{name}` | {} | {ok} | {steps} | `{}` |",
                        d.members.len(),
                        d.subset.content_hash.chars().take(19).collect::<String>()
                    );
                }
                Err(_) => {
                    let _ = writeln!(md, "| `{name}` | — | | | |");
                }
            }
        }
    }
    let _ = writeln!(md);

    Ok(())
}

/// Table 1 (offline-to-online): the three methods on every task against online trials.
fn table1(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog, n, last, paper_shaped) =
        (page.job, page.catalog, page.n, page.last, page.paper_shaped);
    let p = &job.profile;
    let at = page.at.clone();
    let plots = page.plots.clone();
    let md = &mut page.md;
    let findings = &mut page.findings;
    let methods = [
        Method::Scratch,
        Method::Tdmpc,
        Method::Ours,
        Method::OursEnv,
    ];
    let mut shown = Vec::new();
    let _ = writeln!(md, "## Table 1: offline-to-online\n");
    let _ = writeln!(
        md,
        "\"ours (env. state)\" is not in the paper: the same method on proprioception plus the \
         detectors' environment state (where the task's objects are), no images \
         (`model.use_env_state`, docs/model-report.md). The other columns are the paper's \
         image setting.\n"
    );
    let mut h = "| task | trials |".to_string();
    for m in methods {
        let _ = write!(h, " {} |", m.label());
    }
    if paper_shaped {
        h.push_str(" paper: scratch | paper: +offline | paper: ours |");
    }
    let cols = h.matches('|').count() - 1;
    let _ = writeln!(md, "{h}\n|{}", "---|".repeat(cols));
    for task in &job.tasks {
        let main = main_dataset(task);
        let paper_rows = PAPER_TABLE1.iter().find(|(t, _)| t == task).map(|(_, r)| r);
        let mut banded = Vec::new();
        let mut at20 = Vec::new();
        for m in methods {
            let runs = runs_of(job, task, &main, m, "base", None, None);
            let mut cells = Vec::new();
            for &t in &at {
                if let Some(x) = measure(catalog, &runs, p.eval_episodes, t)? {
                    cells.push((t, x));
                }
            }
            at20.push(measure(catalog, &runs, p.eval_episodes, last)?);
            banded.push(seed_band(m.label(), &cells));
        }
        for (k, &t) in at.iter().enumerate() {
            let mut row = format!("| {task} | {t} |");
            for m in methods {
                let runs = runs_of(job, task, &main, m, "base", None, None);
                let _ = write!(
                    row,
                    " {} |",
                    cell(measure(catalog, &runs, p.eval_episodes, t)?, n)
                );
            }
            if let Some(pr) = paper_rows.filter(|_| paper_shaped) {
                for pm in pr {
                    let _ = write!(row, " {} |", paper(pm[k]));
                }
            }
            let _ = writeln!(md, "{row}");
        }
        shown.push(write_success_chart(
            &format!("table 1, {task}: success vs online trials"),
            banded,
            &plots.join(format!("table1-{task}.svg")),
        )?);
        let (s, t, o) = (at20[0], at20[1], at20[2]);
        findings.push(Finding {
            claim: format!(
                "{task}, after {last} trials: ours ≥ TD-MPC (+offline) > TD-MPC (scratch)"
            ),
            verdict: match (s, t, o) {
                (Some(s), Some(t), Some(o)) => Some(o.mean >= t.mean && t.mean > s.mean),
                _ => None,
            },
            evidence: format!("{} / {} / {}", cell(o, n), cell(t, n), cell(s, n)),
            gaps: match (s, t, o) {
                (Some(s), Some(t), Some(o)) => vec![(o, t), (t, s)],
                _ => Vec::new(),
            },
        });
    }
    let _ = writeln!(
        md,
        "\nEach line is the mean over seeds; the band around it is ± one standard deviation over \
         seeds, as the table's ± (none where one seed ran). Each chart is also beside it as PNG \
         (`results/table1-TASK.png`).\n"
    );
    for (task, file) in job.tasks.iter().zip(&shown) {
        if let Some(file) = file {
            let _ = writeln!(md, "![table 1 {task}](results/{file})");
        }
    }
    let _ = writeln!(md);
    Ok(())
}

/// Table 3 (reach): which offline data the pretraining used.
fn table3(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog, n, paper_shaped) = (page.job, page.catalog, page.n, page.paper_shaped);
    let p = &job.profile;
    let at = page.at.clone();
    let md = &mut page.md;
    let findings = &mut page.findings;
    let _ = writeln!(
        md,
        "## Table 3: base against diverse offline data (reach)\n"
    );
    let _ = writeln!(md, "{}", header(&["method", "data"], &at, paper_shaped));
    let mut at0 = std::collections::HashMap::new();
    for (m, data, pr) in PAPER_TABLE3 {
        let subset = format!("repro-reach-{data}");
        let runs = runs_of(job, "reach", &subset, m, "base", None, None);
        let mut row = format!("| {} | {data} |", m.label());
        for &t in &at {
            let x = measure(catalog, &runs, p.eval_episodes, t)?;
            if t == 0 {
                at0.insert((m.slug(), data), x);
            }
            let _ = write!(row, " {} |", cell(x, n));
        }
        for v in pr.iter().filter(|_| paper_shaped) {
            let _ = write!(row, " {} |", paper(*v));
        }
        let _ = writeln!(md, "{row}");
    }
    let _ = writeln!(md);
    for (m, base, diverse) in [
        (Method::Ours, "base50", "diverse70"),
        (Method::Ours, "base100", "diverse120"),
        (Method::Tdmpc, "base100", "diverse120"),
    ] {
        let (b, d) = (at0[&(m.slug(), base)], at0[&(m.slug(), diverse)]);
        findings.push(Finding {
            claim: format!("{}: {diverse} beats {base} at 0 trials", m.label()),
            verdict: match (b, d) {
                (Some(b), Some(d)) => Some(d.mean > b.mean),
                _ => None,
            },
            evidence: format!("{} against {}", cell(d, n), cell(b, n)),
            gaps: b.zip(d).map(|(b, d)| vec![(d, b)]).unwrap_or_default(),
        });
    }
    Ok(())
}

/// Table 2: finetuning on variants of the task the model was pretrained on.
fn table2(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog, n, last, paper_shaped) =
        (page.job, page.catalog, page.n, page.last, page.paper_shaped);
    let p = &job.profile;
    let at = page.at.clone();
    let md = &mut page.md;
    let findings = &mut page.findings;
    let _ = writeln!(md, "## Table 2: finetuning to unseen variants (ours)\n");
    let _ = writeln!(md, "{}", header(&["task", "variant"], &at, paper_shaped));
    for task in &job.tasks {
        let main = main_dataset(task);
        for v in variants(task) {
            let runs = runs_of(job, task, &main, Method::Ours, v, None, None);
            let mut row = format!("| {task} | {v} |");
            let mut got = Vec::new();
            for &t in &at {
                let x = measure(catalog, &runs, p.eval_episodes, t)?;
                got.push(x);
                let _ = write!(row, " {} |", cell(x, n));
            }
            let paper_row = PAPER_TABLE2.iter().find(|(t, vv, _)| t == task && vv == v);
            let (before, after) = (got[0], got[got.len() - 1]);
            // The paper's trials raised every variant but pick colour, which stayed at 0.
            let gained = paper_row.is_none_or(|(_, _, pr)| pr[2].0 > pr[0].0);
            findings.push(if gained {
                Finding {
                    claim: format!(
                        "{task} {v}: ours after {last} trials above 0 trials (unseen variant)"
                    ),
                    verdict: before.zip(after).map(|(b, a)| a.mean > b.mean),
                    evidence: format!("{} against {}", cell(after, n), cell(before, n)),
                    gaps: before
                        .zip(after)
                        .map(|(b, a)| vec![(a, b)])
                        .unwrap_or_default(),
                }
            } else {
                Finding {
                    claim: format!(
                        "{task} {v}: ours never succeeds, before or after {last} trials"
                    ),
                    verdict: before
                        .zip(after)
                        .map(|(b, a)| b.mean == 0.0 && a.mean == 0.0),
                    evidence: format!("{} and {}", cell(before, n), cell(after, n)),
                    gaps: Vec::new(),
                }
            });
            if let Some((_, _, pr)) = paper_row.filter(|_| paper_shaped) {
                for x in pr {
                    let _ = write!(row, " {} |", paper(*x));
                }
            }
            let _ = writeln!(md, "{row}");
        }
    }
    let _ = writeln!(md);
    Ok(())
}

/// The test-time uncertainty coefficient λ.
fn lambda_section(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog, n, last) = (page.job, page.catalog, page.n, page.last);
    let p = &job.profile;
    let at = page.at.clone();
    let plots = page.plots.clone();
    let md = &mut page.md;
    let findings = &mut page.findings;
    let _ = writeln!(md, "## The uncertainty coefficient λ (reach, ours)\n");
    let _ = writeln!(md, "λ is a test-time setting: every row finetunes the same pretrained models (`ours` on `repro-reach-diverse120`), acting and evaluating with its λ. The paper shows this ablation on D4RL only (its Figure 5), without a table.\n");
    let _ = writeln!(md, "{}", header(&["λ"], &at, false));
    let main = main_dataset("reach");
    let mut by = Vec::new();
    let mut banded = Vec::new();
    for l in LAMBDAS {
        let runs = runs_of(
            job,
            "reach",
            &main,
            Method::Ours,
            "base",
            (l != 1.0).then_some(l),
            None,
        );
        let mut row = format!("| {l} |");
        let mut got = Vec::new();
        let mut cells = Vec::new();
        for &t in &at {
            let x = measure(catalog, &runs, p.eval_episodes, t)?;
            if let Some(x) = x {
                cells.push((t, x));
            }
            got.push(x);
            let _ = write!(row, " {} |", cell(x, n));
        }
        let _ = writeln!(md, "{row}");
        banded.push(seed_band(&format!("λ {l}"), &cells));
        by.push((l, got[0], got[got.len() - 1]));
    }
    let lambda_file = write_success_chart(
        "λ ablation, reach: success vs online trials",
        banded,
        &plots.join("lambda.svg"),
    )?;
    if let Some(file) = lambda_file {
        let _ = writeln!(md, "\n![lambda](results/{file})\n");
    }
    let zero = by[0];
    let best_pos = |k: usize| {
        by[1..]
            .iter()
            .filter_map(|b| if k == 0 { b.1 } else { b.2 })
            .fold(None, |a: Option<Measured>, x| match a {
                Some(a) if a.mean >= x.mean => Some(a),
                _ => Some(x),
            })
    };
    for (k, when) in [(0usize, "offline"), (1, "after the trials")] {
        let z = if k == 0 { zero.1 } else { zero.2 };
        let b = best_pos(k);
        findings.push(Finding {
            claim: format!("λ > 0 beats λ = 0 {when}"),
            verdict: match (z, b) {
                (Some(z), Some(b)) => Some(b.mean > z.mean),
                _ => None,
            },
            evidence: format!("best λ > 0: {}, λ 0: {}", cell(b, n), cell(z, n)),
            gaps: b.zip(z).map(|(b, z)| vec![(b, z)]).unwrap_or_default(),
        });
    }
    let (one, twenty) = (by[1].2, by[3].2);
    findings.push(Finding {
        claim: format!("very large λ (20) hurts online: below λ 1 after {last} trials"),
        verdict: match (one, twenty) {
            (Some(o), Some(t)) => Some(t.mean < o.mean),
            _ => None,
        },
        evidence: format!("λ 20: {}, λ 1: {}", cell(twenty, n), cell(one, n)),
        gaps: one
            .zip(twenty)
            .map(|(o, t)| vec![(o, t)])
            .unwrap_or_default(),
    });
    Ok(())
}

/// Updates per online step while finetuning ours and TD-MPC (+offline): not a finding of the
/// paper, so each row's difference from the same method's Table 1 run (utd 1) is shown with its
/// interval beside it, not among the findings.
fn utd_section(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog, n, last) = (page.job, page.catalog, page.n, page.last);
    let p = &job.profile;
    let at = page.at.clone();
    let md = &mut page.md;
    let _ = writeln!(md, "## Updates per online step\n");
    let _ = writeln!(
        md,
        "Not in the paper, which makes one update per online step (utd 1, Table 1's runs). Every \
         row finetunes the same pretrained models as Table 1's row of its method, making \
         `train.utd` updates per step of each trial; the last column is the difference from the \
         same method at utd 1 after {last} trials, in points, with its 95 % intervals (Newcombe's, \
         from the pooled episodes, and Welch's over runs).\n"
    );
    let last_column = format!("Δ after {last} against utd 1");
    let _ = writeln!(
        md,
        "{}",
        header_with(
            &["task", "method", "updates per step"],
            &at,
            false,
            &[&last_column]
        )
    );
    for task in &job.tasks {
        let main = main_dataset(task);
        for m in UTD_METHODS.into_iter().filter(|m| job.methods.contains(m)) {
            let mut rows = Vec::new();
            for u in UTDS {
                let utd = (u != 1.0).then_some(u);
                let runs = runs_of(job, task, &main, m, "base", None, utd);
                let mut cells = Vec::new();
                for &t in &at {
                    cells.push(measure(catalog, &runs, p.eval_episodes, t)?);
                }
                rows.push((u, cells));
            }
            // UTDS begins with 1, Table 1's runs: the base every other row is compared with.
            let base = rows[0].1.last().copied().flatten();
            for (u, cells) in &rows {
                let mut row = format!("| {task} | {} | {u} |", m.label());
                for &x in cells {
                    let _ = write!(row, " {} |", cell(x, n));
                }
                let delta = match (cells.last().copied().flatten(), base) {
                    (Some(a), Some(b)) if *u != 1.0 => gap_text(a, b),
                    _ => "—".into(),
                };
                let _ = writeln!(md, "{row} {delta} |");
            }
        }
    }
    let _ = writeln!(md);
    Ok(())
}

/// The `utd` part's runs beside their repeats in lockstep, and the method comparison each clock
/// gives: not a finding of the paper, a check on how much of a gap between methods is the time
/// they take to plan.
fn lockstep_section(page: &mut Page<'_>) -> Result<(), LearnError> {
    let (job, catalog, n, last) = (page.job, page.catalog, page.n, page.last);
    let p = &job.profile;
    let at = page.at.clone();
    let md = &mut page.md;
    let _ = writeln!(md, "## Acting in lockstep\n");
    let _ = writeln!(
        md,
        "Not in the paper, whose robot runs in real time. Every lockstep row repeats the \
         real-time row above it from the same pretrained models and seeds, with the sim waiting \
         for the model: each control step is exactly one period of simulated time however long \
         planning took, so no step overruns its slot, while the real-time rows act on the wall \
         clock at time scale {} (the Setup table gives their overrun shares). The last column is \
         the lockstep row's difference from the real-time one after {last} trials, in points, \
         with its 95 % intervals (Newcombe's, from the pooled episodes, and Welch's over runs). \
         Below the table, ours against TD-MPC (+offline) under each clock, then with both \
         clocks' runs together: a lockstep run is another draw of its real-time twin's setting, \
         so together they are twice the runs.\n",
        p.time_scale
    );
    let last_column = format!("Δ after {last}, lockstep against real time");
    let _ = writeln!(
        md,
        "{}",
        header_with(
            &["task", "method", "updates per step", "clock"],
            &at,
            false,
            &[&last_column]
        )
    );
    let methods: Vec<Method> = UTD_METHODS
        .into_iter()
        .filter(|m| job.methods.contains(m))
        .collect();
    // (task, utd, method, real-time and lockstep cells after the last trial, and the cell of
    // both clocks' runs together) for the comparisons below the table.
    let mut finals = Vec::new();
    for task in &job.tasks {
        let main = main_dataset(task);
        for &m in &methods {
            for u in UTDS.iter().rev().copied() {
                let utd = (u != 1.0).then_some(u);
                let wall = runs_of(job, task, &main, m, "base", None, utd);
                let lock: Vec<String> = wall.iter().map(|r| lockstep_name(r)).collect();
                let mut ends = Vec::new();
                for (clock, runs) in [("real time", &wall), ("lockstep", &lock)] {
                    let mut row = format!("| {task} | {} | {u} | {clock} |", m.label());
                    let mut cells = Vec::new();
                    for &t in &at {
                        let c = measure(catalog, runs, p.eval_episodes, t)?;
                        let _ = write!(row, " {} |", cell(c, n));
                        cells.push(c);
                    }
                    ends.push(cells.last().copied().flatten());
                    let delta = match (clock, ends.as_slice()) {
                        ("lockstep", [Some(w), Some(l)]) => gap_text(*l, *w),
                        _ => "—".into(),
                    };
                    let _ = writeln!(md, "{row} {delta} |");
                }
                let both: Vec<String> = wall.iter().chain(&lock).cloned().collect();
                let together = measure(catalog, &both, p.eval_episodes, last)?;
                finals.push((task.clone(), u, m, ends[0], ends[1], together));
            }
        }
    }
    let _ = writeln!(md);
    // Ours against TD-MPC (+offline) under each clock, where both are measured.
    let mut lines = Vec::new();
    let gap = |a: &Option<Measured>, b: &Option<Measured>| match (a, b) {
        (Some(a), Some(b)) => gap_text(*a, *b),
        _ => "not measured yet".into(),
    };
    let find = |task: &str, u: f64, m: Method| {
        finals
            .iter()
            .find(|(t, v, o, ..)| t == task && *v == u && *o == m)
    };
    for (task, u, m, wall, lock, _) in &finals {
        if *m != Method::Ours {
            continue;
        }
        let Some((_, _, _, twall, tlock, _)) = find(task, *u, Method::Tdmpc) else {
            continue;
        };
        lines.push(format!(
            "- {task}, utd {u}, after {last} trials: ours − TD-MPC (+offline) {} in real time, \
             {} in lockstep.",
            gap(wall, twall),
            gap(lock, tlock)
        ));
    }
    let (high, low) = (UTDS[UTDS.len() - 1], UTDS[0]);
    let both_methods = methods.contains(&Method::Ours) && methods.contains(&Method::Tdmpc);
    for task in job.tasks.iter().filter(|_| both_methods) {
        let both = |u: f64, m: Method| find(task, u, m).and_then(|f| f.5);
        lines.push(format!(
            "- {task}, both clocks together, after {last} trials: ours − TD-MPC (+offline) {} at \
             utd {high}, {} at utd {low}; utd {high} − utd {low} {} for ours, {} for TD-MPC \
             (+offline).",
            gap(&both(high, Method::Ours), &both(high, Method::Tdmpc)),
            gap(&both(low, Method::Ours), &both(low, Method::Tdmpc)),
            gap(&both(high, Method::Ours), &both(low, Method::Ours)),
            gap(&both(high, Method::Tdmpc), &both(low, Method::Tdmpc)),
        ));
    }
    if !lines.is_empty() {
        let _ = writeln!(md, "{}\n", lines.join("\n"));
    }
    Ok(())
}

/// The paper's findings, each checked against the measured gaps and their noise, then the
/// discussion kept beside the page.
fn findings_section(page: &mut Page<'_>) -> Result<(), LearnError> {
    let job = page.job;
    let p = &job.profile;
    let md = &mut page.md;
    let findings = &mut page.findings;
    let _ = writeln!(md, "## The paper's findings, checked\n");
    let _ = writeln!(
        md,
        "Δ is the measured difference behind a finding in points, with its 95 % interval \
         (Newcombe's, from the Wilson intervals of all the evaluation episodes behind each \
         side: {} per seed) and, \"over runs\", Welch's 95 % interval for the difference of \
         the mean success over the seeds, each run one draw: the episodes of one run share its \
         model, so runs of one setting can differ by more than the pooled episodes allow. A \
         finding holds only when its claim is true and every gap it rests on clears both \
         intervals; a true claim whose gaps do not is within noise, evidence neither way. Cells \
         show mean ± std over seeds and, in brackets, the 95 % Wilson interval of the pooled \
         episodes.\n",
        p.eval_episodes
    );
    let _ = writeln!(
        md,
        "| finding | here | measured | Δ [95 % interval] |\n|---|---|---|---|"
    );
    for f in findings.iter() {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            f.claim,
            verdict(f),
            f.evidence,
            noise_text(f)
        );
    }
    let _ = writeln!(md);
    let discussion = job.docs.join("results-discussion.md");
    match std::fs::read_to_string(&discussion) {
        Ok(text) => {
            let _ = writeln!(md, "{}", text.trim_end());
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(LearnError::io(&discussion)(e)),
    }

    Ok(())
}

/// A table header: `first` columns, then one per trial count (and the paper's when shaped
/// like it), and the separator line.
fn header(first: &[&str], at: &[u32], paper_shaped: bool) -> String {
    header_with(first, at, paper_shaped, &[])
}

/// [`header`] with `trailing` columns after the trial counts.
fn header_with(first: &[&str], at: &[u32], paper_shaped: bool, trailing: &[&str]) -> String {
    let mut h = String::from("|");
    for f in first {
        h.push_str(&format!(" {f} |"));
    }
    for (i, t) in at.iter().enumerate() {
        h.push_str(&if i == 0 {
            format!(" {t} trials |")
        } else {
            format!(" {t} |")
        });
    }
    if paper_shaped {
        for (i, t) in at.iter().enumerate() {
            h.push_str(&if i == 0 {
                format!(" paper: {t} |")
            } else {
                format!(" {t} |")
            });
        }
    }
    for c in trailing {
        h.push_str(&format!(" {c} |"));
    }
    let cols = h.matches('|').count() - 1;
    format!("{h}\n|{}", "---|".repeat(cols))
}

/// The command that regenerates this report (and continues the plan).
fn command_line(job: &ReproduceJob) -> String {
    let p = &job.profile;
    let list = |v: Vec<String>| v.join(",");
    let mut c = format!(
        "fowm --home {} learn reproduce --tasks {} --parts {} --config {}",
        job.home.root().display(),
        job.tasks.join(","),
        list(job.parts.iter().map(|p| p.name().to_string()).collect()),
        p.config
    );
    for s in &p.set {
        c.push_str(&format!(" --set {s}"));
    }
    c.push_str(&format!(
        " --updates {} --seeds {} --trials {} --eval-every {} --eval-episodes {} \
         --time-scale {} --data-scale {} --runs {} --docs {}",
        p.updates,
        list(p.seeds.iter().map(|s| s.to_string()).collect()),
        p.trials,
        p.eval_every,
        p.eval_episodes,
        p.time_scale,
        p.data_scale,
        job.runs.display(),
        job.docs.display()
    ));
    if let Some(l) = &job.ledger {
        c.push_str(&format!(" --ledger {}", l.display()));
    }
    c
}

/// A method's success curve with its spread over seeds: mean ± one standard deviation at each
/// evaluation point, clamped to 0..100 % (the table's ± cells).
fn seed_band(name: &str, cells: &[(u32, Measured)]) -> fowm_plot::Series {
    let points = cells.iter().map(|(t, c)| (f64::from(*t), c.mean)).collect();
    let band = fowm_plot::Band {
        lo: cells
            .iter()
            .map(|(_, c)| (c.mean - c.std).max(0.0))
            .collect(),
        hi: cells
            .iter()
            .map(|(_, c)| (c.mean + c.std).min(100.0))
            .collect(),
    };
    fowm_plot::Series::new(name, points).with_band(band)
}

/// Writes a success-against-trials chart of `series` as SVG at `path` and as PNG beside it
/// (the same chart, its text in a system font), and returns the SVG's file name for the page;
/// a chart with nothing to draw yet (no run measured) is written as neither.
fn write_success_chart(
    title: &str,
    series: Vec<fowm_plot::Series>,
    path: &Path,
) -> Result<Option<String>, LearnError> {
    let mut c = fowm_plot::Chart::new(title, "online trials", "success (%)")
        .size(640, 360)
        .y_range(0.0, 100.0);
    c.series = series
        .into_iter()
        .filter(|s| !s.points.is_empty())
        .collect();
    let written = crate::runs::plot::write_chart(&c, &path.with_extension(""))?;
    Ok(written.and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned())))
}

/// How often the model thought longer than one control period while it acted, over the plan's
/// finetuning runs on the wall clock so far (the lockstep part's cannot overrun): (steps that
/// overran their slot, steps), for the evaluation episodes and for the online trials. An overrun lets the arm travel longer on the previous command, so
/// this says how far the timing of the sim at this time scale stood from the rig's.
#[derive(Debug, Default, PartialEq)]
struct ActingTiming {
    eval: (u64, u64),
    trials: (u64, u64),
}

/// The plan's overall timing, and each method's that acted (in [`Method::ALL`]'s order).
fn acting_timing(
    job: &ReproduceJob,
    catalog: &Catalog,
) -> Result<(ActingTiming, Vec<(Method, ActingTiming)>), LearnError> {
    let steps = plan(job);
    let method_of = |from: &Option<String>| match from {
        None => Some(Method::Scratch),
        Some(parent) => steps.iter().find_map(|s| match s {
            Step::Pretrain { name, method, .. } if name == parent => Some(*method),
            _ => None,
        }),
    };
    let mut total = ActingTiming::default();
    let mut by_method: Vec<(Method, ActingTiming)> = Method::ALL
        .iter()
        .map(|&m| (m, ActingTiming::default()))
        .collect();
    for step in &steps {
        // Lockstep runs keep no wall clock: none of their steps can overrun.
        let Step::Finetune {
            name,
            from,
            lockstep: false,
            ..
        } = step
        else {
            continue;
        };
        if catalog.run(name).is_err() {
            continue;
        }
        let method = method_of(from);
        for id in catalog.query_ids(&Query::parse(&format!("run={name}"))?)? {
            let meta = catalog.get(&id)?.meta;
            let overran = meta
                .extra
                .get("control_overruns")
                .and_then(|v| v.as_u64())
                .unwrap_or(0);
            let eval = meta.extra.get("eval").and_then(|v| v.as_bool()) == Some(true);
            let add = |t: &mut ActingTiming| {
                let slot = if eval { &mut t.eval } else { &mut t.trials };
                slot.0 += overran;
                slot.1 += meta.length;
            };
            add(&mut total);
            if let Some((_, t)) = by_method.iter_mut().find(|(m, _)| Some(*m) == method) {
                add(t);
            }
        }
    }
    by_method.retain(|(_, t)| t.eval.1 + t.trials.1 > 0);
    Ok((total, by_method))
}

/// "130 of 2917 (4.5 %)", or "—" before anything acted.
fn share((part, whole): (u64, u64)) -> String {
    if whole == 0 {
        return "—".into();
    }
    format!(
        "{part} of {whole} ({:.1} %)",
        100.0 * part as f64 / whole as f64
    )
}

/// The machine, for the report: CPU model, cores, libtorch's threads, the device.
fn machine(device: tch::Device) -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!(
        "{cpu}, {cores} cores, libtorch {} threads, device {device:?}",
        tch::get_num_threads()
    )
}

/// Writes `bytes` to `path` through a temporary file beside it, so a reader never sees half.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let tmp = path.with_extension("md.tmp");
    std::fs::write(&tmp, bytes).map_err(LearnError::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(LearnError::io(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::interval::Rate;

    /// `seeds` seeds of 18 episodes each with `successes` successes in all.
    fn m(successes: usize, seeds: usize) -> Measured {
        let pooled = Rate::of(successes, 18 * seeds).unwrap();
        Measured {
            mean: pooled.percent,
            std: 0.0,
            runs: seeds,
            episodes: pooled.episodes,
            pooled,
        }
    }

    fn finding(verdict: Option<bool>, gaps: Vec<(Measured, Measured)>) -> Finding {
        Finding {
            claim: String::new(),
            verdict,
            evidence: String::new(),
            gaps,
        }
    }

    #[test]
    fn a_finding_holds_only_when_its_gaps_clear_their_intervals() {
        // 27 of 36 against 9 of 36 clears (Δ 50, interval [+27, +66]).
        let f = finding(Some(true), vec![(m(27, 2), m(9, 2))]);
        assert_eq!(verdict(&f), "holds");
        assert_eq!(noise_text(&f), "Δ +50 [+27, +66], over runs [+50, +50]");
        // 10 of 18 against 8 of 18 is true of the rates but within noise.
        let f = finding(Some(true), vec![(m(10, 1), m(8, 1))]);
        assert_eq!(verdict(&f), "within noise");
        assert!(
            noise_text(&f).ends_with("(within noise)"),
            "{}",
            noise_text(&f)
        );
        // A claim the rates contradict does not hold, whatever the noise.
        assert_eq!(
            verdict(&finding(Some(false), vec![(m(8, 1), m(10, 1))])),
            "does not hold"
        );
        // Clear over the pooled episodes but not over runs that spread widely: within noise.
        // 44 against 27 of 108 (3 runs of 36 each), runs at 44/44/31 % and 25/31/19 %.
        let spread = |successes: usize, std: f64| {
            let pooled = Rate::of(successes, 108).unwrap();
            Measured {
                mean: pooled.percent,
                std,
                runs: 3,
                episodes: 108,
                pooled,
            }
        };
        let (a, b) = (spread(44, 6.5), spread(27, 4.5));
        assert!(Difference::of(a.pooled, b.pooled).clears());
        let f = finding(Some(true), vec![(a, b)]);
        assert_eq!(verdict(&f), "within noise", "{}", noise_text(&f));
        assert!(
            noise_text(&f).contains(", over runs [-"),
            "{}",
            noise_text(&f)
        );
        // A drop beyond the interval is no "within noise".
        let f = finding(Some(false), vec![(m(9, 2), m(27, 2))]);
        assert_eq!(noise_text(&f), "Δ -50 [-66, -27], over runs [-50, -50]");
        // A claim with no gap to check (a rate that stays at 0) holds when true.
        assert_eq!(verdict(&finding(Some(true), Vec::new())), "holds");
        assert_eq!(verdict(&finding(None, Vec::new())), "not measured yet");
    }

    #[test]
    fn shares_say_how_many_of_how_many() {
        assert_eq!(share((0, 0)), "—");
        assert_eq!(share((130, 2917)), "130 of 2917 (4.5 %)");
    }

    #[test]
    fn cells_say_what_is_missing_and_how_many_seeds_are_behind_them() {
        assert_eq!(cell(None, 2), "—");
        // 8 of 36: 22 %, Wilson [12, 38].
        assert_eq!(cell(Some(m(8, 2)), 2), "22 ± 0 [12–38]");
        assert_eq!(cell(Some(m(4, 1)), 2), "22 ± 0 [9–45] (1 seed)");
        // The same 8 of 36 from 2 of 3 planned seeds.
        assert_eq!(cell(Some(m(8, 2)), 3), "22 ± 0 [12–38] (2 seeds)");
    }
}
