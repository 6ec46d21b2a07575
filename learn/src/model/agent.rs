//! One learner: the model, its target, the two optimisers, and the update step of the reference
//! (docs/learning-algorithm.md §2): the model's losses, one Adam step over the model's
//! parameters with the global gradient norm clipped, then the policy's AWR step with its own Adam
//! and clipping (on the latents computed before the model step, with V after it and the target
//! before its EMA), then the EMA of the target's encoders and Qs every second update (by the
//! reference's schedule step, which online counts agent steps).

use std::collections::HashMap;

use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::model::laps::{Laps, Part};
use crate::model::losses::{
    model_losses, policy_loss, policy_loss_max_q, Batch, LossConfig, Objectives, PolicyObjective,
};
use crate::model::optim::{Adam, OptimConfig};
use crate::model::planner::random_pair;
use crate::model::told::{fuse_q_variables, ModelConfig, Target, Told};

/// The update's settings (the paper's in [`AgentConfig::paper`]): a configuration's `[loss]` and
/// `[optim]` sections as written, and the learner its `[train]` section chooses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentConfig {
    /// Loss constants.
    pub loss: LossConfig,
    /// Which learner: value target and policy objective.
    pub objectives: Objectives,
    /// Optimisation.
    pub optim: OptimConfig,
}

impl AgentConfig {
    /// The xArm values, FOWM's learner.
    pub fn paper() -> Self {
        AgentConfig {
            loss: LossConfig::paper(),
            objectives: Objectives::fowm(),
            optim: OptimConfig::paper(),
        }
    }
}

/// What one update did.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateStats {
    /// Batch means of the per-sample terms.
    pub consistency: f64,
    /// Reward term.
    pub reward: f64,
    /// Q term.
    pub q_value: f64,
    /// V term.
    pub v_value: f64,
    /// The weighted total (before the 1/H and PER weighting).
    pub total: f64,
    /// The policy loss.
    pub pi: f64,
    /// The model's gradient norm before clipping.
    pub grad_norm: f64,
    /// New priorities for the batch's transitions (|TD| sums + 1e-6), in batch order.
    pub priorities: Vec<f64>,
    /// The two target Q members whose minimum was V's target at every step, and the two that
    /// weighted the policy's AWR step at every step (one draw each per update).
    pub pairs: [(usize, usize); 2],
}

/// A model with its target and optimisers.
pub struct Agent {
    /// The online model.
    pub model: Told,
    /// The EMA target.
    pub target: Target,
    /// Settings.
    pub cfg: AgentConfig,
    opt: Adam,
    pi_opt: Adam,
    /// Updates done.
    pub step: u64,
    /// The reference's schedule step as of the next update, which decides when the target's EMA
    /// runs: offline it is the update count; online it counts agent steps (the finetuning loop
    /// advances it by each trial's length). At utd = 1 the two agree.
    pub schedule: u64,
}

impl std::fmt::Debug for Agent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agent")
            .field("model", &self.model)
            .field("step", &self.step)
            .finish_non_exhaustive()
    }
}

/// Scales the gradients of `vs` so their global L2 norm is at most `max` (as torch's
/// `clip_grad_norm_`: by max / (norm + 1e-6) when that is below 1) and returns the norm before
/// clipping, computed once for both.
fn clip_grad_norm<'a>(params: impl Iterator<Item = &'a Tensor>, max: f64) -> f64 {
    tch::no_grad(|| {
        let grads: Vec<tch::Tensor> = params.map(|v| v.grad()).filter(|g| g.defined()).collect();
        if grads.is_empty() {
            return 0.0;
        }
        let norms: Vec<tch::Tensor> = grads.iter().map(|g| g.norm()).collect();
        let norm = tch::Tensor::stack(&norms, 0).norm().double_value(&[]);
        let coef = max / (norm + 1e-6);
        if coef < 1.0 {
            for mut g in grads {
                let _ = g.g_mul_scalar_(coef);
            }
        }
        norm
    })
}

/// A store's variables by name, sorted (so optimiser state lines up across processes).
fn named(vs: &nn::VarStore) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// An [`Agent::state`] of a separate-member agent in the layout of a `model.fused_q` one (its
/// Qs, target Qs and their Adam moments stacked), to load the same weights into either.
pub fn fuse_state(state: &HashMap<String, Tensor>) -> HashMap<String, Tensor> {
    [
        "model.qs",
        "target.qs",
        "adam.model.m.qs",
        "adam.model.v.qs",
    ]
    .iter()
    .fold(
        state
            .iter()
            .map(|(n, t)| (n.clone(), t.shallow_clone()))
            .collect(),
        |m, prefix| fuse_q_variables(&m, prefix),
    )
}

