//! The model report: whether a model is ready to drive the arm, measured part by part on
//! episodes it never trained on (docs/model-report.md). It holds the reward head's confusion at
//! the task's reward levels, the calibration of Q and V against the return obtained, the latent
//! consistency error against the steps predicted, the rank correlation of the Q ensemble's spread
//! with the Q error, and the planner's expected return against what its evaluation episodes got.

use serde::Serialize;
use tch::Device;

use fowm_convert::ReplayBuffer;

use crate::diagnosis::figures::{
    calibration, reward_figure, uncertainty, Calibration, RewardFigure, UncertaintyFigure,
};
use crate::diagnosis::probe::{
    consistency, encode_all, predictions, replay_planner, ConsistencyAt, Inspected,
};
use crate::model::planner::PlannerConfig;

/// Bins of a calibration plot.
pub const CALIBRATION_BINS: usize = 8;

/// What a report is measured with.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSettings {
    /// The task's reward levels, lowest first.
    pub levels: Vec<f32>,
    /// The discount γ of the returns.
    pub discount: f64,
    /// Steps the latent rollout is checked to (at least the training horizon).
    pub rollout_steps: usize,
    /// How the model plans (`None` for a model that acts with its policy).
    pub planner: Option<PlannerConfig>,
    /// Replan every this many steps of an evaluation episode.
    pub plan_stride: usize,
    /// Seeds the replayed plans (the evaluation's: episode i with seed + i).
    pub seed: u64,
    /// Whether the model learns V.
    pub learns_v: bool,
}

/// The planning figure: the planner's expectation against the evaluation's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanningFigure {
    /// Evaluation episodes replayed.
    pub episodes: usize,
    /// λ the plans were scored with.
    pub lambda: f64,
    /// Expected score G (predicted) against the discounted return obtained.
    pub calibration: Calibration,
}

/// A model report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelReport {
    /// The checkpoint reported on (`RUN@STEP`).
    pub checkpoint: String,
    /// The task.
    pub task: String,
    /// Held-out episodes measured.
    pub held_out_episodes: usize,
    /// Their transitions.
    pub held_out_transitions: usize,
    /// The reward head (`None` without held-out data).
    pub reward: Option<RewardFigure>,
    /// mean_k Q_k(z_t, a_t) against the return obtained from t.
    pub q: Option<Calibration>,
    /// V(z_t) against the return obtained from t (models that learn V).
    pub v: Option<Calibration>,
    /// The latent rollout's error against the steps predicted.
    pub dynamics: Vec<ConsistencyAt>,
    /// std_k Q_k against |mean_k Q_k − return obtained|.
    pub uncertainty: Option<UncertaintyFigure>,
    /// The planner on the evaluation episodes (`None` without them, or for a policy).
    pub planning: Option<PlanningFigure>,
    /// What could not be measured, and why.
    pub notes: Vec<String>,
}

impl ModelReport {
    /// Measures `model` (checkpoint `checkpoint` of `task`) on the held-out episodes `held` and
    /// the evaluation episodes `evals`, both laid out and normalised as the model was trained.
    pub fn measure(
        model: &dyn Inspected,
        checkpoint: &str,
        task: &str,
        held: Option<&ReplayBuffer>,
        evals: Option<&ReplayBuffer>,
        s: &ReportSettings,
        device: Device,
    ) -> ModelReport {
        let mut r = ModelReport {
            checkpoint: checkpoint.to_string(),
            task: task.to_string(),
            held_out_episodes: 0,
            held_out_transitions: 0,
            reward: None,
            q: None,
            v: None,
            dynamics: Vec::new(),
            uncertainty: None,
            planning: None,
            notes: Vec::new(),
        };
        match held.filter(|b| b.transitions() > 0) {
            Some(b) => {
                r.held_out_episodes = b.episodes.len();
                r.held_out_transitions = b.transitions();
                let z = encode_all(model, b, device);
                let p = predictions(model, b, &z, s.discount, s.learns_v);
                r.reward = Some(reward_figure(&s.levels, &p.reward, &p.true_reward));
                let q_mean = p.q_mean();
                r.q = Some(calibration(&q_mean, &p.obtained, CALIBRATION_BINS));
                r.v =
                    p.v.as_ref()
                        .map(|v| calibration(v, &p.obtained, CALIBRATION_BINS));
                let error: Vec<f64> = q_mean
                    .iter()
                    .zip(&p.obtained)
                    .map(|(q, g)| (q - g).abs())
                    .collect();
                r.uncertainty = Some(uncertainty(&p.q_spread(), &error));
                r.dynamics = consistency(model, b, &z, s.rollout_steps);
            }
            None => r.notes.push(
                "no held-out episodes: the reward, value, dynamics and uncertainty figures need \
                 episodes the model never trained on (train.holdout > 0, and a run recorded \
                 with its split)"
                    .into(),
            ),
        }
        match (s.planner, evals.filter(|b| b.transitions() > 0)) {
            (Some(cfg), Some(b)) => {
                let z = encode_all(model, b, device);
                let rp = replay_planner(model, b, &z, cfg, s.discount, s.plan_stride, s.seed);
                r.planning = Some(PlanningFigure {
                    episodes: rp.episodes,
                    lambda: cfg.lambda,
                    calibration: calibration(&rp.expected, &rp.obtained, CALIBRATION_BINS),
                });
            }
            (None, _) => r
                .notes
                .push("the model acts with its policy, so there are no plans to check".into()),
            (Some(_), None) => r.notes.push(format!(
                "no evaluation episodes of {checkpoint} in the catalog: the planning figure \
                 needs them (fowm learn eval)"
            )),
        }
        r
    }

