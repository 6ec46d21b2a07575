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
    consistency, encode_all, predictions, replay_planner, ConsistencyAt, Inspected, PlanParts,
};
use crate::diagnosis::readout::{readout, EnvTargets, ReadoutFigure};
use crate::diagnosis::starts::StartsFigure;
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
    /// Whether a success that ended its episode is valued as absorbing, as the model learnt it
    /// (the returns obtained then count its reward on past the episode's end).
    pub absorbing_success: bool,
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

impl ReportSettings {
    /// How the returns obtained are counted.
    pub fn returns(&self) -> crate::diagnosis::probe::Returns {
        crate::diagnosis::probe::Returns {
            gamma: self.discount,
            absorbing: self.absorbing_success,
        }
    }
}

/// The episodes a run held out, as a report measures them.
#[derive(Debug, Clone, Copy)]
pub struct HeldOut<'a> {
    /// The episodes, laid out and normalised as the model was trained.
    pub episodes: &'a ReplayBuffer,
    /// The detectors' environment state of their observations, for the read-out (`None`: the
    /// episodes recorded none).
    pub env: Option<&'a EnvTargets>,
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
    /// G taken apart, mean over the plans, beside the same parts of what was obtained: whether
    /// the optimism is in the rewards the rollout predicts or in the value it ends on.
    pub parts: PlanParts,
}

/// The model on its own evaluation episodes: the states and actions its planner chose, which
/// the held-out figures (the offline data's actions) do not show.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OnPolicyFigure {
    /// Evaluation episodes measured.
    pub episodes: usize,
    /// Their transitions.
    pub transitions: usize,
    /// The reward head on h(o_t) of those episodes.
    pub reward: RewardFigure,
    /// mean_k Q_k(h(o_t), a_t) against the return obtained.
    pub q: Calibration,
    /// The latent rollout along the actions taken, and the rewards it predicts on the way.
    pub dynamics: Vec<ConsistencyAt>,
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
    /// The reward, value and rollout figures on the evaluation episodes (`None` without them).
    pub on_policy: Option<OnPolicyFigure>,
    /// The objects' positions read out of the latent of the held-out episodes (`None` without
    /// an environment state).
    pub readout: Option<ReadoutFigure>,
    /// The evaluation episodes by start distance (`None` until [`ModelReport::with_starts`]).
    pub starts: Option<StartsFigure>,
    /// What could not be measured, and why.
    pub notes: Vec<String>,
}

