//! The planner (docs/learning-algorithm.md §3): MPPI-style CEM over H-step action sequences in
//! the latent space, mixing Gaussian samples with policy trajectories, scoring each sequence by
//! its predicted rewards and terminal value minus λ times the Q ensemble's spread at every step
//! (the terminal one included), refining a mean and std from the elites with a temperature and
//! momentum, warm-started from the previous plan. λ is a run-time setting: changing it needs no
//! retraining. Everything runs without gradients.

use tch::{Kind, Tensor};

use crate::model::told::Told;

/// What the planner needs of a world model (the learned [`Told`] model, or a toy one in tests).
pub trait LatentModel {
    /// d(z, a).
    fn next(&self, z: &Tensor, a: &Tensor) -> Tensor;
    /// R(z, a): [N, 1].
    fn reward(&self, z: &Tensor, a: &Tensor) -> Tensor;
    /// Every Q member: [K, N, 1].
    fn q_all(&self, z: &Tensor, a: &Tensor) -> Tensor;
    /// K, the members of the Q ensemble.
    fn ensemble_size(&self) -> usize;
    /// The policy's mean action.
    fn pi(&self, z: &Tensor) -> Tensor;
    /// The hidden width of its networks, which decides how many threads a plan gets (see
    /// [`crate::runtime::WIDE`]).
    fn width(&self) -> i64 {
        512
    }
    /// Whether to score every step's reward and Q spread in one batched call after the rollout
    /// (`model.fused_q`) instead of step by step as the reference does; the values are the same
    /// up to float rounding.
    fn batched_scoring(&self) -> bool {
        false
    }
}

impl LatentModel for Told {
    fn next(&self, z: &Tensor, a: &Tensor) -> Tensor {
        Told::next(self, z, a)
    }
    fn reward(&self, z: &Tensor, a: &Tensor) -> Tensor {
        Told::reward(self, z, a)
    }
    fn q_all(&self, z: &Tensor, a: &Tensor) -> Tensor {
        self.qs().all(z, a)
    }
    fn ensemble_size(&self) -> usize {
        self.qs().len()
    }
    fn pi(&self, z: &Tensor) -> Tensor {
        Told::pi(self, z)
    }
    fn batched_scoring(&self) -> bool {
        self.qs().is_fused()
    }
    fn width(&self) -> i64 {
        self.cfg.arch.mlp_dim
    }
}

/// The planner's settings, the `[planner]` section of a configuration as it is written (the
/// paper's xArm values in [`PlannerConfig::paper`]). The discount γ is the losses' one, so it is
/// given to the planner beside these, not repeated here.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Steps planned, H (5).
    pub horizon: i64,
    /// CEM iterations (6 for xArm).
    pub iterations: usize,
    /// Gaussian samples (512).
    pub samples: i64,
    /// Policy trajectories as a share of the samples (0.1: 51 of 512).
    pub policy_fraction: f64,
    /// Elites (50).
    pub elites: i64,
    /// Multiplies the scores in the elite weights exp(temperature·(G − max G)) (0.5).
    pub temperature: f64,
    /// Weight of the old mean in the update (0.1).
    pub momentum: f64,
    /// The std's floor, also the policy's sampling std (0.05).
    pub min_std: f64,
    /// The std's ceiling and starting value (2).
    pub max_std: f64,
    /// The uncertainty penalty λ (1 for xArm); 0 turns it off.
    pub lambda: f64,
}

impl PlannerConfig {
    /// The xArm values.
    pub fn paper() -> Self {
        PlannerConfig {
            horizon: 5,
            iterations: 6,
            samples: 512,
            policy_fraction: 0.1,
            elites: 50,
            temperature: 0.5,
            momentum: 0.1,
            min_std: 0.05,
            max_std: 2.0,
            lambda: 1.0,
        }
    }

    /// Policy trajectories per call: ⌊policy_fraction × samples⌋ (51 for the paper's 0.1 × 512).
    pub fn pi_trajectories(&self) -> i64 {
        (self.policy_fraction * self.samples as f64) as i64
    }
}

/// The policy's "sample": clamp(μ + clamp(σ·ε, −0.3, 0.3), −1 + 1e-6, 1 − 1e-6).
pub fn pi_sample(mean: &Tensor, std: f64, eps: &Tensor) -> Tensor {
    (mean + (eps * std).clamp(-0.3, 0.3)).clamp(-1.0 + 1e-6, 1.0 - 1e-6)
}

/// The unbiased (N − 1) std over the ensemble, its leading axis: [K, ...] → [...].
fn spread(q: &Tensor) -> Tensor {
    q.std_dim(0, true, false)
}

