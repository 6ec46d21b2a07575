//! Running a model over recorded episodes for its report: every observation encoded once, then
//! per transition the predicted reward, every Q member and V against the discounted return the
//! episode obtained from there; the latent rollout d(ẑ, a) k steps ahead against the encoding of
//! the observation actually reached; and the planner replayed on evaluation episodes, its
//! expected return against the one obtained. Everything runs without gradients, in chunks.

use serde::Serialize;
use tch::{Device, Kind, Tensor};

use fowm_convert::ReplayBuffer;

use crate::data::replay::{obs_images, obs_states};
use crate::model::planner::{LatentModel, Planner, PlannerConfig};
use crate::model::told::Told;

/// What the report needs of a world model beyond what the planner does (the learned [`Told`],
/// or a toy whose answers are known in tests).
pub trait Inspected: LatentModel {
    /// h(o): per camera [N, 3, S, S] floats in 0..255, the state [N, D] → [N, L].
    fn encode(&self, images: &[Tensor], state: Option<&Tensor>) -> Tensor;
    /// V(z): [N, 1].
    fn v(&self, z: &Tensor) -> Tensor;
}

impl Inspected for Told {
    fn encode(&self, images: &[Tensor], state: Option<&Tensor>) -> Tensor {
        Told::encode(self, images, state)
    }
    fn v(&self, z: &Tensor) -> Tensor {
        Told::v(self, z)
    }
}

/// Observations encoded per call.
const CHUNK: usize = 256;

/// Observations `obs` of `buf` as model inputs on `device`.
fn inputs(buf: &ReplayBuffer, obs: &[usize], device: Device) -> (Vec<Tensor>, Option<Tensor>) {
    let images = (0..buf.cameras.len())
        .map(|cam| obs_images(buf, cam, obs).to_device(device))
        .collect();
    let state = (buf.state_dim > 0).then(|| obs_states(buf, obs).to_device(device));
    (images, state)
}

/// Every observation of `buf` encoded: [observations, L].
pub fn encode_all(model: &dyn Inspected, buf: &ReplayBuffer, device: Device) -> Tensor {
    tch::no_grad(|| {
        let n = buf.observations();
        let parts: Vec<Tensor> = (0..n)
            .step_by(CHUNK)
            .map(|s| {
                let obs: Vec<usize> = (s..(s + CHUNK).min(n)).collect();
                let (images, state) = inputs(buf, &obs, device);
                model.encode(&images, state.as_ref())
            })
            .collect();
        Tensor::cat(&parts, 0)
    })
}

/// How the return obtained from a step is counted: discounted by `gamma`, and with `absorbing`
/// an episode that ended at a success (mask 0) goes on earning its last reward, as the learner
/// values it ([`crate::model::losses::LossConfig::absorbing_success`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Returns {
    /// The discount γ.
    pub gamma: f64,
    /// Whether a success that ended its episode is absorbing.
    pub absorbing: bool,
}

/// Per transition of `buf`, the discounted return Σ_k γ^k r_{t+k} to its episode's end. An
/// episode cut by its time limit has no rewards after it, so its last steps' returns miss the
/// tail a value bootstraps (γ^steps left of it). With `absorbing`, an episode that ended at a
/// success (mask 0) goes on earning its last reward, as the learner values it
/// ([`crate::model::losses::LossConfig::absorbing_success`]): that transition's return is
/// r/(1 − γ).
pub fn returns_to_go(buf: &ReplayBuffer, returns: Returns) -> Vec<f64> {
    let Returns { gamma, absorbing } = returns;
    let mut out = vec![0.0; buf.transitions()];
    for e in &buf.episodes {
        let mut g = 0.0;
        let last = e.step_start + e.steps;
        for i in (e.step_start..last).rev() {
            let r = buf.rewards[i] as f64;
            g = if absorbing && i + 1 == last && buf.masks[i] == 0.0 {
                r / (1.0 - gamma)
            } else {
                r + gamma * g
            };
            out[i] = g;
        }
    }
    out
}

