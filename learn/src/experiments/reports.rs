//! The results page's model-report section: for every Table 1 method (and the `utd` part's
//! runs), the figures of its runs' first and latest reports (docs/model-report.md), after
//! offline pretraining and after the last online trial, averaged over seeds. This is what says
//! which part of a model falls short where a success rate diverges from the paper's.

use std::fmt::Write as _;
use std::path::Path;

use crate::experiments::plan::{
    finetune_name, main_dataset, pretrain_name, Method, Part, ReproduceJob, UTDS, UTD_METHODS,
};
use crate::runs::scaffold::RunDir;

/// The figures a row shows, read from a report's JSON (missing ones are `None`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Figures {
    /// Held-out episodes measured.
    pub held_out: Option<f64>,
    /// Share of held-out transitions whose reward is at the right level.
    pub reward_right: Option<f64>,
    /// Spearman's ρ of mean Q against the return obtained.
    pub q_rho: Option<f64>,
    /// mean Q − return obtained.
    pub q_bias: Option<f64>,
    /// The latent error over the latents' variance at the longest rollout.
    pub latent: Option<f64>,
    /// Spearman's ρ of the Q spread against the Q error.
    pub spread_rho: Option<f64>,
    /// The planner's expected score − the return obtained.
    pub plan_bias: Option<f64>,
    /// The part of it in the value plans end on: γ^H·Q at the horizon − the return obtained
    /// after it.
    pub end_bias: Option<f64>,
    /// Spearman's ρ of mean Q against the return obtained on the model's own evaluation
    /// episodes.
    pub own_q_rho: Option<f64>,
    /// mean Q − the return obtained on its own evaluation episodes.
    pub own_q_bias: Option<f64>,
    /// The share of its own evaluation transitions whose reward is at the right level.
    pub own_reward_right: Option<f64>,
    /// The latent error at the longest rollout on its own evaluation episodes.
    pub own_latent: Option<f64>,
    /// Mean R² of the planar object positions (`*_x_mm`, `*_y_mm`) read out of the latent.
    pub readout_r2: Option<f64>,
    /// Share of the far third of the evaluation starts that succeeded.
    pub far_success: Option<f64>,
    /// Distance the far third's episodes closed per step, mm.
    pub far_progress: Option<f64>,
}

impl Figures {
    /// The figures of a report's JSON.
    pub fn of(v: &serde_json::Value) -> Self {
        let f = |p: &str| v.pointer(p).and_then(serde_json::Value::as_f64);
        let last = v["dynamics"].as_array().and_then(|d| d.last());
        // The far third is the last band; a report with fewer than 3 bands has no third.
        let far = v
            .pointer("/starts/bands")
            .and_then(serde_json::Value::as_array)
            .filter(|b| b.len() == 3)
            .and_then(|b| b.last());
        let far_f = |k: &str| far.and_then(|b| b[k].as_f64());
        Figures {
            held_out: f("/held_out_episodes").filter(|&n| n > 0.0),
            reward_right: f("/reward/accuracy"),
            q_rho: f("/q/spearman"),
            q_bias: f("/q/bias"),
            latent: last.and_then(|c| c["relative"].as_f64()),
            spread_rho: f("/uncertainty/spearman"),
            plan_bias: f("/planning/calibration/bias"),
            end_bias: f("/planning/parts/terminal")
                .zip(f("/planning/parts/tail_obtained"))
                .map(|(e, t)| e - t),
            own_q_rho: f("/on_policy/q/spearman"),
            own_q_bias: f("/on_policy/q/bias"),
            own_reward_right: f("/on_policy/reward/accuracy"),
            own_latent: v
                .pointer("/on_policy/dynamics")
                .and_then(serde_json::Value::as_array)
                .and_then(|d| d.last())
                .and_then(|c| c["relative"].as_f64()),
            readout_r2: planar_readout_r2(v),
            far_success: far_f("successes")
                .zip(far_f("episodes").filter(|&n| n > 0.0))
                .map(|(s, n)| s / n),
            far_progress: far_f("mean_progress_mm"),
        }
    }

