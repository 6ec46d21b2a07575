//! The losses of one update (shared/specs/fowm-algorithm.md §2), as pure functions of the model,
//! its target and a batch, so each term can be checked against an independent computation on
//! fixed weights. Random choices (which two Q members form each "min of two") are inputs, drawn
//! by the caller.

use tch::{Kind, Tensor};

use crate::model::{Target, Told};

/// The coefficients and constants of the losses (the paper's values in [`LossConfig::paper`]).
#[derive(Debug, Clone, Copy, PartialEq)]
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

impl LossConfig {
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
            value_target: ValueTarget::InSample,
            policy_objective: PolicyObjective::Awr,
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

/// The model step's losses. `v_pairs[t]` names the two target Q members whose minimum is V's
/// target at step t (and, under [`ValueTarget::PolicyQ`], Q's TD target).
pub fn model_losses(
    model: &Told,
    target: &Target,
    batch: &Batch,
    cfg: &LossConfig,
    v_pairs: &[(usize, usize)],
) -> ModelLosses {
    let h = batch.horizon();
    assert_eq!(v_pairs.len() as i64, h, "one pair per step");
    let mask = loss_mask(&batch.done);
    let (next_z_target, td_target) = tch::no_grad(|| {
        let zt = target
            .encoder
            .forward(&batch.next_images, batch.next_state.as_ref());
        let zo = model.encode(&batch.next_images, batch.next_state.as_ref());
        let next_value = match cfg.value_target {
            ValueTarget::InSample => model.v(&zo),
            ValueTarget::PolicyQ => {
                let per_step: Vec<Tensor> = (0..h)
                    .map(|t| {
                        let z = zo.get(t);
                        target.qs.min_of(&z, &model.pi(&z), v_pairs[t as usize])
                    })
                    .collect();
                Tensor::stack(&per_step, 0)
            }
        };
        let y = &batch.reward + cfg.discount * &batch.mask * next_value;
        (zt, y)
    });
    let mut z = model.encode(&batch.images, batch.state.as_ref());
    let b = z.size()[0];
    let zeros = || Tensor::zeros([b, 1], (Kind::Float, z.device()));
    let (mut cons, mut rew, mut qv, mut vv, mut prio) =
        (zeros(), zeros(), zeros(), zeros(), zeros());
    let mut latents = Vec::new();
    let learns_v = cfg.learns_v();
    for t in 0..h {
        let a = batch.action.get(t);
        let w = mask.get(t) * cfg.rho.powi(t as i32);
        latents.push(z.detach());
        let qs = model.qs().all(&z, &a);
        let v = model.v(&z);
        let v_target = tch::no_grad(|| target.qs.min_of(&z.detach(), &a, v_pairs[t as usize]));
        let r_hat = model.reward(&z, &a);
        z = model.next(&z, &a);
        let y = td_target.get(t);
        let c = (&z - next_z_target.get(t))
            .square()
            .mean_dim(-1, true, Kind::Float);
        cons += &w * c;
        rew += &w * (r_hat - batch.reward.get(t)).square();
        let diff = &qs - &y;
        qv += &w * diff.square().sum_dim_intlist(0, false, Kind::Float);
        if learns_v {
            vv += &w * expectile_loss(&(v_target - v), cfg.expectile);
        }
        prio += tch::no_grad(|| &w * diff.abs().sum_dim_intlist(0, false, Kind::Float));
    }
    let total = cfg.consistency_coef * &cons
        + cfg.reward_coef * &rew
        + cfg.value_coef * &qv
        + cfg.value_coef * &vv;
    let objective = (batch.weights.unsqueeze(-1) * &total).mean(Kind::Float) / h as f64;
    ModelLosses {
        consistency: cons,
        reward: rew,
        q_value: qv,
        v_value: vv,
        total,
        objective,
        priorities: prio.squeeze_dim(-1).clamp_max(1e4),
        latents: Tensor::stack(&latents, 0),
    }
}

/// The AWR policy loss −(1/H)·Σ_t ρ^t·mean_b[w_{t,b}·log π_{t,b}] on the detached latents
/// [H, B, L] and the dataset actions [H, B, A], with w = min(exp(β·(Q̄_min2 − V)), 100) detached
/// (the target ensemble, `pairs[t]` its two members at step t) and log π the unit-variance
/// Gaussian log-density around the tanh mean. No loss mask and no PER weight, as the reference.
pub fn policy_loss(
    model: &Told,
    target: &Target,
    latents: &Tensor,
    action: &Tensor,
    cfg: &LossConfig,
    pairs: &[(usize, usize)],
) -> Tensor {
    let h = latents.size()[0];
    let a_dim = action.size()[2] as f64;
    let mut loss = Tensor::zeros([], (Kind::Float, latents.device()));
    for t in 0..h {
        let z = latents.get(t);
        let a = action.get(t);
        let w = tch::no_grad(|| {
            let adv = target.qs.min_of(&z, &a, pairs[t as usize]) - model.v(&z);
            (adv * cfg.awr_beta).exp().clamp_max(100.0)
        });
        let log_pi = (model.pi(&z) - &a)
            .square()
            .sum_dim_intlist(-1, true, Kind::Float)
            * -0.5
            - 0.5 * a_dim * (2.0 * std::f64::consts::PI).ln();
        loss += (w * log_pi).mean(Kind::Float) * cfg.rho.powi(t as i32);
    }
    -loss / h as f64
}

/// TD-MPC's policy loss −Σ_t ρ^t·mean_b min(Q_i, Q_j)(z_t, π(z_t)) on the detached latents
/// [H, B, L], through the online Qs (`pairs[t]` its two members at step t; the caller steps only
/// the policy's parameters).
pub fn policy_loss_max_q(
    model: &Told,
    latents: &Tensor,
    cfg: &LossConfig,
    pairs: &[(usize, usize)],
) -> Tensor {
    let h = latents.size()[0];
    let mut loss = Tensor::zeros([], (Kind::Float, latents.device()));
    for t in 0..h {
        let z = latents.get(t);
        let q = model.qs().min_of(&z, &model.pi(&z), pairs[t as usize]);
        loss -= q.mean(Kind::Float) * cfg.rho.powi(t as i32);
    }
    loss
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