impl ModelReport {
    /// Measures `model` (checkpoint `checkpoint` of `task`) on the held-out episodes `held` and
    /// the evaluation episodes `evals`, both laid out and normalised as the model was trained;
    /// the read-out too, when `held` carries its environment state.
    pub fn measure(
        model: &dyn Inspected,
        checkpoint: &str,
        task: &str,
        held: Option<HeldOut<'_>>,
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
            on_policy: None,
            readout: None,
            starts: None,
            notes: Vec::new(),
        };
        match held.filter(|h| h.episodes.transitions() > 0) {
            Some(HeldOut { episodes: b, env }) => {
                r.held_out_episodes = b.episodes.len();
                r.held_out_transitions = b.transitions();
                let z = encode_all(model, b, device);
                let p = predictions(model, b, &z, s.returns(), s.learns_v);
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
                if let Some(env) = env {
                    r.readout = readout_of(b, &z, env, device);
                    if r.readout.is_none() {
                        r.notes.push(
                            "no read-out of the objects: fewer than two held-out episodes with \
                             the objects seen"
                                .into(),
                        );
                    }
                }
            }
            None => r.notes.push(
                "no held-out episodes: the reward, value, dynamics and uncertainty figures need \
                 episodes the model never trained on (train.holdout > 0, and a run recorded \
                 with its split)"
                    .into(),
            ),
        }
        let evals = evals.filter(|b| b.transitions() > 0);
        let ez = evals.map(|b| encode_all(model, b, device));
        if let (Some(b), Some(z)) = (evals, &ez) {
            let p = predictions(model, b, z, s.returns(), false);
            r.on_policy = Some(OnPolicyFigure {
                episodes: b.episodes.len(),
                transitions: b.transitions(),
                reward: reward_figure(&s.levels, &p.reward, &p.true_reward),
                q: calibration(&p.q_mean(), &p.obtained, CALIBRATION_BINS),
                dynamics: consistency(model, b, z, s.rollout_steps),
            });
        }
        match (s.planner, evals.zip(ez.as_ref())) {
            (Some(cfg), Some((b, z))) => {
                let rp = replay_planner(model, b, z, cfg, s.returns(), s.plan_stride, s.seed);
                r.planning = Some(PlanningFigure {
                    episodes: rp.episodes,
                    lambda: cfg.lambda,
                    calibration: calibration(&rp.expected, &rp.obtained, CALIBRATION_BINS),
                    parts: mean_parts(&rp.parts),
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

    /// This report with the evaluation episodes' starts figure (kept out only when no episode
    /// has a distance, with a note saying so).
    pub fn with_starts(mut self, starts: StartsFigure) -> Self {
        if starts.bands.is_empty() {
            if starts.unmeasured > 0 {
                self.notes.push(format!(
                    "no start distances: none of the {} evaluation episodes recorded an \
                     environment state with the task's objects seen",
                    starts.unmeasured
                ));
            }
        } else {
            self.starts = Some(starts);
        }
        self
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
                "plans expect {:+.2} over what they got ({:+.2} of it in the rewards, {:+.2} in \
                 the end value)",
                p.calibration.bias,
                p.parts.rewards - p.parts.rewards_obtained,
                p.parts.terminal - p.parts.tail_obtained,
            ));
        }
        if let Some(o) = &self.on_policy {
            parts.push(format!(
                "on its own episodes reward {:.0} % right, Q bias {:+.2}",
                100.0 * o.reward.accuracy,
                o.q.bias
            ));
        }
        if let Some(f) = &self.readout {
            let r2: Vec<String> = f
                .variables
                .iter()
                .map(|v| format!("{} {:.2}", v.name, v.r2_latent))
                .collect();
            parts.push(format!("read-out R² {}", r2.join(" ")));
        }
        if let Some(f) = &self.starts {
            let thirds: Vec<String> = f
                .bands
                .iter()
                .map(|b| format!("{}/{}", b.successes, b.episodes))
                .collect();
            parts.push(format!("successes near to far {}", thirds.join(" ")));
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
                   better than their mean). The reward columns are R(ẑ, a) at the k-th step of \
                   the same rollout against the reward recorded there.\n\n";
            md += &dynamics_table(&self.dynamics);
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
            let q = &p.parts;
            md += &format!(
                "Taken apart (means over the plans): the rewards predicted along the chosen \
                 sequence against those the episode got over the same steps, and the value the \
                 plan ends on against the rest of the return. The rest of G is the λ·std(Q) \
                 penalties and the pair minimum.\n\n| part | expected | obtained |\n|---|---|---|\n\
                 | rewards over the horizon | {:.3} | {:.3} |\n| end value γ^H·Q | {:.3} | {:.3} \
                 |\n| penalties | {:.3} | |\n\n",
                q.rewards, q.rewards_obtained, q.terminal, q.tail_obtained, q.rest
            );
        }
        if let Some(o) = &self.on_policy {
            md += &format!(
                "## On its own episodes\n\nThe same figures on the {} evaluation episodes ({} \
                 transitions), whose states and actions the planner chose: a model right on the \
                 offline data's actions and wrong here is one the planner exploits.\n\nReward \
                 head at the right level: {:.1} %; mean abs. error {:.4}.\n\n",
                o.episodes,
                o.transitions,
                100.0 * o.reward.accuracy,
                o.reward.mean_abs_error
            );
            md += &cal("mean Q", &o.q);
            md += &dynamics_table(&o.dynamics);
        }
        if let Some(f) = &self.readout {
            md += &format!(
                "## What the latent knows of the objects\n\nThe environment state read out of \
                 h(o) by ridge regression, fitted on {} held-out episodes and scored on {} others \
                 ({} observations with every object seen); the proprioceptive state alone is the \
                 baseline.\n\n| variable | R² from the latent | RMSE | R² from the state alone \
                 | std |\n|---|---|---|---|---|\n",
                f.fit_episodes, f.score_episodes, f.observations
            );
            for v in &f.variables {
                md += &format!(
                    "| {} | {:.3} | {:.2} | {} | {:.2} |\n",
                    v.name,
                    v.r2_latent,
                    v.rmse_latent,
                    v.r2_state.map_or("n/a".into(), |r| format!("{r:.3}")),
                    v.std
                );
            }
            md += "\n";
        }
        if let Some(f) = &self.starts {
            md += &format!(
                "## Evaluation starts\n\nThe evaluation episodes in thirds by the distance the arm \
                 had to cover from the start (reach: the held object to the target; pick: the \
                 gripper to the object; kitchen: the gripper to the pot and the pot to the sink), \
                 from the detectors' environment state. Progress is the distance closed per \
                 step. Failures only in the far third, with less progress than before, mean a \
                 model too slow for the limit of {} steps rather than one that is lost.\n\n\
                 | start distance (mm) | episodes | successes | mean steps | progress (mm/step) \
                 |\n|---|---|---|---|---|\n",
                f.step_limit
            );
            for b in &f.bands {
                md += &format!(
                    "| {:.0}–{:.0} | {} | {} | {:.1} | {:.1} |\n",
                    b.nearest_mm,
                    b.farthest_mm,
                    b.episodes,
                    b.successes,
                    b.mean_steps,
                    b.mean_progress_mm
                );
            }
            if f.unmeasured > 0 {
                md += &format!(
                    "\n{} more had no distance (an object not seen).\n",
                    f.unmeasured
                );
            }
            md += "\n";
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

/// The read-out of `env` from the latents `z` of the held-out episodes `held`. The baseline is
/// proprioception: a state that carries the environment state itself would read it out
/// trivially.
fn readout_of(
    held: &ReplayBuffer,
    z: &tch::Tensor,
    env: &EnvTargets,
    device: Device,
) -> Option<ReadoutFigure> {
    let proprio = held.state_dim.saturating_sub(held.env_dim) as i64;
    let state = (proprio > 0).then(|| {
        crate::data::replay::obs_states(held, &(0..held.observations()).collect::<Vec<_>>())
            .narrow(1, 0, proprio)
            .to_device(device)
    });
    let starts: Vec<usize> = held.episodes.iter().map(|e| e.obs_start).collect();
    readout(z, state.as_ref(), &starts, env)
}

/// The dynamics table of a rollout figure.
fn dynamics_table(rows: &[ConsistencyAt]) -> String {
    let mut md = "| steps | rollouts | MSE | relative | reward bias | reward MAE |\n\
                  |---|---|---|---|---|---|\n"
        .to_string();
    for c in rows {
        md += &format!(
            "| {} | {} | {:.5} | {:.3} | {:+.4} | {:.4} |\n",
            c.steps, c.n, c.mse, c.relative, c.reward_bias, c.reward_mae
        );
    }
    md + "\n"
}

/// The mean of each part over `parts` (zeros for none).
fn mean_parts(parts: &[PlanParts]) -> PlanParts {
    let n = parts.len().max(1) as f64;
    let sum = |f: fn(&PlanParts) -> f64| parts.iter().map(f).sum::<f64>() / n;
    PlanParts {
        rewards: sum(|p| p.rewards),
        terminal: sum(|p| p.terminal),
        rest: sum(|p| p.rest),
        rewards_obtained: sum(|p| p.rewards_obtained),
        tail_obtained: sum(|p| p.tail_obtained),
    }
}

/// A rank correlation as text.
fn rho(r: Option<f64>) -> String {
    r.map_or("n/a".into(), |r| format!("{r:+.2}"))
}

#[cfg(test)]
mod tests {
    //! Every figure on toy models whose answers are known by construction: one world (a point
    //! moving +1 per step, rewarded 1 from position 5 on, four episodes of 6 steps), and models
    //! that are right or wrong about it in chosen ways.

    use super::*;
    use crate::model::planner::LatentModel;
    use fowm_convert::buffer::EpisodeSpan;
    use tch::{Kind, Tensor};

    const GAMMA: f64 = 0.9;
    const STEPS: usize = 6;

    /// Four episodes of positions 0..=6, action +1, reward 1 when the next position is ≥ 5.
    fn world() -> ReplayBuffer {
        let mut b = ReplayBuffer::empty(Vec::new(), 0, 1, 1, 5.0);
        for e in 0..4 {
            b.episodes.push(EpisodeSpan {
                id: format!("toy-{e}"),
                obs_start: e * (STEPS + 1),
                step_start: e * STEPS,
                steps: STEPS,
            });
            b.states.extend((0..=STEPS).map(|t| t as f32));
            for t in 0..STEPS {
                b.actions.push(1.0);
                b.rewards.push(if t + 1 >= 5 { 1.0 } else { 0.0 });
                b.dones.push(t + 1 == STEPS);
                b.masks.push(1.0);
            }
        }
        b
    }

    /// The true return from position z: Σ_k γ^k r over the rest of a 6-step episode.
    fn true_return(z: f64) -> f64 {
        let t = z.round() as usize;
        (t..STEPS)
            .map(|k| GAMMA.powi((k - t) as i32) * if k + 1 >= 5 { 1.0 } else { 0.0 })
            .sum()
    }

    fn map(z: &Tensor, f: impl Fn(f64) -> f64) -> Tensor {
        let v: Vec<f64> = Vec::try_from(z.to_kind(Kind::Double).flatten(0, -1)).unwrap();
        let out: Vec<f32> = v.into_iter().map(|x| f(x) as f32).collect();
        Tensor::from_slice(&out).view([-1, 1])
    }

    /// A toy model: the latent is the position.
    struct Toy {
        /// Whether d(z, a) = z + a (true) or ignores the action (wrong by 1 per step).
        moves: bool,
        /// Whether R is the true reward (true) or always 0.
        rewards: bool,
        /// Q_k = G(z) + bias(z) + bias(z)·d_k with d = (−1, +1) when the spread follows the
        /// error, or + (6 − z)·0.05·d_k when it does not.
        spread_follows: bool,
        /// Constant rewards and Q, for the planning figure: R = 1 and Q_k = 2 everywhere.
        flat: bool,
    }

    fn bias(z: f64) -> f64 {
        0.1 * (z + 1.0)
    }

    impl LatentModel for Toy {
        fn next(&self, z: &Tensor, a: &Tensor) -> Tensor {
            if self.moves {
                z + a
            } else {
                z.shallow_clone()
            }
        }
        fn reward(&self, z: &Tensor, a: &Tensor) -> Tensor {
            if self.flat {
                return Tensor::ones([z.size()[0], 1], (Kind::Float, z.device()));
            }
            let next = z + a;
            map(&next, |p| if self.rewards && p >= 4.5 { 1.0 } else { 0.0 })
        }
        fn q_all(&self, z: &Tensor, _a: &Tensor) -> Tensor {
            if self.flat {
                return Tensor::full([2, z.size()[0], 1], 2.0, (Kind::Float, z.device()));
            }
            let members: Vec<Tensor> = [-1.0, 1.0]
                .iter()
                .map(|d| {
                    map(z, |p| {
                        let width = if self.spread_follows {
                            bias(p)
                        } else {
                            (6.0 - p) * 0.05
                        };
                        true_return(p) + bias(p) + width * d
                    })
                })
                .collect();
            Tensor::stack(&members, 0)
        }
        fn ensemble_size(&self) -> usize {
            2
        }
        fn pi(&self, z: &Tensor) -> Tensor {
            Tensor::ones([z.size()[0], 1], (Kind::Float, z.device()))
        }
    }

    impl Inspected for Toy {
        fn encode(&self, _images: &[Tensor], state: Option<&Tensor>) -> Tensor {
            state.expect("a state").shallow_clone()
        }
        fn v(&self, z: &Tensor) -> Tensor {
            map(z, |p| true_return(p) + 1.0)
        }
    }

    fn settings() -> ReportSettings {
        ReportSettings {
            levels: vec![0.0, 1.0],
            discount: GAMMA,
            absorbing_success: false,
            rollout_steps: 4,
            planner: None,
            plan_stride: 2,
            seed: 0,
            learns_v: true,
        }
    }

    fn measure(toy: &Toy, s: &ReportSettings) -> ModelReport {
        measure_with(toy, s, None)
    }

    /// [`measure`] with the held-out episodes' environment state `env`.
    fn measure_with(toy: &Toy, s: &ReportSettings, env: Option<&EnvTargets>) -> ModelReport {
        let b = world();
        let held = HeldOut { episodes: &b, env };
        ModelReport::measure(
            toy,
            "toy@0",
            "reach",
            Some(held),
            Some(&b),
            s,
            tch::Device::Cpu,
        )
    }

    /// The report of a flat world (R = 1 and Q = 2 everywhere, no spread) planned by a small
    /// planner, and that planner's settings.
    fn flat_plans() -> (PlannerConfig, ModelReport) {
        let flat = Toy {
            flat: true,
            ..RIGHT
        };
        let mut cfg = PlannerConfig::paper();
        cfg.samples = 32;
        cfg.elites = 4;
        cfg.iterations = 2;
        let s = ReportSettings {
            planner: Some(cfg),
            ..settings()
        };
        (cfg, measure(&flat, &s))
    }

    const RIGHT: Toy = Toy {
        moves: true,
        rewards: true,
        spread_follows: true,
        flat: false,
    };

    #[test]
    fn a_right_reward_head_fills_the_diagonal_a_wrong_one_misses_every_reward() {
        let r = measure(&RIGHT, &settings());
        let f = r.reward.unwrap();
        // Per episode, steps 0–3 are rewarded 0 and steps 4–5 are rewarded 1.
        assert_eq!(f.confusion, vec![vec![16, 0], vec![0, 8]]);
        assert_eq!((f.accuracy, f.mean_abs_error), (1.0, 0.0));
        let wrong = Toy {
            rewards: false,
            ..RIGHT
        };
        let f = measure(&wrong, &settings()).reward.unwrap();
        assert_eq!(f.confusion, vec![vec![16, 0], vec![8, 0]]);
        assert_eq!(f.per_level[1].mean_abs_error, 1.0);
    }

    #[test]
    fn values_are_calibrated_against_the_return_obtained() {
        let r = measure(&RIGHT, &settings());
        // mean Q = G + bias(z): optimistic by the mean of 0.1·(t + 1) over t = 0..5, 0.35.
        let q = r.q.unwrap();
        assert_eq!(q.n, 24);
        assert!((q.bias - 0.35).abs() < 1e-5, "{}", q.bias);
        // V = G + 1 exactly: bias 1, RMSE 1, and it orders the returns as they are.
        let v = r.v.unwrap();
        assert!((v.bias - 1.0).abs() < 1e-5 && (v.rmse - 1.0).abs() < 1e-5);
        assert!(v.spearman.unwrap() > 0.999);
        assert_eq!(v.bins.iter().map(|b| b.n).sum::<usize>(), 24);
    }

    #[test]
    fn a_right_dynamics_model_rolls_out_exactly_a_wrong_one_drifts_a_step_a_step() {
        let r = measure(&RIGHT, &settings());
        assert_eq!(r.dynamics.len(), 4);
        assert!(r.dynamics.iter().all(|c| c.mse < 1e-10));
        // Rollouts need k steps left: 24, 20, 16, 12 of them.
        assert_eq!(
            r.dynamics.iter().map(|c| c.n).collect::<Vec<_>>(),
            [24, 20, 16, 12]
        );
        let frozen = Toy {
            moves: false,
            ..RIGHT
        };
        let r = measure(&frozen, &settings());
        for c in &r.dynamics {
            // Off by k after k steps: squared error k².
            assert!((c.mse - (c.steps * c.steps) as f64).abs() < 1e-4, "{c:?}");
        }
        // Positions 0..6 repeated: variance 4, so the relative error is k²/4.
        assert!((r.dynamics[1].relative - 1.0).abs() < 1e-4);
    }

    #[test]
    fn a_spread_that_follows_the_error_ranks_with_it_and_one_that_does_not_against_it() {
        let u = measure(&RIGHT, &settings()).uncertainty.unwrap();
        assert!(u.spearman.unwrap() > 0.999, "{u:?}");
        let against = Toy {
            spread_follows: false,
            ..RIGHT
        };
        let u = measure(&against, &settings()).uncertainty.unwrap();
        assert!(u.spearman.unwrap() < -0.999, "{u:?}");
    }

    #[test]
    fn an_absorbing_success_counts_its_reward_on_past_the_episode_end() {
        use crate::diagnosis::probe::{returns_to_go, Returns};
        let mut b = world();
        // Episode 1 ends at a success: its last transition is terminal.
        b.masks[2 * STEPS - 1] = 0.0;
        let rule = |absorbing| Returns {
            gamma: GAMMA,
            absorbing,
        };
        let plain = returns_to_go(&b, rule(false));
        let absorbing = returns_to_go(&b, rule(true));
        let tail = 1.0 / (1.0 - GAMMA);
        for t in 0..STEPS {
            // By hand: rewards 1 at t = 4 and 5, then (absorbing) 1 at every step after.
            let by_hand: f64 = (t..STEPS)
                .map(|k| GAMMA.powi((k - t) as i32) * b.rewards[STEPS + k] as f64)
                .sum();
            assert!((plain[STEPS + t] - by_hand).abs() < 1e-9, "{t}");
            let on = by_hand + GAMMA.powi((STEPS - t) as i32) * tail;
            assert!((absorbing[STEPS + t] - on).abs() < 1e-9, "{t}");
            // Episodes that ran out their time are counted as before.
            assert_eq!(absorbing[t], plain[t]);
        }
    }

    #[test]
    fn the_planner_expects_what_its_scores_say() {
        // R = 1 and Q = 2 everywhere, no spread: every sequence scores Σ_{t<H} γ^t + γ^H·2.
        let (cfg, r) = flat_plans();
        let p = r.planning.unwrap();
        let h = cfg.horizon as i32;
        let g: f64 = (0..h).map(|t| GAMMA.powi(t)).sum::<f64>() + GAMMA.powi(h) * 2.0;
        // Steps 0, 2, 4 of each of 4 episodes.
        assert_eq!((p.episodes, p.calibration.n), (4, 12));
        let obtained: f64 = [0.0, 2.0, 4.0].iter().map(|&t| true_return(t)).sum::<f64>() / 3.0;
        assert!((p.calibration.bias - (g - obtained)).abs() < 1e-4, "{p:?}");
        // Without a planner there is no planning figure, and the report says why.
        let r = measure(&RIGHT, &settings());
        assert!(r.planning.is_none() && r.notes.iter().any(|n| n.contains("policy")));
    }

    #[test]
    fn the_rollout_is_checked_for_the_rewards_it_predicts_on_the_way() {
        let r = measure(&RIGHT, &settings());
        assert!(r
            .dynamics
            .iter()
            .all(|c| c.reward_bias.abs() < 1e-9 && c.reward_mae < 1e-9));
        let frozen = Toy {
            moves: false,
            ..RIGHT
        };
        let d = measure(&frozen, &settings()).dynamics;
        // Step 1 is the reward head on h(o_t) itself: right.
        assert!(d[0].reward_mae < 1e-9, "{:?}", d[0]);
        // Step 2 from t = 0..4 (stuck at t, so R = [t ≥ 4] where r = [t ≥ 3]): the rollout
        // misses the reward from t = 3, one of 5 per episode.
        assert!((d[1].reward_bias + 0.2).abs() < 1e-6, "{:?}", d[1]);
        assert!((d[1].reward_mae - 0.2).abs() < 1e-6, "{:?}", d[1]);
        assert!(d[2].reward_bias < d[1].reward_bias, "{d:?}");
    }

    #[test]
    fn the_model_is_measured_on_its_own_episodes_too() {
        let r = measure(&RIGHT, &settings());
        let o = r.on_policy.as_ref().unwrap();
        assert_eq!((o.episodes, o.transitions), (4, 24));
        assert_eq!(o.reward.accuracy, 1.0);
        assert!((o.q.bias - 0.35).abs() < 1e-5, "{}", o.q.bias);
        assert_eq!(o.dynamics.len(), 4);
        assert!(r
            .summary()
            .contains("on its own episodes reward 100 % right, Q bias +0.35"));
        assert!(r.markdown(&[]).contains("## On its own episodes"));
        // Without evaluation episodes there is nothing to measure there.
        let b = world();
        let r = ModelReport::measure(
            &RIGHT,
            "toy@0",
            "reach",
            Some(HeldOut {
                episodes: &b,
                env: None,
            }),
            None,
            &settings(),
            tch::Device::Cpu,
        );
        assert!(r.on_policy.is_none());
    }

    #[test]
    fn a_plan_is_taken_apart_into_its_rewards_and_its_end_value() {
        let (cfg, r) = flat_plans();
        let p = r.planning.unwrap();
        let h = cfg.horizon as i32;
        let rewards: f64 = (0..h).map(|t| GAMMA.powi(t)).sum();
        let q = &p.parts;
        assert!((q.rewards - rewards).abs() < 1e-5, "{q:?}");
        assert!((q.terminal - GAMMA.powi(h) * 2.0).abs() < 1e-5, "{q:?}");
        assert!(q.rest.abs() < 1e-5, "{q:?}");
        // What was got over the next 5 steps from t = 0, 2, 4 (rewards at t = 4 and 5), and the
        // rest of the return after them.
        let g = |k: i32| GAMMA.powi(k);
        let short = (g(4) + (g(2) + g(3)) + (g(0) + g(1))) / 3.0;
        assert!((q.rewards_obtained - short).abs() < 1e-9, "{q:?}");
        let obtained: f64 = [0.0, 2.0, 4.0].iter().map(|&t| true_return(t)).sum::<f64>() / 3.0;
        assert!((q.rewards_obtained + q.tail_obtained - obtained).abs() < 1e-9);
        assert!((q.tail_obtained - g(5) / 3.0).abs() < 1e-9, "{q:?}");
    }

    #[test]
    fn the_objects_are_read_out_of_the_latent_of_the_held_out_episodes() {
        let b = world();
        // The object at 10 mm per position, seen throughout: the toy's latent is the position.
        let env = EnvTargets {
            names: vec!["object_x_mm".into(), "object_seen".into()],
            values: b
                .states
                .iter()
                .flat_map(|&p| [10.0 * p + 3.0, 1.0])
                .collect(),
        };
        let r = measure_with(&RIGHT, &settings(), Some(&env));
        let f = r.readout.as_ref().unwrap();
        assert_eq!(
            (f.fit_episodes, f.score_episodes, f.observations),
            (2, 2, 28)
        );
        assert!(f.variables[0].r2_latent > 0.999, "{f:?}");
        assert!(
            r.summary().contains("read-out R² object_x_mm 1.00"),
            "{}",
            r.summary()
        );
        assert!(r
            .markdown(&[])
            .contains("## What the latent knows of the objects"));
        // Never seen: no figure, and a note.
        let unseen = EnvTargets {
            values: b.states.iter().flat_map(|&p| [p, 0.0]).collect(),
            ..env
        };
        let r = measure_with(&RIGHT, &settings(), Some(&unseen));
        assert!(r.readout.is_none() && r.notes.iter().any(|n| n.contains("read-out")));
    }

    #[test]
    fn without_held_out_episodes_the_report_says_so() {
        let r = ModelReport::measure(
            &RIGHT,
            "toy@0",
            "reach",
            None,
            None,
            &settings(),
            tch::Device::Cpu,
        );
        assert!(r.reward.is_none() && r.dynamics.is_empty());
        assert!(
            r.summary().contains("no held-out episodes"),
            "{}",
            r.summary()
        );
    }

    #[test]
    fn the_starts_figure_shows_in_the_summary_and_the_page_and_its_absence_is_said() {
        use crate::diagnosis::starts::{starts_figure, StartOutcome};
        let ep = |start_mm, success| {
            Some(StartOutcome {
                start_mm,
                end_mm: 20.0,
                success,
                steps: 10,
            })
        };
        let f = starts_figure(
            &[
                ep(100.0, true),
                ep(200.0, true),
                ep(300.0, false),
                ep(310.0, true),
                None,
            ],
            15,
        );
        let r = measure(&RIGHT, &settings()).with_starts(f);
        // Thirds of 4: the nearer takes the remainder (2, 1, 1).
        assert!(
            r.summary().ends_with("successes near to far 2/2 0/1 1/1"),
            "{}",
            r.summary()
        );
        let md = r.markdown(&[]);
        // (300 − 20) / 10 steps.
        assert!(md.contains("| 300–300 | 1 | 0 | 10.0 | 28.0 |"), "{md}");
        assert!(md.contains("1 more had no distance"), "{md}");
        // Episodes without any distance: no figure, and a note that says why.
        let r = measure(&RIGHT, &settings()).with_starts(starts_figure(&[None, None], 15));
        assert!(r.starts.is_none());
        assert!(r
            .notes
            .iter()
            .any(|n| n.contains("none of the 2 evaluation episodes")));
    }
}