/// Steps left in its episode after each transition (0 on the last).
fn steps_left(buf: &ReplayBuffer) -> Vec<usize> {
    let mut out = vec![0; buf.transitions()];
    for e in &buf.episodes {
        for k in 0..e.steps {
            out[e.step_start + k] = e.steps - 1 - k;
        }
    }
    out
}

fn to_vec(t: &Tensor) -> Vec<f64> {
    Vec::<f64>::try_from(
        t.to_device(Device::Cpu)
            .to_kind(Kind::Double)
            .flatten(0, -1),
    )
    .expect("a float tensor")
}

/// `buf`'s actions of transitions `idx`: [len, A].
fn actions(buf: &ReplayBuffer, idx: &[usize], device: Device) -> Tensor {
    let mut v = Vec::with_capacity(idx.len() * buf.action_dim);
    for &i in idx {
        v.extend_from_slice(buf.action(i));
    }
    Tensor::from_slice(&v)
        .reshape([idx.len() as i64, buf.action_dim as i64])
        .to_device(device)
}

/// What the model predicts at each transition of a buffer, beside what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct Predictions {
    /// R(z_t, a_t).
    pub reward: Vec<f64>,
    /// The true reward r_t.
    pub true_reward: Vec<f32>,
    /// Per transition, every Q member's Q_k(z_t, a_t).
    pub q: Vec<Vec<f64>>,
    /// V(z_t), when the model learns one.
    pub v: Option<Vec<f64>>,
    /// The discounted return obtained from t ([`returns_to_go`]).
    pub obtained: Vec<f64>,
}

impl Predictions {
    /// mean_k Q_k per transition.
    pub fn q_mean(&self) -> Vec<f64> {
        self.q
            .iter()
            .map(|q| q.iter().sum::<f64>() / q.len() as f64)
            .collect()
    }

    /// The unbiased std_k Q_k per transition: the spread λ multiplies in the planner.
    pub fn q_spread(&self) -> Vec<f64> {
        self.q
            .iter()
            .map(|q| {
                let n = q.len() as f64;
                let m = q.iter().sum::<f64>() / n;
                (q.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt()
            })
            .collect()
    }
}

/// The model's predictions at every transition of `buf`, whose observations `z` encodes
/// ([`encode_all`]); `with_v` asks for V too.
pub fn predictions(
    model: &dyn Inspected,
    buf: &ReplayBuffer,
    z: &Tensor,
    returns: Returns,
    with_v: bool,
) -> Predictions {
    let device = z.device();
    let n = buf.transitions();
    let (mut reward, mut q, mut v) = (Vec::new(), Vec::new(), Vec::new());
    tch::no_grad(|| {
        for s in (0..n).step_by(CHUNK) {
            let idx: Vec<usize> = (s..(s + CHUNK).min(n)).collect();
            let obs: Vec<i64> = idx.iter().map(|&i| buf.obs_of(i) as i64).collect();
            let zt = z.index_select(0, &Tensor::from_slice(&obs).to_device(device));
            let a = actions(buf, &idx, device);
            reward.extend(to_vec(&model.reward(&zt, &a)));
            let all = model.q_all(&zt, &a).squeeze_dim(-1); // [K, N]
            let k = all.size()[0] as usize;
            let flat = to_vec(&all.transpose(0, 1).contiguous()); // N-major
            q.extend(flat.chunks(k).map(<[f64]>::to_vec));
            if with_v {
                v.extend(to_vec(&model.v(&zt)));
            }
        }
    });
    Predictions {
        reward,
        true_reward: buf.rewards.clone(),
        q,
        v: with_v.then_some(v),
        obtained: returns_to_go(buf, returns),
    }
}

/// The latent rollout's error k steps ahead.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConsistencyAt {
    /// k, the steps predicted.
    pub steps: usize,
    /// Rollouts that had k steps left in their episode.
    pub n: usize,
    /// mean over rollouts and latent dimensions of (ẑ_{t+k} − h(o_{t+k}))².
    pub mse: f64,
    /// `mse` over the mean per-dimension variance of the encodings: 1 is no better than
    /// predicting the average latent.
    pub relative: f64,
    /// The reward predicted at the k-th step of the rollout, R(ẑ_{t+k−1}, a_{t+k−1}) (k = 1 is
    /// the reward head on h(o_t) itself), less the true r_{t+k−1}: mean over rollouts, so
    /// positive is a rollout that expects more reward than the episode got.
    pub reward_bias: f64,
    /// The mean |R(ẑ_{t+k−1}, a_{t+k−1}) − r_{t+k−1}|.
    pub reward_mae: f64,
}

