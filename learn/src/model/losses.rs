//! The losses of one update (docs/learning-algorithm.md §2), as pure functions of the model,
//! its target and a batch, so each term can be checked against an independent computation on
//! fixed weights. Random choices (which two Q members form each "min of two") are inputs, drawn
//! by the caller: the reference draws one pair per call of `Q(·, 'min')`, and each of its calls
//! covers all H steps, so each loss takes one pair.

use tch::{Kind, Tensor};

use crate::model::laps::{Laps, Part};
use crate::model::told::{Target, Told};

/// The coefficients and constants of the losses, the `[loss]` section of a configuration as it
/// is written (the paper's values in [`LossConfig::paper`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// Discount γ (0.9 for the xArm tasks).
    pub discount: f64,
    /// Temporal weight ρ of step t: ρ^t (0.5).
    pub rho: f64,
    /// Expectile τ of V's regression (0.9).
    pub expectile: f64,
    /// AWR inverse temperature β (3).
    pub awr_beta: f64,
    /// Weight of the latent consistency term (20).
    pub consistency_coef: f64,
    /// Weight of the reward term (0.5).
    pub reward_coef: f64,
    /// Weight of the Q and V terms (0.1).
    pub value_coef: f64,
    /// Whether a success that ended its episode (the transition whose mask is 0 in recorded
    /// xArm data) is valued as absorbing: its TD target is r/(1 − γ), the return of staying in
    /// success, which is what the reference sees when its episodes run on to their time limit.
    /// Off (the default, and not written when off): the success is terminal, target r. Where
    /// lower reward levels can be held (pick's grasp, kitchen's pot at 0.5 a step), a terminal
    /// success is worth less than holding on (0.5/(1 − γ) = 5 at γ 0.9), so a value learner
    /// prefers never to finish. docs/learning-algorithm.md §2.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub absorbing_success: bool,
}

/// Which learner an update is: what Q regresses towards and what the policy step optimises. A
/// configuration sets them through `train.in_sample` and `train.algorithm` ([`Objectives::fowm`]
/// is the paper's method).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Objectives {
    /// What Q regresses towards.
    pub value_target: ValueTarget,
    /// What the policy step optimises.
    pub policy_objective: PolicyObjective,
}

/// The TD target of the Q ensemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueTarget {
    /// FOWM's in-sample target r + γ·V(z′), with V fitted by expectile regression.
    InSample,
    /// TD-MPC's r + γ·min of two target Qs at (z′, π(z′)), z′ the online encoding (the paper's
    /// "no in-sample learning" ablation, and the TD-MPC baseline).
    PolicyQ,
}

/// The policy's loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyObjective {
    /// FOWM's advantage-weighted regression onto the data's actions.
    Awr,
    /// TD-MPC's −Σ_t ρ^t·min of two online Qs at (z_t, π(z_t)).
    MaxQ,
}

impl Objectives {
    /// FOWM's: in-sample value learning and advantage-weighted regression.
    pub fn fowm() -> Self {
        Objectives {
            value_target: ValueTarget::InSample,
            policy_objective: PolicyObjective::Awr,
        }
    }

    /// Whether V is learned: it is the TD target in-sample, and AWR's baseline.
    pub fn learns_v(&self) -> bool {
        self.value_target == ValueTarget::InSample || self.policy_objective == PolicyObjective::Awr
    }
}

impl LossConfig {
    /// The xArm values of the paper and its code.
    pub fn paper() -> Self {
        LossConfig {
            discount: 0.9,
            rho: 0.5,
            expectile: 0.9,
            awr_beta: 3.0,
            consistency_coef: 20.0,
            reward_coef: 0.5,
            value_coef: 0.1,
            absorbing_success: false,
        }
    }
}

/// One batch of H-step windows.
#[derive(Debug)]
pub struct Batch {
    /// Per camera, o_0: [B, 3, S, S] floats in 0..255.
    pub images: Vec<Tensor>,
    /// o_0's state: [B, D].
    pub state: Option<Tensor>,
    /// Per camera, o_1..o_H: [H, B, 3, S, S].
    pub next_images: Vec<Tensor>,
    /// o_1..o_H's states: [H, B, D].
    pub next_state: Option<Tensor>,
    /// a_0..a_{H−1}: [H, B, A].
    pub action: Tensor,
    /// r_t: [H, B, 1].
    pub reward: Tensor,
    /// 1 unless o_{t+1} is a true terminal: [H, B, 1].
    pub mask: Tensor,
    /// Episode ended after step t: [H, B, 1] (1.0 or 0.0).
    pub done: Tensor,
    /// PER importance weights: [B].
    pub weights: Tensor,
    /// Which observation each of o_1..o_H is, t-major ([H·B]), where equal ids are equal frames
    /// and states (no augmentation): the no-grad encoders then encode each distinct one once.
    /// `None` encodes every slot.
    pub next_ids: Option<Vec<i64>>,
}

