//! The runs pages: every run the catalog records; one run's loss curves and evaluation success
//! (the charts the learner draws into its run directory's `plots/`, so the page and the files
//! agree), its latest model report with its charts, its checkpoints and its lineage; and the
//! lineage of any episode or run as a graph.

use std::path::Path;

use maud::{html, Markup, PreEscaped};

use fowm_catalog::{Checkpoint, Lineage, Run};

use super::layout::{page, Writing};
use super::url_encode;

/// The list of runs.
pub fn list(runs: &[Run], write: Option<&Writing>) -> Markup {
    let body = html! {
        h1 { "Runs" }
        @if runs.is_empty() { p { "No runs yet: `fowm learn pretrain` records one." } }
        table #runs {
            thead { tr { th { "name" } th { "kind" } th { "task" } th { "offline data" } th { "parent" } th { "created" } } }
            tbody {
                @for r in runs {
                    tr data-name=(r.name) {
                        td { a href={ "/runs/" (url_encode(&r.name)) } { (r.name) } }
                        td { (r.kind.as_str()) }
                        td { @if let Some(t) = &r.task { (t) } }
                        td { @if let Some(s) = &r.offline_subset { a href={ "/subsets/" (url_encode(s)) } { (s) } } }
                        td { @if let Some(p) = &r.parent_run { a href={ "/runs/" (url_encode(p)) } { (p) } } }
                        td { (r.created_at) }
                    }
                }
            }
        }
    };
    page("Runs", write, body)
}

/// Charts larger than this are not inlined (a learner's chart is tens of kilobytes).
const CHART_LIMIT: u64 = 4 << 20;