/// G for each of N candidate sequences `actions` [H, N, A] from the latent `z` ([N, L], or [1, L]
/// broadcast): Σ_t γ^t [R(z_t, a_t) − λ·std_k Q_k(z_t, a_t)] + γ^H [min(Q_i, Q_j)(z_H, ã) −
/// λ·std_k Q_k(z_H, ã)], with ã = π(z_H) sampled with `terminal_eps` and (i, j) = `pair`.
/// The penalty is skipped when λ ≤ 0.
pub fn trajectory_value(
    model: &dyn LatentModel,
    z: &Tensor,
    actions: &Tensor,
    terminal_eps: &Tensor,
    pair: (usize, usize),
    cfg: &PlannerConfig,
    gamma: f64,
) -> Tensor {
    tch::no_grad(|| {
        if model.batched_scoring() {
            return batched_value(model, z, actions, terminal_eps, pair, cfg, gamma);
        }
        let (h, n) = (actions.size()[0], actions.size()[1]);
        let mut z = z.expand([n, z.size()[1]], false).contiguous();
        let mut g = Tensor::zeros([n, 1], (Kind::Float, z.device()));
        let mut discount = 1.0;
        for t in 0..h {
            let a = actions.get(t);
            let mut step = model.reward(&z, &a);
            if cfg.lambda > 0.0 {
                step -= spread(&model.q_all(&z, &a)) * cfg.lambda;
            }
            g += step * discount;
            z = model.next(&z, &a);
            discount *= gamma;
        }
        let a = pi_sample(&model.pi(&z), cfg.min_std, terminal_eps);
        let q = model.q_all(&z, &a);
        let mut terminal = q.get(pair.0 as i64).minimum(&q.get(pair.1 as i64));
        if cfg.lambda > 0.0 {
            terminal -= spread(&q) * cfg.lambda;
        }
        g + terminal * discount
    })
}

/// [`trajectory_value`]'s G computed another way: only the dynamics is sequential, so the
/// rollout comes first, then the rewards of all H steps in one call and the Qs of all H + 1
/// (terminal included) in another. Same terms, fewer and larger matmuls.
fn batched_value(
    model: &dyn LatentModel,
    z: &Tensor,
    actions: &Tensor,
    terminal_eps: &Tensor,
    pair: (usize, usize),
    cfg: &PlannerConfig,
    gamma: f64,
) -> Tensor {
    let (h, n, a_dim) = (actions.size()[0], actions.size()[1], actions.size()[2]);
    let mut z = z.expand([n, z.size()[1]], false).contiguous();
    let mut zs = Vec::with_capacity(h as usize + 1);
    for t in 0..h {
        let next = model.next(&z, &actions.get(t));
        zs.push(std::mem::replace(&mut z, next));
    }
    let terminal_a = pi_sample(&model.pi(&z), cfg.min_std, terminal_eps);
    zs.push(z);
    let all_z = Tensor::cat(&zs, 0);
    let all_a = Tensor::cat(&[actions.reshape([h * n, a_dim]), terminal_a], 0);
    let steps = h * n;
    let reward = model.reward(&all_z.narrow(0, 0, steps), &all_a.narrow(0, 0, steps));
    let q = model.q_all(&all_z, &all_a).view([-1, h + 1, n, 1]);
    let last = q.select(1, h);
    let terminal = last
        .get(pair.0 as i64)
        .minimum(&last.get(pair.1 as i64))
        .unsqueeze(0);
    let mut value = Tensor::cat(&[reward.view([h, n, 1]), terminal], 0);
    if cfg.lambda > 0.0 {
        value -= spread(&q) * cfg.lambda;
    }
    let discounts: Vec<f32> = (0..=h).map(|t| gamma.powi(t as i32) as f32).collect();
    let discounts = Tensor::from_slice(&discounts)
        .to_device(value.device())
        .view([h + 1, 1, 1]);
    (value * discounts).sum_dim_intlist(0, false, Kind::Float)
}

/// Two distinct members of a K-member ensemble, uniformly.
pub fn random_pair(k: usize) -> (usize, usize) {
    let p = Tensor::randperm(k as i64, (Kind::Int64, tch::Device::Cpu));
    (p.int64_value(&[0]) as usize, p.int64_value(&[1]) as usize)
}

/// A planner with the previous plan's mean for warm starts.
#[derive(Debug)]
pub struct Planner {
    /// Settings.
    pub cfg: PlannerConfig,
    /// The discount γ its returns are summed with (the losses' one).
    pub discount: f64,
    prev_mean: Option<Tensor>,
}