impl Batch {
    /// The horizon H.
    pub fn horizon(&self) -> i64 {
        self.action.size()[0]
    }
}

/// What the model step computes.
#[derive(Debug)]
pub struct ModelLosses {
    /// Per sample [B, 1]: Σ_t ρ^t m_t mean_d (ẑ_{t+1} − z̄_{t+1})².
    pub consistency: Tensor,
    /// Per sample [B, 1]: Σ_t ρ^t m_t (R̂_t − r_t)².
    pub reward: Tensor,
    /// Per sample [B, 1]: Σ_k Σ_t ρ^t m_t (Q_k(ẑ_t, a_t) − y_t)².
    pub q_value: Tensor,
    /// Per sample [B, 1]: Σ_t ρ^t m_t ℓ_τ(v̄_t − V(ẑ_t)).
    pub v_value: Tensor,
    /// Per sample [B, 1]: the weighted sum of the four.
    pub total: Tensor,
    /// mean_b(w_b · total_b) / H: what the optimiser minimises (the reference scales gradients by
    /// 1/H with a hook; dividing the loss is the same).
    pub objective: Tensor,
    /// New PER priorities [B]: min(Σ_k Σ_t ρ^t m_t |Q_k − y_t|, 1e4) (the caller adds 1e-6).
    pub priorities: Tensor,
    /// The latents ẑ_0..ẑ_{H−1} of the rollout, detached, for the policy step.
    pub latents: Tensor,
    /// ẑ_0 as the encoder computed it (in the encoder's graph).
    pub encoded: Tensor,
    /// ẑ_0 as the heads saw it: a leaf holding the same values, where their backward pass stops.
    pub encoded_leaf: Tensor,
}

/// o_1..o_H with each distinct observation once, and where each slot's is.
struct DistinctFrames {
    /// Per camera [U, 3, S, S], and the state [U, D].
    images: Vec<Tensor>,
    state: Option<Tensor>,
    /// For each of the H·B slots, its row among the U.
    inverse: Tensor,
}

impl DistinctFrames {
    /// The distinct observations of `batch`'s o_1..o_H, or `None` without ids (or with none
    /// repeated, when gathering would only cost).
    fn of(batch: &Batch) -> Option<DistinctFrames> {
        let ids = batch.next_ids.as_ref()?;
        let mut first: std::collections::HashMap<i64, i64> = std::collections::HashMap::new();
        let mut keep = Vec::new();
        let inverse: Vec<i64> = ids
            .iter()
            .enumerate()
            .map(|(slot, id)| {
                *first.entry(*id).or_insert_with(|| {
                    keep.push(slot as i64);
                    keep.len() as i64 - 1
                })
            })
            .collect();
        if keep.len() == ids.len() {
            return None;
        }
        let device = batch.action.device();
        let keep = Tensor::from_slice(&keep).to_device(device);
        let flat = |x: &Tensor| x.flatten(0, 1).index_select(0, &keep);
        Some(DistinctFrames {
            images: batch.next_images.iter().map(flat).collect(),
            state: batch.next_state.as_ref().map(flat),
            inverse: Tensor::from_slice(&inverse).to_device(device),
        })
    }

    /// `encoder`'s latents of o_1..o_H, [H, B, L]: of the distinct frames, spread back to their
    /// slots (or of every slot without them).
    fn encode(this: &Option<Self>, encoder: &crate::model::told::Encoder, batch: &Batch) -> Tensor {
        match this {
            None => encoder.forward(&batch.next_images, batch.next_state.as_ref()),
            Some(d) => {
                let (h, b) = (batch.action.size()[0], batch.action.size()[1]);
                let z = encoder.forward(&d.images, d.state.as_ref());
                z.index_select(0, &d.inverse).reshape([h, b, -1])
            }
        }
    }
}

/// m_0 = 1 and m_t = m_{t−1}·(1 − done_{t−1}): [H, B, 1].
pub fn loss_mask(done: &Tensor) -> Tensor {
    let h = done.size()[0];
    let mut m = vec![done.get(0).ones_like()];
    for t in 1..h {
        let prev = m[t as usize - 1].shallow_clone();
        m.push(prev * (1.0 - done.get(t - 1)));
    }
    Tensor::stack(&m, 0)
}

/// ℓ_τ(u) = τ·u² where u > 0, else (1 − τ)·u².
pub fn expectile_loss(u: &Tensor, tau: f64) -> Tensor {
    let w = u.gt(0.0).to_kind(Kind::Float) * (2.0 * tau - 1.0) + (1.0 - tau);
    w * u.square()
}