impl Agent {
    /// Everything a resumed run needs, as named tensors: the model (`model.*`), the policy
    /// (`pi.*`), the target (`target.*`), both optimisers' moments and the update count.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (prefix, vs) in [
            ("model", &self.model.vars),
            ("pi", &self.model.pi_vars),
            ("target", &self.target.vars),
        ] {
            for (n, t) in named(vs) {
                out.push((format!("{prefix}.{n}"), t));
            }
        }
        out.extend(self.opt.state("adam.model"));
        out.extend(self.pi_opt.state("adam.pi"));
        out.push(("agent.step".into(), Tensor::from_slice(&[self.step as i64])));
        out.push((
            "agent.schedule".into(),
            Tensor::from_slice(&[self.schedule as i64]),
        ));
        out
    }

    /// Restores what [`Agent::state`] wrote. With `weights_only` the optimisers start afresh
    /// (a policy loaded for acting, or finetuning from pretrained weights).
    pub fn load_state(
        &mut self,
        tensors: &HashMap<String, Tensor>,
        weights_only: bool,
    ) -> Result<(), String> {
        let get = |k: &str| tensors.get(k).map(|t| t.shallow_clone());
        tch::no_grad(|| {
            for (prefix, vs) in [
                ("model", &self.model.vars),
                ("pi", &self.model.pi_vars),
                ("target", &self.target.vars),
            ] {
                for (n, mut t) in named(vs) {
                    let key = format!("{prefix}.{n}");
                    let src = get(&key).ok_or(format!("{key} is missing"))?;
                    if src.size() != t.size() {
                        return Err(format!(
                            "{key} has shape {:?}, this model's {:?} (another config?)",
                            src.size(),
                            t.size()
                        ));
                    }
                    t.copy_(&src);
                }
            }
            Ok::<(), String>(())
        })?;
        if !weights_only {
            self.opt.load_state("adam.model", &get)?;
            self.pi_opt.load_state("adam.pi", &get)?;
            self.step = get("agent.step")
                .ok_or("agent.step is missing")?
                .int64_value(&[0]) as u64;
            // Checkpoints from before the schedule was kept counted it by updates.
            self.schedule = get("agent.schedule")
                .map(|t| t.int64_value(&[0]) as u64)
                .unwrap_or(self.step);
        }
        Ok(())
    }

    /// A fresh model and target on `device`.
    pub fn new(
        model: ModelConfig,
        cfg: AgentConfig,
        device: Device,
    ) -> Result<Self, tch::TchError> {
        let model = Told::new(model, device);
        let target = Target::of(&model);
        let opt = Adam::new(named(&model.vars), cfg.optim.lr);
        let pi_opt = Adam::new(named(&model.pi_vars), cfg.optim.lr);
        Ok(Agent {
            model,
            target,
            cfg,
            opt,
            pi_opt,
            step: 0,
            schedule: 0,
        })
    }

    /// One offline update on `batch`: the target's EMA runs when the schedule step (the update
    /// count) is a multiple of `target_every`, and the schedule advances by one.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        let counter = self.schedule;
        let stats = self.update_counted(batch, counter, &mut Laps::off());
        self.schedule += 1;
        stats
    }

    /// One update on `batch` whose EMA follows `counter`, the reference's schedule step: the
    /// update count offline, and online the agent steps so far plus ⌊i/utd⌋ for the i-th update
    /// after a trial, so at utd > 1 the EMA runs on utd consecutive updates, then skips as many.
    /// `laps` times each part of it.
    pub fn update_counted(&mut self, batch: &Batch, counter: u64, laps: &mut Laps) -> UpdateStats {
        let k = self.model.cfg.arch.num_q;
        let rows = batch.action.size()[0] * batch.action.size()[1];
        let _threads = crate::runtime::AllThreads::for_work(rows, self.model.cfg.arch.mlp_dim);
        // One pair per "min of two" call, as the reference: its calls cover all H steps.
        let (v_pair, pi_pair) = (random_pair(k), random_pair(k));

        let l = model_losses(
            &self.model,
            &self.target,
            batch,
            &self.cfg.loss,
            self.cfg.objectives,
            v_pair,
            laps,
        );
        self.opt.zero_grad();
        l.backward(laps);
        let norm = clip_grad_norm(self.opt.params(), self.cfg.optim.grad_clip);
        laps.lap(Part::Clip);
        self.opt.step();
        laps.lap(Part::Adam);

        let p = match self.cfg.objectives.policy_objective {
            PolicyObjective::Awr => policy_loss(
                &self.model,
                &self.target,
                &l.latents,
                &batch.action,
                &self.cfg.loss,
                pi_pair,
            ),
            PolicyObjective::MaxQ => {
                policy_loss_max_q(&self.model, &l.latents, &self.cfg.loss, pi_pair)
            }
        };
        self.pi_opt.zero_grad();
        p.backward();
        clip_grad_norm(self.pi_opt.params(), self.cfg.optim.grad_clip);
        self.pi_opt.step();
        laps.lap(Part::Policy);

        if counter.is_multiple_of(self.cfg.optim.target_every) {
            self.target.copy_from(&self.model, self.cfg.optim.tau);
        }
        laps.lap(Part::TargetEma);
        self.step += 1;
        let mean = |t: &tch::Tensor| t.mean(Kind::Float).double_value(&[]);
        let stats = UpdateStats {
            consistency: mean(&l.consistency),
            reward: mean(&l.reward),
            q_value: mean(&l.q_value),
            v_value: mean(&l.v_value),
            total: mean(&l.total),
            pi: p.double_value(&[]),
            grad_norm: norm,
            priorities: Vec::<f64>::try_from(l.priorities.to_kind(Kind::Double))
                .expect("priorities")
                .into_iter()
                .map(|p| p + 1e-6)
                .collect(),
            pairs: [v_pair, pi_pair],
        };
        laps.lap(Part::HostCopies);
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::told::Architecture;
    use tch::Tensor;

    fn small() -> ModelConfig {
        ModelConfig {
            arch: Architecture {
                latent_dim: 16,
                mlp_dim: 64,
                enc_dim: 32,
                num_channels: 8,
                normalize_state: false,
                ..Architecture::paper()
            },
            cameras: 0,
            state_dim: Some(6),
            action_dim: 2,
        }
    }

    fn batch(h: i64, b: i64) -> Batch {
        let f = (Kind::Float, Device::Cpu);
        Batch {
            images: vec![],
            state: Some(Tensor::randn([b, 6], f)),
            next_images: vec![],
            next_state: Some(Tensor::randn([h, b, 6], f)),
            action: Tensor::rand([h, b, 2], f) * 2.0 - 1.0,
            reward: Tensor::rand([h, b, 1], f),
            mask: Tensor::ones([h, b, 1], f),
            done: Tensor::zeros([h, b, 1], f),
            weights: Tensor::ones([b], f),
            next_ids: None,
        }
    }

    fn fused_state(agent: &Agent) -> HashMap<String, Tensor> {
        fuse_state(&agent.state().into_iter().collect())
    }

    #[test]
    fn a_fused_ensemble_trains_to_the_faithful_numbers() {
        tch::manual_seed(3);
        let mut faithful = Agent::new(small(), AgentConfig::paper(), Device::Cpu).unwrap();
        let fused_cfg = small().fused();
        let mut fused = Agent::new(fused_cfg, AgentConfig::paper(), Device::Cpu).unwrap();
        assert!(fused.model.qs().is_fused() && !faithful.model.qs().is_fused());
        fused.load_state(&fused_state(&faithful), false).unwrap();
        let b = batch(5, 32);
        for i in 0..6 {
            // Both draw the same random Q pairs.
            tch::manual_seed(100 + i);
            let x = faithful.update(&b);
            tch::manual_seed(100 + i);
            let y = fused.update(&b);
            for (what, u, v) in [
                ("total", x.total, y.total),
                ("q", x.q_value, y.q_value),
                ("pi", x.pi, y.pi),
                ("grad norm", x.grad_norm, y.grad_norm),
            ] {
                assert!(
                    (u - v).abs() <= 1e-4 * u.abs().max(1e-3),
                    "{what} at {i}: {u} vs {v}"
                );
            }
        }
        // Every weight, target weight and Adam moment ends where the faithful run's does.
        let want = fused_state(&faithful);
        let got: HashMap<String, Tensor> = fused.state().into_iter().collect();
        assert_eq!(want.len(), got.len());
        let mut worst = 0.0f64;
        for (name, w) in &want {
            let g = &got[name];
            assert_eq!(w.size(), g.size(), "{name}");
            let scale = w.abs().max().double_value(&[]).max(1e-6);
            worst = worst.max((w - g).abs().max().double_value(&[]) / scale);
        }
        assert!(worst < 1e-3, "largest relative difference {worst}");
        // ... and a run that took other steps does not.
        tch::manual_seed(999);
        faithful.update(&batch(5, 32));
        let moved = fused_state(&faithful);
        let w = &moved["model.qs.fused.w1"];
        let d = (w - &got["model.qs.fused.w1"])
            .abs()
            .max()
            .double_value(&[]);
        assert!(d > 1e-6, "the comparison can fail");
    }

    #[test]
    fn updates_fit_a_fixed_batch_and_keep_the_policy_out_of_the_model_step() {
        tch::manual_seed(11);
        let mut agent = Agent::new(small(), AgentConfig::paper(), Device::Cpu).unwrap();
        let b = batch(5, 32);
        let first = agent.update(&b);
        assert_eq!(first.priorities.len(), 32);
        assert!(first.priorities.iter().all(|p| *p >= 1e-6));
        let mut last = first.clone();
        for _ in 0..60 {
            last = agent.update(&b);
        }
        assert!(
            last.reward < 0.5 * first.reward,
            "reward loss {} -> {}",
            first.reward,
            last.reward
        );
        assert!(
            last.total < first.total,
            "total {} -> {}",
            first.total,
            last.total
        );

        // The model's step leaves the policy alone: only the AWR step moves it.
        let pi_before: Vec<Tensor> = agent
            .model
            .pi_vars
            .trainable_variables()
            .iter()
            .map(|t| t.detach().copy())
            .collect();
        let l = model_losses(
            &agent.model,
            &agent.target,
            &b,
            &agent.cfg.loss,
            agent.cfg.objectives,
            (0, 1),
            &mut Laps::off(),
        );
        agent.opt.zero_grad();
        l.backward(&mut Laps::off());
        agent.opt.step();
        for (a, now) in pi_before
            .iter()
            .zip(agent.model.pi_vars.trainable_variables())
        {
            assert!(a.equal(&now));
        }
    }

    #[test]
    fn the_target_follows_every_second_update() {
        tch::manual_seed(12);
        let mut agent = Agent::new(small(), AgentConfig::paper(), Device::Cpu).unwrap();
        let b = batch(3, 8);
        let name = "encoder.state.0.weight";
        let target_w = || agent_var(&agent.target.vars, name);
        fn agent_var(vs: &nn::VarStore, n: &str) -> Tensor {
            vs.variables()[n].detach().copy()
        }
        let t0 = target_w();
        agent.update(&b); // step 0: the target moves 1 % towards the new online weights
        let t1 = agent_var(&agent.target.vars, name);
        let online = agent_var(&agent.model.vars, name);
        assert!(
            (&t1 - (&t0 * 0.99 + &online * 0.01))
                .abs()
                .max()
                .double_value(&[])
                < 1e-6
        );
        agent.update(&b); // step 1: no EMA
        assert!(agent_var(&agent.target.vars, name).equal(&t1));
    }

    #[test]
    fn one_pair_of_target_qs_serves_every_step() {
        // The reference's `Q(zs, a, 'min')` covers all H steps in one call, so one random pair
        // makes V's target at every step (and one weights the AWR step): the update's losses
        // are those of the one pair it reports.
        tch::manual_seed(21);
        let mut agent = Agent::new(small(), AgentConfig::paper(), Device::Cpu).unwrap();
        // Random target Qs (a fresh one's last layers are zero, which would hide the pair).
        tch::no_grad(|| {
            for (_, mut t) in agent.target.vars.variables() {
                t.copy_(&(t.randn_like() * 0.3));
            }
        });
        let b = batch(5, 16);
        let v_of = |agent: &Agent, pair| {
            model_losses(
                &agent.model,
                &agent.target,
                &b,
                &agent.cfg.loss,
                agent.cfg.objectives,
                pair,
                &mut Laps::off(),
            )
            .v_value
            .mean(Kind::Float)
            .double_value(&[])
        };
        for _ in 0..4 {
            let before: Vec<f64> = (0..5)
                .flat_map(|i| (0..5).map(move |j| (i, j)))
                .filter(|(i, j)| i != j)
                .map(|p| v_of(&agent, p))
                .collect();
            let stats = agent.update(&b);
            let [(i, j), _] = stats.pairs;
            assert_ne!(i, j, "two distinct members");
            let want = before[i * 4 + if j > i { j - 1 } else { j }];
            assert!(
                (stats.v_value - want).abs() <= 1e-6 * want.abs().max(1e-6),
                "{} vs {want}",
                stats.v_value
            );
        }
    }

    #[test]
    fn the_schedule_step_survives_a_checkpoint() {
        tch::manual_seed(13);
        let mut agent = Agent::new(small(), AgentConfig::paper(), Device::Cpu).unwrap();
        agent.update(&batch(3, 8));
        agent.schedule = 41;
        let state: HashMap<String, Tensor> = agent.state().into_iter().collect();
        let mut back = Agent::new(small(), AgentConfig::paper(), Device::Cpu).unwrap();
        back.load_state(&state, false).unwrap();
        assert_eq!((back.step, back.schedule), (1, 41));
        // An older checkpoint without it counts by updates.
        let mut old = state;
        old.remove("agent.schedule");
        back.load_state(&old, false).unwrap();
        assert_eq!(back.schedule, 1);
    }
}