/// One planning call's result.
#[derive(Debug)]
pub struct Plan {
    /// The action to take: [A], in [−1, 1].
    pub action: Tensor,
    /// The final mean sequence: [H, A].
    pub mean: Tensor,
    /// The final std: [H, A].
    pub std: Tensor,
    /// The elite sequence the action was drawn from: [H, A] (its first row is `action` before
    /// exploration noise), the one `expected` scores.
    pub sequence: Tensor,
    /// What the planner expects of the sequence it took the action from: its score G (predicted
    /// discounted rewards and terminal value, less λ times the ensemble's spread), which the
    /// model report sets against the return the episode obtained.
    pub expected: f64,
}

impl Planner {
    /// A planner with no previous plan, summing returns with `discount`.
    pub fn new(cfg: PlannerConfig, discount: f64) -> Self {
        Planner {
            cfg,
            discount,
            prev_mean: None,
        }
    }

    /// Plans from the latent `z` [1, L] of the current observation. `t0` marks an episode's first
    /// step (no warm start); outside `eval` the action gets exploration noise std[0]·N(0, 1).
    /// Randomness comes from libtorch's generator.
    pub fn plan(&mut self, model: &dyn LatentModel, z: &Tensor, t0: bool, eval: bool) -> Plan {
        let rows = self.cfg.samples + self.cfg.pi_trajectories();
        let _threads = crate::runtime::AllThreads::for_work(rows, model.width());
        tch::no_grad(|| {
            let (c, gamma) = (self.cfg, self.discount);
            let n_pi = c.pi_trajectories();
            let (h, dev) = (c.horizon, z.device());
            let a_dim = model.pi(z).size()[1];
            let f = (Kind::Float, dev);
            // Policy trajectories, sampled once per call.
            let pi_actions = (n_pi > 0).then(|| {
                let mut zp = z.expand([n_pi, z.size()[1]], false).contiguous();
                let mut acts = Vec::new();
                for _ in 0..h {
                    let eps = Tensor::randn([n_pi, a_dim], f);
                    let a = pi_sample(&model.pi(&zp), c.min_std, &eps);
                    zp = model.next(&zp, &a);
                    acts.push(a);
                }
                Tensor::stack(&acts, 0)
            });
            let mut mean = Tensor::zeros([h, a_dim], f);
            if let (false, Some(prev)) = (t0, &self.prev_mean) {
                mean.narrow(0, 0, h - 1).copy_(&prev.narrow(0, 1, h - 1));
            }
            let mut std = Tensor::full([h, a_dim], c.max_std, f);
            let mut last = None;
            for _ in 0..c.iterations {
                let eps = Tensor::randn([h, c.samples, a_dim], f);
                let gauss = (mean.unsqueeze(1) + std.unsqueeze(1) * eps).clamp(-1.0, 1.0);
                let actions = match &pi_actions {
                    Some(p) => Tensor::cat(&[&gauss, p], 1),
                    None => gauss,
                };
                let n = actions.size()[1];
                let terminal_eps = Tensor::randn([n, a_dim], f);
                let pair = random_pair(model.ensemble_size());
                let g = trajectory_value(model, z, &actions, &terminal_eps, pair, &c, gamma)
                    .nan_to_num(0.0, None, None);
                let (elite_g, idx) = g.squeeze_dim(1).topk(c.elites, 0, true, true);
                let elite_a = actions.index_select(1, &idx);
                let max = elite_g.max();
                let s = ((&elite_g - max) * c.temperature).exp();
                let s = &s / s.sum(Kind::Float);
                let w = s.view([1, -1, 1]);
                let new_mean = (&w * &elite_a).sum_dim_intlist(1, false, Kind::Float)
                    / (s.sum(Kind::Float) + 1e-9);
                let new_std = ((&w * (&elite_a - new_mean.unsqueeze(1)).square()).sum_dim_intlist(
                    1,
                    false,
                    Kind::Float,
                ) / (s.sum(Kind::Float) + 1e-9))
                    .sqrt()
                    .clamp(c.min_std, c.max_std);
                mean = &mean * c.momentum + new_mean * (1.0 - c.momentum);
                std = new_std;
                last = Some((elite_a, s, elite_g));
            }
            let (elite_a, s, elite_g) = last.expect("at least one iteration");
            let pick = s.multinomial(1, true).int64_value(&[0]);
            let expected = elite_g.double_value(&[pick]);
            let sequence = elite_a.select(1, pick);
            let mut action = sequence.get(0).copy();
            if !eval {
                action += std.get(0) * Tensor::randn([a_dim], f);
            }
            self.prev_mean = Some(mean.shallow_clone());
            Plan {
                action: action.clamp(-1.0, 1.0),
                mean,
                std,
                sequence,
                expected,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The paper's discount for the xArm tasks.
    const GAMMA: f64 = 0.9;

    /// A toy world: the latent is ignored, the reward is −‖a − a*‖², and the ensemble's members
    /// disagree in proportion to how far a is from the "data" action a_data (so the spread is an
    /// uncertainty that grows away from the data), while agreeing in mean.
    struct Toy {
        best: Tensor,
        data: Tensor,
    }

    impl LatentModel for Toy {
        fn next(&self, z: &Tensor, _a: &Tensor) -> Tensor {
            z.shallow_clone()
        }
        fn reward(&self, _z: &Tensor, a: &Tensor) -> Tensor {
            -(a - &self.best)
                .square()
                .sum_dim_intlist(-1, true, Kind::Float)
        }
        fn q_all(&self, _z: &Tensor, a: &Tensor) -> Tensor {
            let d = (a - &self.data)
                .square()
                .sum_dim_intlist(-1, true, Kind::Float);
            Tensor::stack(
                &[&d * -2.0, &d * -1.0, d.zeros_like(), &d * 1.0, &d * 2.0],
                0,
            )
        }
        fn ensemble_size(&self) -> usize {
            5
        }
        fn pi(&self, z: &Tensor) -> Tensor {
            Tensor::zeros([z.size()[0], 2], (Kind::Float, Device::Cpu))
        }
    }

    fn toy(best: [f32; 2], data: [f32; 2]) -> Toy {
        Toy {
            best: Tensor::from_slice(&best).unsqueeze(0),
            data: Tensor::from_slice(&data).unsqueeze(0),
        }
    }

    #[test]
    fn the_planner_finds_the_better_actions() {
        tch::manual_seed(3);
        let m = toy([0.6, -0.4], [0.6, -0.4]);
        let z = Tensor::zeros([1, 4], (Kind::Float, Device::Cpu));
        let dist = |v: &[f32]| ((v[0] - 0.6).powi(2) + (v[1] + 0.4).powi(2)).sqrt();
        // Six iterations (the paper's) move the mean most of the way from 0 towards a*; the
        // policy trajectories (here all near 0) compete as elites, so it takes more to settle.
        let mut p = Planner::new(
            PlannerConfig {
                lambda: 0.0,
                ..PlannerConfig::paper()
            },
            GAMMA,
        );
        let plan = p.plan(&m, &z, true, true);
        let mu: Vec<f32> = Vec::try_from(plan.mean.get(0)).unwrap();
        assert!(dist(&mu) < 0.5 * dist(&[0.0, 0.0]), "{mu:?}");
        let mut p = Planner::new(
            PlannerConfig {
                lambda: 0.0,
                iterations: 30,
                ..PlannerConfig::paper()
            },
            GAMMA,
        );
        let plan = p.plan(&m, &z, true, true);
        let mu: Vec<f32> = Vec::try_from(plan.mean.get(0)).unwrap();
        assert!(dist(&mu) < 0.1, "{mu:?}");
        // The action is one elite drawn by its weight, so it scatters around the mean.
        let a: Vec<f32> = Vec::try_from(plan.action).unwrap();
        assert!(dist(&a) < 0.35, "{a:?}");

        // Of two known sequences, the one nearer a* scores higher.
        let seqs = Tensor::stack(
            &[
                Tensor::from_slice(&[0.6f32, -0.4]),
                Tensor::from_slice(&[-0.6f32, 0.4]),
            ],
            0,
        )
        .unsqueeze(0)
        .repeat([5, 1, 1]);
        let g = trajectory_value(
            &m,
            &z,
            &seqs,
            &Tensor::zeros([2, 2], (Kind::Float, Device::Cpu)),
            (0, 1),
            &PlannerConfig::paper(),
            GAMMA,
        );
        let g: Vec<f32> = Vec::try_from(g.squeeze_dim(1)).unwrap();
        assert!(g[0] > g[1], "{g:?}");
    }

    #[test]
    fn the_uncertainty_penalty_lowers_actions_far_from_the_data() {
        // The reward prefers (0.8, 0.8); the data sits at (0, 0).
        let m = toy([0.8, 0.8], [0.0, 0.0]);
        let z = Tensor::zeros([1, 4], (Kind::Float, Device::Cpu));
        let near = Tensor::from_slice(&[0.0f32, 0.0]);
        let far = Tensor::from_slice(&[0.8f32, 0.8]);
        let seqs = Tensor::stack(&[near, far], 0)
            .unsqueeze(0)
            .repeat([5, 1, 1]);
        let eps = Tensor::zeros([2, 2], (Kind::Float, Device::Cpu));
        let score = |lambda: f64| -> Vec<f32> {
            let cfg = PlannerConfig {
                lambda,
                ..PlannerConfig::paper()
            };
            Vec::try_from(trajectory_value(&m, &z, &seqs, &eps, (1, 3), &cfg, GAMMA).squeeze_dim(1))
                .unwrap()
        };
        let (g0, g1) = (score(0.0), score(1.0));
        assert_eq!(g0[0], g1[0], "no spread at the data, no penalty");
        assert!(g1[1] < g0[1] - 1.0, "far actions lose: {g0:?} vs {g1:?}");
        assert!(
            g0[1] > g0[0],
            "without the penalty the far, rewarding actions win"
        );
        assert!(g1[0] > g1[1], "with λ = 1 the actions near the data win");

        // And the planner follows: with λ large it stays near the data.
        tch::manual_seed(5);
        let mut p = Planner::new(
            PlannerConfig {
                lambda: 20.0,
                ..PlannerConfig::paper()
            },
            GAMMA,
        );
        let a: Vec<f32> = Vec::try_from(p.plan(&m, &z, true, true).action).unwrap();
        assert!(a[0].abs() < 0.3 && a[1].abs() < 0.3, "{a:?}");
        let mut p = Planner::new(
            PlannerConfig {
                lambda: 0.0,
                ..PlannerConfig::paper()
            },
            GAMMA,
        );
        let a: Vec<f32> = Vec::try_from(p.plan(&m, &z, true, true).action).unwrap();
        assert!(a[0] > 0.6 && a[1] > 0.6, "{a:?}");
    }

    #[test]
    fn batched_scoring_of_a_fused_model_gives_the_faithful_values() {
        tch::manual_seed(9);
        let cfg = crate::model::told::ModelConfig::paper(0, Some(6), 3);
        let (sep, fus) = crate::model::told::tests::faithful_and_fused(cfg);
        assert!(fus.batched_scoring() && !sep.batched_scoring());
        let f = (Kind::Float, Device::Cpu);
        let z = Tensor::rand([1, 50], f);
        let actions = Tensor::rand([5, 64, 3], f) * 2.0 - 1.0;
        let eps = Tensor::randn([64, 3], f);
        for lambda in [0.0, 1.0, 20.0] {
            let c = PlannerConfig {
                lambda,
                ..PlannerConfig::paper()
            };
            let g = trajectory_value(&sep, &z, &actions, &eps, (4, 2), &c, GAMMA);
            let h = trajectory_value(&fus, &z, &actions, &eps, (4, 2), &c, GAMMA);
            assert_eq!(h.size(), [64, 1]);
            let d = (&g - &h).abs().max().double_value(&[]);
            let spread = (g.max() - g.min()).double_value(&[]);
            assert!(spread > 1e-2, "candidates differ ({spread})");
            assert!(d < 1e-4 * spread.max(1.0), "λ {lambda}: {d}");
        }
    }

    #[test]
    fn warm_start_shifts_the_previous_mean() {
        tch::manual_seed(9);
        let m = toy([0.5, 0.5], [0.5, 0.5]);
        let z = Tensor::zeros([1, 4], (Kind::Float, Device::Cpu));
        let mut p = Planner::new(
            PlannerConfig {
                iterations: 1,
                lambda: 0.0,
                momentum: 1.0,
                ..PlannerConfig::paper()
            },
            GAMMA,
        );
        let first = p.plan(&m, &z, true, true).mean;
        // Momentum 1 keeps the initial mean, which for a warm start is the shifted previous one.
        let prev = Tensor::from_slice(&[0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
            .reshape([5, 2]);
        p.prev_mean = Some(prev.shallow_clone());
        let warm = p.plan(&m, &z, false, true).mean;
        assert!(warm
            .narrow(0, 0, 4)
            .allclose(&prev.narrow(0, 1, 4), 1e-6, 1e-6, false));
        assert_eq!(
            warm.get(4).abs().max().double_value(&[]),
            0.0,
            "the last step starts at 0"
        );
        assert_eq!(
            first.abs().max().double_value(&[]),
            0.0,
            "t0 ignores the previous plan"
        );
    }
}