/// The chart the learner drew at `rel` in the run directory (an SVG it writes beside each PNG),
/// inlined as `div.chart#ID`; none when the file is missing, too large or not SVG. Showing the
/// learner's own file keeps the web page and the run directory's plots the same chart.
fn learner_chart(run_dir: &Path, rel: &str, id: &str) -> Option<Markup> {
    let path = run_dir.join(rel);
    if std::fs::metadata(&path).ok()?.len() > CHART_LIMIT {
        return None;
    }
    let svg = std::fs::read_to_string(&path).ok()?;
    svg.trim_start()
        .starts_with("<svg")
        .then(|| html! { div.chart #(id) { (PreEscaped(svg)) } })
}

/// The run's loss curves (`plots/losses.svg`: each loss term against updates, or each trial's
/// loss against trials when finetuning), as the learner last drew them.
pub fn loss_chart(run_dir: &Path) -> Option<Markup> {
    learner_chart(run_dir, "plots/losses.svg", "loss-curve")
}

/// Evaluation success against updates (`plots/eval_success.svg`, offline runs) or against
/// online trials (`plots/success_vs_trials.svg`, finetuning).
pub fn eval_chart(run_dir: &Path) -> Option<Markup> {
    learner_chart(run_dir, "plots/success_vs_trials.svg", "eval-curve")
        .or_else(|| learner_chart(run_dir, "plots/eval_success.svg", "eval-curve"))
}

/// The newest model report in the run directory (`reports/STEP/report.md`): its step, its text
/// and its charts (values, dynamics, planning) as the learner drew them.
pub fn latest_report(run_dir: &Path) -> Option<(u64, String, Vec<Markup>)> {
    let dirs = std::fs::read_dir(run_dir.join("reports")).ok()?;
    let newest = dirs
        .filter_map(|d| d.ok())
        .filter_map(|d| Some((d.file_name().to_str()?.parse::<u64>().ok()?, d.path())))
        .max_by_key(|(s, _)| *s)?;
    let text = std::fs::read_to_string(newest.1.join("report.md")).ok()?;
    let charts = ["values", "dynamics", "planning"]
        .iter()
        .filter_map(|c| {
            learner_chart(
                run_dir,
                &format!("reports/{}/{c}.svg", newest.0),
                &format!("report-{c}"),
            )
        })
        .collect();
    Some((newest.0, text, charts))
}

/// One run.
pub fn detail(
    run: &Run,
    checkpoints: &[Checkpoint],
    lineage: &Lineage,
    run_dir: &Path,
    write: Option<&Writing>,
) -> Markup {
    let loss = loss_chart(run_dir);
    let eval = eval_chart(run_dir);
    let report = latest_report(run_dir);
    let body = html! {
        h1 { "Run " (run.name) }
        dl.meta {
            dt { "kind" } dd { (run.kind.as_str()) }
            dt { "task" } dd { @if let Some(t) = &run.task { (t) } }
            dt { "offline data" } dd { @if let Some(s) = &run.offline_subset { a href={ "/subsets/" (url_encode(s)) } { (s) } " " code { @if let Some(h) = &run.subset_hash { (h) } } } }
            dt { "parent" } dd { @if let Some(p) = &run.parent_run { a href={ "/runs/" (url_encode(p)) } { (p) } } }
            dt { "episodes" } dd { a href={ "/episodes?q=" (url_encode(&format!("run={}", run.name))) } { "its trials and evaluations" } }
            dt { "directory" } dd { code { (run_dir.display()) } }
        }
        @match &loss { Some(c) => (c), None => p.note { "No loss chart in the run directory yet (the learner draws it at each evaluation)." } }
        @match &eval { Some(c) => (c), None => p.note { "No evaluations recorded yet." } }
        h2 { "Lineage" }
        (graph(lineage))
        @if !checkpoints.is_empty() {
            h2 { "Checkpoints" }
            table #checkpoints {
                thead { tr { th { "id" } th { "step" } th { "hash" } th { "created" } } }
                tbody { @for c in checkpoints { tr { td { (c.id) } td.num { (c.step) } td { code { @if let Some(h) = &c.content_hash { (h.get(..19).unwrap_or(h)) "…" } } } td { (c.created_at) } } } }
            }
        }
        @if let Some((step, text, charts)) = &report {
            h2 { "Model report (after " (step) " updates)" }
            @for c in charts { (c) }
            pre #model-report { (text) }
        }
        @if let Some(cfg) = &run.config {
            details { summary { "configuration" } pre { (cfg) } }
        }
    };
    page(&format!("Run {}", run.name), write, body)
}

/// A lineage drawn as a chain of boxes: the episode, the checkpoint that acted, then each run
/// with its offline data, back to the first.
pub fn graph(l: &Lineage) -> Markup {
    let mut nodes: Vec<(String, String, Option<String>)> = Vec::new();
    if let Some(e) = &l.episode {
        let what = match (e.trial, e.eval) {
            (Some(t), _) => format!("trial {t}"),
            (None, true) => "evaluation".into(),
            _ => e.source.clone(),
        };
        let outcome = match e.success {
            Some(true) => "success",
            Some(false) => "failure",
            None => "unlabelled",
        };
        nodes.push((
            format!("episode {}", e.id),
            format!("{what}, {outcome}"),
            Some(format!("/episodes/{}", e.id)),
        ));
    }
    if let Some(c) = &l.checkpoint {
        nodes.push((
            format!("checkpoint {}", c.id),
            format!("step {}", c.step),
            None,
        ));
    }
    for r in &l.runs {
        let detail = format!(
            "{}{}; {} checkpoints, {} trials, {} evaluations",
            r.run.kind.as_str(),
            r.offline().map(|o| format!(" on {o}")).unwrap_or_default(),
            r.checkpoints,
            r.trials,
            r.evaluations
        );
        nodes.push((
            format!("run {}", r.run.name),
            detail,
            Some(format!("/runs/{}", url_encode(&r.run.name))),
        ));
    }
    let (w, bh, gap) = (620, 46, 26);
    let h = nodes.len() * (bh + gap);
    html! {
        svg #lineage-graph xmlns="http://www.w3.org/2000/svg" width=(w) height=(h) viewBox={ "0 0 " (w) " " (h) } role="img" aria-label="lineage" {
            defs { marker #arrow viewBox="0 0 10 10" refX="5" refY="9" markerWidth="8" markerHeight="8" orient="auto-start-reverse" { path d="M0,0 L10,0 L5,10 z" fill="#555" {} } }
            @for (i, (title, detail, link)) in nodes.iter().enumerate() {
                @let y = i * (bh + gap);
                g.node {
                    @match link {
                        Some(href) => a href=(href) { rect x="1" y=(y + 1) width=(w - 2) height=(bh) rx="6" fill="#eef4fb" stroke="#0072b2" {} }
                        None => rect x="1" y=(y + 1) width=(w - 2) height=(bh) rx="6" fill="#f6f6f6" stroke="#888" {},
                    }
                    text x="12" y=(y + 19) font-family="sans-serif" font-size="14" font-weight="bold" { (title) }
                    text x="12" y=(y + 37) font-family="sans-serif" font-size="12" fill="#333" { (detail) }
                }
                @if i + 1 < nodes.len() {
                    line x1=(w / 2) y1=(y + bh + 2) x2=(w / 2) y2=(y + bh + gap - 2) stroke="#555" stroke-width="1.5" marker-end="url(#arrow)" {}
                }
            }
        }
    }
}

/// The lineage page of an episode or run.
pub fn lineage_page(target: &str, l: &Lineage, write: Option<&Writing>) -> Markup {
    page(
        &format!("Lineage of {target}"),
        write,
        html! { h1 { "Lineage of " (target) } (graph(l)) },
    )
}