/// From every transition t of `buf` with k steps left, ẑ_{t+k} = d(…d(h(o_t), a_t)…, a_{t+k−1})
/// against h(o_{t+k}), for k = 1..=`max_steps` (while any episode is that long).
pub fn consistency(
    model: &dyn Inspected,
    buf: &ReplayBuffer,
    z: &Tensor,
    max_steps: usize,
) -> Vec<ConsistencyAt> {
    let device = z.device();
    let left = steps_left(buf);
    let var = tch::no_grad(|| {
        z.var_dim(0, false, false)
            .mean(Kind::Double)
            .double_value(&[])
    });
    let mut out = Vec::new();
    tch::no_grad(|| {
        // Rollouts still alive, by their starting transition, and their latents.
        let mut alive: Vec<usize> = (0..buf.transitions()).collect();
        let obs = |v: &[usize], k: usize| -> Tensor {
            let o: Vec<i64> = v.iter().map(|&i| (buf.obs_of(i) + k) as i64).collect();
            Tensor::from_slice(&o).to_device(device)
        };
        let mut zh = z.index_select(0, &obs(&alive, 0));
        for k in 1..=max_steps {
            if alive.is_empty() {
                break;
            }
            let a: Vec<usize> = alive.iter().map(|&i| i + k - 1).collect();
            let at = actions(buf, &a, device);
            let truth: Vec<f32> = a.iter().map(|&i| buf.rewards[i]).collect();
            let miss = model.reward(&zh, &at).squeeze_dim(-1).to_kind(Kind::Double)
                - Tensor::from_slice(&truth)
                    .to_device(device)
                    .to_kind(Kind::Double);
            let reward_bias = miss.mean(Kind::Double).double_value(&[]);
            let reward_mae = miss.abs().mean(Kind::Double).double_value(&[]);
            zh = model.next(&zh, &at);
            let target = z.index_select(0, &obs(&alive, k));
            let mse = (&zh - &target)
                .square()
                .mean(Kind::Double)
                .double_value(&[]);
            out.push(ConsistencyAt {
                steps: k,
                n: alive.len(),
                mse,
                relative: mse / var.max(1e-12),
                reward_bias,
                reward_mae,
            });
            // Those with another step in their episode go on.
            let keep: Vec<i64> = (0..alive.len() as i64)
                .filter(|&j| left[alive[j as usize]] >= k)
                .collect();
            alive = keep.iter().map(|&j| alive[j as usize]).collect();
            zh = zh.index_select(0, &Tensor::from_slice(&keep).to_device(device));
        }
    });
    out
}

/// The planner on recorded evaluation episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanReplay {
    /// Per planned step: the score G the planner expected of its chosen sequence.
    pub expected: Vec<f64>,
    /// The discounted return the episode obtained from that step.
    pub obtained: Vec<f64>,
    /// Per planned step, G taken apart ([`plan_parts`]).
    pub parts: Vec<PlanParts>,
    /// Episodes replayed.
    pub episodes: usize,
}