/// The model step's losses, in the reference's order: the no-grad targets, the latent rollout
/// (dynamics and reward, step by step), then the Q ensemble, V and V's target on all H latents in
/// one call each. `v_pair` names the two target Q members whose minimum is V's target (and,
/// under [`ValueTarget::PolicyQ`], Q's TD target): the reference draws one pair per call, so one
/// pair serves every step. `laps` attributes the time of each part (see [`crate::model::laps`]).
pub fn model_losses(
    model: &Told,
    target: &Target,
    batch: &Batch,
    cfg: &LossConfig,
    objectives: Objectives,
    v_pair: (usize, usize),
    laps: &mut Laps,
) -> ModelLosses {
    let h = batch.horizon();
    let mask = loss_mask(&batch.done);
    let (next_z_target, td_target) = tch::no_grad(|| {
        let next = DistinctFrames::of(batch);
        let zt = DistinctFrames::encode(&next, &target.encoder, batch);
        laps.lap(Part::TargetEncoder);
        let zo = DistinctFrames::encode(&next, model.encoder(), batch);
        laps.lap(Part::EncoderNoGrad);
        let next_value = match objectives.value_target {
            ValueTarget::InSample => model.v(&zo),
            ValueTarget::PolicyQ => {
                let (hh, b, l) = (zo.size()[0], zo.size()[1], zo.size()[2]);
                let flat = zo.reshape([hh * b, l]);
                target
                    .qs
                    .min_of(&flat, &model.pi(&flat), v_pair)
                    .reshape([hh, b, 1])
            }
        };
        let bootstrap = &batch.mask * next_value;
        let bootstrap = if cfg.absorbing_success {
            bootstrap + (1.0 - &batch.mask) * &batch.reward / (1.0 - cfg.discount)
        } else {
            bootstrap
        };
        let y = &batch.reward + cfg.discount * bootstrap;
        laps.lap(Part::ValueHeads);
        (zt, y)
    });
    // The encoder's output is cut from the rest of the graph at a leaf, so the backward pass can
    // be split in two (heads, then encoder) and each timed; the gradients are the same.
    let z_encoded = model.encode(&batch.images, batch.state.as_ref());
    let z0 = z_encoded.detach().set_requires_grad(true);
    laps.lap(Part::EncoderForward);
    let b = z0.size()[0];
    let mut zs = vec![z0.shallow_clone()];
    let mut r_hats = Vec::with_capacity(h as usize);
    let mut z = z0.shallow_clone();
    for t in 0..h {
        let a = batch.action.get(t);
        r_hats.push(model.reward(&z, &a));
        z = model.next(&z, &a);
        zs.push(z.shallow_clone());
    }
    laps.lap(Part::Rollout);
    let l_dim = z0.size()[1];
    let rollout = Tensor::stack(&zs[..h as usize], 0); // ẑ_0..ẑ_{H−1}: [H, B, L]
    let predicted = Tensor::stack(&zs[1..], 0); // ẑ_1..ẑ_H
    let r_hat = Tensor::stack(&r_hats, 0);
    let flat_z = rollout.reshape([h * b, l_dim]);
    let flat_a = batch.action.reshape([h * b, -1]);
    let k = model.qs().len() as i64;
    let qs = model.qs().all(&flat_z, &flat_a).reshape([k, h, b, 1]);
    laps.lap(Part::QEnsemble);
    let learns_v = objectives.learns_v();
    let (v, v_target) = if learns_v {
        let v = model.v(&flat_z).reshape([h, b, 1]);
        let vt = tch::no_grad(|| {
            target
                .qs
                .min_of(&flat_z.detach(), &flat_a, v_pair)
                .reshape([h, b, 1])
        });
        (Some(v), Some(vt))
    } else {
        (None, None)
    };
    laps.lap(Part::ValueHeads);
    let rho: Vec<f32> = (0..h).map(|t| cfg.rho.powi(t as i32) as f32).collect();
    let w = Tensor::from_slice(&rho)
        .to_device(z0.device())
        .view([h, 1, 1])
        * &mask;
    let per_step_sum = |x: Tensor| (&w * x).sum_dim_intlist(0, false, Kind::Float);
    let cons = per_step_sum(
        (&predicted - &next_z_target)
            .square()
            .mean_dim(-1, true, Kind::Float),
    );
    let rew = per_step_sum((&r_hat - &batch.reward).square());
    let diff = &qs - td_target.unsqueeze(0);
    let qv = per_step_sum(diff.square().sum_dim_intlist(0, false, Kind::Float));
    let vv = match (&v, &v_target) {
        (Some(v), Some(vt)) => per_step_sum(expectile_loss(&(vt - v), cfg.expectile)),
        _ => Tensor::zeros([b, 1], (Kind::Float, z0.device())),
    };
    let prio = tch::no_grad(|| per_step_sum(diff.abs().sum_dim_intlist(0, false, Kind::Float)));
    let total = cfg.consistency_coef * &cons
        + cfg.reward_coef * &rew
        + cfg.value_coef * &qv
        + cfg.value_coef * &vv;
    let objective = (batch.weights.unsqueeze(-1) * &total).mean(Kind::Float) / h as f64;
    laps.lap(Part::Losses);
    ModelLosses {
        consistency: cons,
        reward: rew,
        q_value: qv,
        v_value: vv,
        total,
        objective,
        priorities: prio.squeeze_dim(-1).clamp_max(1e4),
        latents: rollout.detach(),
        encoded: z_encoded,
        encoded_leaf: z0,
    }
}