    /// The mean of each figure over `all` (over those that have it).
    pub fn mean(all: &[Figures]) -> Figures {
        let m = |g: fn(&Figures) -> Option<f64>| {
            let v: Vec<f64> = all.iter().filter_map(g).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        Figures {
            held_out: m(|f| f.held_out),
            reward_right: m(|f| f.reward_right),
            q_rho: m(|f| f.q_rho),
            q_bias: m(|f| f.q_bias),
            latent: m(|f| f.latent),
            spread_rho: m(|f| f.spread_rho),
            plan_bias: m(|f| f.plan_bias),
            end_bias: m(|f| f.end_bias),
            own_q_rho: m(|f| f.own_q_rho),
            own_q_bias: m(|f| f.own_q_bias),
            own_reward_right: m(|f| f.own_reward_right),
            own_latent: m(|f| f.own_latent),
            readout_r2: m(|f| f.readout_r2),
            far_success: m(|f| f.far_success),
            far_progress: m(|f| f.far_progress),
        }
    }
}

/// The mean R² of a report's read-out over the planar positions (`*_x_mm`, `*_y_mm`) that have
/// one.
fn planar_readout_r2(report: &serde_json::Value) -> Option<f64> {
    let planar: Vec<f64> = report
        .pointer("/readout/variables")
        .and_then(serde_json::Value::as_array)
        .into_iter()
        .flatten()
        .filter(|x| {
            x["name"]
                .as_str()
                .is_some_and(|n| n.ends_with("_x_mm") || n.ends_with("_y_mm"))
        })
        .filter_map(|x| x["r2_latent"].as_f64())
        .collect();
    (!planar.is_empty()).then(|| planar.iter().sum::<f64>() / planar.len() as f64)
}

/// The run in `dir`'s first report (`latest` false) or its latest, if it wrote any. A
/// finetuning run writes its first at its evaluation before any trial, so that one is the
/// pretrained model's.
pub fn report_of(dir: &Path, latest: bool) -> Option<serde_json::Value> {
    let reports = RunDir::new(dir).root.join("reports");
    let steps = std::fs::read_dir(&reports)
        .ok()?
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u64>().ok());
    let step = if latest { steps.max()? } else { steps.min()? };
    let text = std::fs::read(reports.join(step.to_string()).join("report.json")).ok()?;
    serde_json::from_slice(&text).ok()
}

fn num(x: Option<f64>, pct: bool) -> String {
    match x {
        None => "—".into(),
        Some(v) if pct => format!("{:.0} %", 100.0 * v),
        Some(v) => format!("{v:+.2}"),
    }
}