/// A plan's score G taken apart, beside the same parts of what the episode obtained.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlanParts {
    /// Σ_{t<H} γ^t R(ẑ_t, a_t) along the chosen sequence.
    pub rewards: f64,
    /// γ^H mean_k Q_k(ẑ_H, π(ẑ_H)), π's mean action: the value the plan ends on.
    pub terminal: f64,
    /// G less the two: the λ·std(Q) penalties and the pair minimum's pessimism (≤ 0 mostly).
    pub rest: f64,
    /// Σ_{t<H} γ^t r_t the episode got over the same steps (fewer where it ended first).
    pub rewards_obtained: f64,
    /// The rest of the return obtained, from H steps on.
    pub tail_obtained: f64,
}

/// `plan`'s score `expected` from the latent `z` [1, L] taken apart along its sequence
/// [H, A]; `obtained` is the return from there, `short` its first H steps' part.
pub fn plan_parts(
    model: &dyn Inspected,
    z: &Tensor,
    sequence: &Tensor,
    expected: f64,
    gamma: f64,
    (obtained, short): (f64, f64),
) -> PlanParts {
    tch::no_grad(|| {
        let mut z = z.shallow_clone();
        let (mut rewards, mut discount) = (0.0, 1.0);
        for t in 0..sequence.size()[0] {
            let a = sequence.get(t).unsqueeze(0);
            rewards += discount * model.reward(&z, &a).double_value(&[0, 0]);
            z = model.next(&z, &a);
            discount *= gamma;
        }
        let q = model.q_all(&z, &model.pi(&z).clamp(-1.0, 1.0));
        let terminal = discount * q.mean(Kind::Double).double_value(&[]);
        PlanParts {
            rewards,
            terminal,
            rest: expected - rewards - terminal,
            rewards_obtained: short,
            tail_obtained: obtained - short,
        }
    })
}

/// Per transition of `buf`, Σ_{k<h} γ^k r_{t+k} over the next `h` steps of its episode.
fn short_returns(buf: &ReplayBuffer, gamma: f64, h: usize) -> Vec<f64> {
    let mut out = vec![0.0; buf.transitions()];
    for e in &buf.episodes {
        for k in 0..e.steps {
            let i = e.step_start + k;
            out[i] = (0..h.min(e.steps - k))
                .map(|j| gamma.powi(j as i32) * buf.rewards[i + j] as f64)
                .sum();
        }
    }
    out
}

/// Replans at steps 0, `stride`, 2·`stride`… of each episode of `buf` (encoded by `z`) with
/// `cfg` in evaluation mode, each step from a cold start (so step 0 is exactly the plan the
/// episode's first action came from, when seeded as the evaluation was: episode i with
/// `seed + i`).
pub fn replay_planner(
    model: &dyn Inspected,
    buf: &ReplayBuffer,
    z: &Tensor,
    cfg: PlannerConfig,
    returns: Returns,
    stride: usize,
    seed: u64,
) -> PlanReplay {
    let obtained_all = returns_to_go(buf, returns);
    let short_all = short_returns(buf, returns.gamma, cfg.horizon.max(0) as usize);
    let mut planner = Planner::new(cfg, returns.gamma);
    let (mut expected, mut obtained, mut parts) = (Vec::new(), Vec::new(), Vec::new());
    for (e, span) in buf.episodes.iter().enumerate() {
        tch::manual_seed((seed + e as u64) as i64);
        for k in (0..span.steps).step_by(stride.max(1)) {
            let zt = z.get((span.obs_start + k) as i64).unsqueeze(0);
            let plan = planner.plan(model, &zt, true, true);
            let i = span.step_start + k;
            parts.push(plan_parts(
                model,
                &zt,
                &plan.sequence,
                plan.expected,
                returns.gamma,
                (obtained_all[i], short_all[i]),
            ));
            expected.push(plan.expected);
            obtained.push(obtained_all[i]);
        }
    }
    PlanReplay {
        expected,
        obtained,
        parts,
        episodes: buf.episodes.len(),
    }
}