    /// One line for `learn eval` and training logs.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        if let Some(f) = &self.reward {
            parts.push(format!(
                "reward {:.0} % at the right level (MAE {:.3})",
                100.0 * f.accuracy,
                f.mean_abs_error
            ));
        }
        if let Some(q) = &self.q {
            parts.push(format!("Q bias {:+.2} ρ {}", q.bias, rho(q.spearman)));
        }
        if let Some(last) = self.dynamics.last() {
            parts.push(format!(
                "latent error ×{:.2} of variance at {} steps",
                last.relative, last.steps
            ));
        }
        if let Some(u) = &self.uncertainty {
            parts.push(format!("spread~error ρ {}", rho(u.spearman)));
        }
        if let Some(p) = &self.planning {
            parts.push(format!(
                "plans expect {:+.2} over what they got",
                p.calibration.bias
            ));
        }
        if parts.is_empty() {
            return format!(
                "model report of {}: {}",
                self.checkpoint,
                self.notes.join("; ")
            );
        }
        format!(
            "model report of {} on {} held-out episodes: {}",
            self.checkpoint,
            self.held_out_episodes,
            parts.join(", ")
        )
    }

    /// The report as Markdown, with the plots `plots` (file names beside it) linked.
    pub fn markdown(&self, plots: &[(&str, &str)]) -> String {
        let mut md = format!(
            "# Model report: {} ({})\n\nMeasured on {} held-out episodes ({} transitions) the \
             model never trained on, and on its evaluation episodes. `{}`\n\n",
            self.checkpoint,
            self.task,
            self.held_out_episodes,
            self.held_out_transitions,
            self.summary()
        );
        if let Some(f) = &self.reward {
            md += "## Reward head\n\nRows: the true reward level; columns: the level nearest the \
                   predicted reward.\n\n| true \\ predicted |";
            for l in &f.levels {
                md += &format!(" {l} |");
            }
            md += " transitions | mean predicted | mean abs. error |\n|---|";
            md += &"---|".repeat(f.levels.len() + 3);
            md += "\n";
            for (i, row) in f.confusion.iter().enumerate() {
                let pl = &f.per_level[i];
                md += &format!("| {} |", f.levels[i]);
                for c in row {
                    md += &format!(" {c} |");
                }
                md += &format!(
                    " {} | {:.3} | {:.3} |\n",
                    pl.n, pl.mean_predicted, pl.mean_abs_error
                );
            }
            md += &format!(
                "\nAt the right level: {:.1} %; mean abs. error {:.4}.\n\n",
                100.0 * f.accuracy,
                f.mean_abs_error
            );
        }
        let cal = |name: &str, c: &Calibration| {
            let mut s = format!(
                "{name}: bias {:+.3} (positive is optimism), RMSE {:.3}, rank correlation {} \
                 over {} pairs.\n\n| predicted (bin mean) | obtained (bin mean) | pairs |\n|---|---|---|\n",
                c.bias,
                c.rmse,
                rho(c.spearman),
                c.n
            );
            for b in &c.bins {
                s += &format!("| {:.3} | {:.3} | {} |\n", b.predicted, b.obtained, b.n);
            }
            s + "\n"
        };
        if self.q.is_some() || self.v.is_some() {
            md += "## Values\n\nAgainst the discounted return obtained from the same step to the \
                   episode's end. V is an upper expectile (τ) of returns, so some optimism is by \
                   design; an episode cut by its time limit misses its tail.\n\n";
            if let Some(q) = &self.q {
                md += &cal("mean Q", q);
            }
            if let Some(v) = &self.v {
                md += &cal("V", v);
            }
        }
        if !self.dynamics.is_empty() {
            md += "## Dynamics\n\nLatent rollout d(ẑ, a) from h(o_t) along the recorded actions, \
                   against h(o_{t+k}). Relative is the error over the latents' variance (1: no \
                   better than their mean).\n\n| steps | rollouts | MSE | relative |\n|---|---|---|---|\n";
            for c in &self.dynamics {
                md += &format!(
                    "| {} | {} | {:.5} | {:.3} |\n",
                    c.steps, c.n, c.mse, c.relative
                );
            }
            md += "\n";
        }
        if let Some(u) = &self.uncertainty {
            md += &format!(
                "## Uncertainty\n\nThe planner subtracts λ·std(Q); that helps only where the \
                 spread is larger where Q is wrong. Rank correlation of std_k Q_k with |mean Q − \
                 return obtained|: {} over {} transitions.\n\n| spread quintile | mean spread | \
                 mean error | transitions |\n|---|---|---|---|\n",
                rho(u.spearman),
                u.n
            );
            for (i, (s, e, n)) in u.quintiles.iter().enumerate() {
                md += &format!("| {} | {s:.4} | {e:.4} | {n} |\n", i + 1);
            }
            md += "\n";
        }
        if let Some(p) = &self.planning {
            md += &format!(
                "## Planning\n\nThe planner replayed on {} evaluation episodes (λ {}), its \
                 expected score G of the chosen plan against the discounted return obtained \
                 from that step.\n\n",
                p.episodes, p.lambda
            );
            md += &cal("expected G", &p.calibration);
        }
        if !self.notes.is_empty() {
            md += "## Not measured\n\n";
            for n in &self.notes {
                md += &format!("- {n}\n");
            }
            md += "\n";
        }
        for (title, file) in plots {
            md += &format!("![{title}]({file})\n");
        }
        md
    }
}

/// A rank correlation as text.
fn rho(r: Option<f64>) -> String {
    r.map_or("n/a".into(), |r| format!("{r:+.2}"))
}