/// Appends the section to `md`.
pub fn section(md: &mut String, job: &ReproduceJob) {
    let _ = writeln!(
        md,
        "## Model reports\n\n\
         What each Table 1 finetuning run's model{utd} gets right on the offline episodes it \
         held out (and, for the plans, on its evaluation episodes): its report before the first trial \
         (the pretrained model) and after the last (`fowm learn diagnose RUN@STEP`; \
         docs/model-report.md), mean over the seeds that have one. \"reward right\" is the \
         share of held-out transitions whose predicted reward is nearest its true level; ρ is \
         Spearman's rank correlation (Q against the return obtained; the Q ensemble's spread \
         against the Q error, which λ·std(Q) relies on); \"latent\" is the rollout error at the \
         planning horizon over the latents' variance (1: no better than their mean); \"plan \
         bias\" is the planner's expected return less the return its evaluation episodes \
         obtained, and \"of it, end value\" the part of that in the value its plans end on \
         (γ^H·Q at the horizon less the return obtained after it); the \"own\" columns are the \
         reward head, the latent error and Q's rank correlation again on those evaluation \
         episodes, the states and actions its planner chose, with Q's bias there; \"object \
         R²\" is how well the objects' planar positions are read out of the latent (a ridge \
         regression on held-out episodes, 1: exactly). \"far third\" is the evaluation \
         episodes whose start was farthest from the goal (a third of them): their success and \
         the distance they closed per step. A high \"own: Q bias\" with a low \"own: Q ρ\" is a \
         Q the planner cannot follow; the bias alone also falls when the episodes obtain \
         more.\n",
        utd = if job.parts.contains(&Part::Utd) {
            " (and each utd run's, after its trials)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        md,
        "| task | method | after | held out | reward right | Q ρ | Q bias | latent | spread~error ρ | plan bias | of it, end value | own: reward right | own: latent | own: Q ρ | own: Q bias | object R² | far third: success | far third: mm/step |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for task in &job.tasks {
        let main = main_dataset(task);
        // The utd part's runs share their pretrained models with their method's Table 1 run:
        // after pretraining they are that row again, so only their last report is shown.
        let mut rows = Vec::new();
        for m in [Method::Ours, Method::Tdmpc, Method::OursEnv] {
            rows.push((m, None));
            if job.parts.contains(&Part::Utd) && UTD_METHODS.contains(&m) {
                rows.extend(UTDS.iter().filter(|&&u| u != 1.0).map(|&u| (m, Some(u))));
            }
        }
        for (m, utd) in rows {
            for (after, latest) in [("pretraining", false), ("the last trial", true)] {
                if utd.is_some() && !latest {
                    continue;
                }
                let all: Vec<Figures> = job
                    .profile
                    .seeds
                    .iter()
                    .filter_map(|&s| {
                        let name =
                            finetune_name(&pretrain_name(task, &main, m, s), "base", None, utd);
                        report_of(&job.runs.join(name), latest).map(|v| Figures::of(&v))
                    })
                    .collect();
                if all.is_empty() {
                    continue;
                }
                let f = Figures::mean(&all);
                let _ = writeln!(
                    md,
                    "| {task} | {} | {after} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    match utd {
                        Some(u) => format!("{}, utd {u}", m.label()),
                        None => m.label().to_string(),
                    },
                    f.held_out.map_or("—".into(), |n| format!("{n:.0}")),
                    num(f.reward_right, true),
                    num(f.q_rho, false),
                    num(f.q_bias, false),
                    f.latent.map_or("—".into(), |x| format!("{x:.2}")),
                    num(f.spread_rho, false),
                    num(f.plan_bias, false),
                    num(f.end_bias, false),
                    num(f.own_reward_right, true),
                    f.own_latent.map_or("—".into(), |x| format!("{x:.2}")),
                    num(f.own_q_rho, false),
                    num(f.own_q_bias, false),
                    f.readout_r2.map_or("—".into(), |x| format!("{x:.2}")),
                    num(f.far_success, true),
                    f.far_progress.map_or("—".into(), |x| format!("{x:.1}")),
                );
            }
        }
    }
    let _ = writeln!(md);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_read_from_a_report_and_averaged_over_seeds() {
        let a = serde_json::json!({
            "held_out_episodes": 5, "reward": {"accuracy": 0.9}, "q": {"spearman": 0.5, "bias": 0.2},
            "dynamics": [{"relative": 0.1}, {"relative": 0.4}],
            "uncertainty": {"spearman": null},
            "planning": {"calibration": {"bias": 1.0}, "parts": {"terminal": 3.0, "tail_obtained": 2.5}},
            "on_policy": {"q": {"spearman": -0.1, "bias": 2.5}, "reward": {"accuracy": 0.5},
                "dynamics": [{"relative": 0.3}, {"relative": 0.9}]},
            "readout": {"variables": [
                {"name": "object_x_mm", "r2_latent": 0.8}, {"name": "object_y_mm", "r2_latent": 0.6},
                {"name": "object_z_mm", "r2_latent": -0.5}, {"name": "sink_x_mm", "r2_latent": null}
            ]},
            "starts": {"bands": [
                {"successes": 4, "episodes": 4, "mean_progress_mm": 20.0},
                {"successes": 4, "episodes": 4, "mean_progress_mm": 18.0},
                {"successes": 1, "episodes": 4, "mean_progress_mm": 9.5}
            ]}
        });
        let b = serde_json::json!({
            "held_out_episodes": 0, "reward": null, "q": {"spearman": 0.1, "bias": -0.2},
            "dynamics": [], "uncertainty": {"spearman": 0.3}, "planning": null
        });
        let (fa, fb) = (Figures::of(&a), Figures::of(&b));
        assert_eq!(fa.latent, Some(0.4), "the longest rollout");
        assert_eq!(
            (fa.end_bias, fa.own_q_rho, fa.own_q_bias),
            (Some(0.5), Some(-0.1), Some(2.5))
        );
        assert_eq!((fa.own_reward_right, fa.own_latent), (Some(0.5), Some(0.9)));
        // Planar positions only, and a constant one (no R²) left out.
        assert!((fa.readout_r2.unwrap() - 0.7).abs() < 1e-12);
        assert_eq!(
            (fb.end_bias, fb.own_q_rho, fb.own_q_bias, fb.readout_r2),
            (None, None, None, None)
        );
        assert_eq!((fa.far_success, fa.far_progress), (Some(0.25), Some(9.5)));
        // A report from before the starts figure has no far third.
        assert_eq!((fb.far_success, fb.far_progress), (None, None));
        assert_eq!(
            (fa.spread_rho, fb.held_out, fb.reward_right),
            (None, None, None)
        );
        let m = Figures::mean(&[fa, fb]);
        assert!((m.q_rho.unwrap() - 0.3).abs() < 1e-12);
        assert!(m.q_bias.unwrap().abs() < 1e-12);
        // A figure only one seed has is that seed's.
        assert_eq!(
            (m.reward_right, m.spread_rho, m.plan_bias),
            (Some(0.9), Some(0.3), Some(1.0))
        );
        assert_eq!(num(None, false), "—");
        assert_eq!(num(Some(0.456), true), "46 %");
    }

    #[test]
    fn the_first_and_latest_reports_of_a_run_are_read() {
        let d = tempfile::tempdir().unwrap();
        assert!(report_of(d.path(), true).is_none());
        for (step, acc) in [(10, 0.1), (200, 0.7), (30, 0.3)] {
            let dir = d.path().join("reports").join(step.to_string());
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(
                dir.join("report.json"),
                serde_json::json!({"reward": {"accuracy": acc}}).to_string(),
            )
            .unwrap();
        }
        // By step as a number (200 after 30), not as text.
        let acc = |latest| Figures::of(&report_of(d.path(), latest).unwrap()).reward_right;
        assert_eq!((acc(false), acc(true)), (Some(0.1), Some(0.7)));
    }
}