impl ModelLosses {
    /// Backpropagates the objective into every model parameter: the heads first, down to the
    /// encoder's output, then the encoder (with the gradient that reached its output), each lap
    /// timed on its own.
    pub fn backward(&self, laps: &mut Laps) {
        self.objective.backward();
        laps.lap(Part::HeadsBackward);
        let g = self.encoded_leaf.grad();
        if g.defined() && self.encoded.requires_grad() {
            let _threads = crate::runtime::AllThreads::enter();
            (&self.encoded * g).sum(Kind::Float).backward();
        }
        laps.lap(Part::EncoderBackward);
    }
}

/// The AWR policy loss −(1/H)·Σ_t ρ^t·mean_b[w_{t,b}·log π_{t,b}] on the detached latents
/// [H, B, L] and the dataset actions [H, B, A], with w = min(exp(β·(Q̄_min2 − V)), 100) detached
/// (the target ensemble, members `pair` for every step, as the reference's one call over all H)
/// and log π the unit-variance Gaussian log-density around the tanh mean. No loss mask and no
/// PER weight, as the reference.
pub fn policy_loss(
    model: &Told,
    target: &Target,
    latents: &Tensor,
    action: &Tensor,
    cfg: &LossConfig,
    pair: (usize, usize),
) -> Tensor {
    let (h, b, l) = (latents.size()[0], latents.size()[1], latents.size()[2]);
    let a_dim = action.size()[2];
    let z = latents.reshape([h * b, l]);
    let a = action.reshape([h * b, a_dim]);
    let w = tch::no_grad(|| {
        let adv = target.qs.min_of(&z, &a, pair) - model.v(&z);
        (adv * cfg.awr_beta).exp().clamp_max(100.0)
    });
    let log_pi = (model.pi(&z) - &a)
        .square()
        .sum_dim_intlist(-1, true, Kind::Float)
        * -0.5
        - 0.5 * a_dim as f64 * (2.0 * std::f64::consts::PI).ln();
    let per_step = (w * log_pi).reshape([h, b]).mean_dim(1, false, Kind::Float);
    -(per_step * rho_weights(cfg.rho, h, latents.device())).sum(Kind::Float) / h as f64
}

/// TD-MPC's policy loss −Σ_t ρ^t·mean_b min(Q_i, Q_j)(z_t, π(z_t)) on the detached latents
/// [H, B, L], through the online Qs (members `pair` for every step; the caller steps only the
/// policy's parameters).
pub fn policy_loss_max_q(
    model: &Told,
    latents: &Tensor,
    cfg: &LossConfig,
    pair: (usize, usize),
) -> Tensor {
    let (h, b, l) = (latents.size()[0], latents.size()[1], latents.size()[2]);
    let z = latents.reshape([h * b, l]);
    let q = model.qs().min_of(&z, &model.pi(&z), pair);
    let per_step = q.reshape([h, b]).mean_dim(1, false, Kind::Float);
    -(per_step * rho_weights(cfg.rho, h, latents.device())).sum(Kind::Float)
}

/// ρ^0..ρ^{H−1} as a [H] tensor.
fn rho_weights(rho: f64, h: i64, device: tch::Device) -> Tensor {
    let w: Vec<f32> = (0..h).map(|t| rho.powi(t as i32) as f32).collect();
    Tensor::from_slice(&w).to_device(device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_stops_at_the_first_done() {
        let done = Tensor::from_slice(&[0.0f32, 1.0, 0.0, 0.0, 0.0, 0.0]).reshape([3, 2, 1]);
        let m = loss_mask(&done);
        let v: Vec<f32> = Vec::try_from(m.flatten(0, -1)).unwrap();
        // [t][b]: sample 1 is done after step 0, so its steps 1 and 2 are masked; sample 0 never.
        assert_eq!(v, vec![1.0, 1.0, 1.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn the_expectile_weighs_positive_errors_by_tau() {
        let u = Tensor::from_slice(&[2.0f32, -2.0]);
        let l: Vec<f32> = Vec::try_from(expectile_loss(&u, 0.9)).unwrap();
        assert!(
            (l[0] - 3.6).abs() < 1e-6 && (l[1] - 0.4).abs() < 1e-6,
            "{l:?}"
        );
    }
}
