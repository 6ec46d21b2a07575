//! Adam, written out so its moments can be checkpointed: `tch`'s optimiser keeps them inside
//! libtorch with no way to read or restore them, and a run resumed after a crash must continue
//! exactly where it stopped. The arithmetic is PyTorch's `torch.optim.Adam` (no weight decay, no
//! amsgrad), tested equal to `tch`'s libtorch Adam.

use tch::{Kind, Tensor};

/// Optimisation settings, the `[optim]` section of a configuration as it is written (the
/// paper's values in [`OptimConfig::paper`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    /// Adam's learning rate, both optimisers (3e-4).
    pub lr: f64,
    /// Global gradient-norm clip, both steps (10).
    pub grad_clip: f64,
    /// EMA rate of the target, 1 − Polyak (0.01).
    pub tau: f64,
    /// The target is updated when `step % target_every == 0` (2).
    pub target_every: u64,
    /// Batch size (256).
    pub batch_size: usize,
    /// Rollout horizon H of the losses (5).
    pub horizon: i64,
}

impl OptimConfig {
    /// The xArm values.
    pub fn paper() -> Self {
        OptimConfig {
            lr: 3e-4,
            grad_clip: 10.0,
            tau: 0.01,
            target_every: 2,
            batch_size: 256,
            horizon: 5,
        }
    }
}

/// Adam over a fixed list of parameters.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    /// Learning rate.
    pub lr: f64,
    /// β₁ (0.9).
    pub beta1: f64,
    /// β₂ (0.999).
    pub beta2: f64,
    /// ε (1e-8).
    pub eps: f64,
    /// Steps taken.
    pub steps: u64,
}

impl Adam {
    /// Adam with PyTorch's defaults over `params` (name, variable), e.g. a VarStore's trainable
    /// variables by name.
    pub fn new(params: Vec<(String, Tensor)>, lr: f64) -> Self {
        let zeros = |p: &Tensor| tch::no_grad(|| p.zeros_like());
        Adam {
            m: params.iter().map(|(_, p)| zeros(p)).collect(),
            v: params.iter().map(|(_, p)| zeros(p)).collect(),
            params,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            steps: 0,
        }
    }

    /// The parameters, in order.
    pub fn params(&self) -> impl Iterator<Item = &Tensor> {
        self.params.iter().map(|(_, p)| p)
    }

    /// Clears every parameter's gradient.
    pub fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    /// One step: m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², p ← p − lr/(1−β₁ᵗ) · m / (√v/√(1−β₂ᵗ) + ε).
    /// Parameters without a gradient are left alone (their moments too).
    pub fn step(&mut self) {
        self.steps += 1;
        let t = self.steps as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        tch::no_grad(|| {
            for (((_, p), m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                // In place, as torch's single-tensor Adam: few temporaries, few kernels.
                let _ = m.lerp_(&g, 1.0 - self.beta1);
                let _ = v.g_mul_scalar_(self.beta2);
                let _ = v.addcmul_(&g, &(&g * (1.0 - self.beta2)));
                let mut denom = v.sqrt();
                let _ = denom.g_div_scalar_(bc2.sqrt());
                let _ = denom.g_add_scalar_(self.eps);
                let _ = p.addcdiv_(&(&*m * (-self.lr / bc1)), &denom);
            }
        });
    }

    /// The moments as named tensors (`PREFIX.m.NAME`, `PREFIX.v.NAME`) for a checkpoint.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len() + 1);
        for (((name, _), m), v) in self.params.iter().zip(&self.m).zip(&self.v) {
            out.push((format!("{prefix}.m.{name}"), m.shallow_clone()));
            out.push((format!("{prefix}.v.{name}"), v.shallow_clone()));
        }
        out.push((
            format!("{prefix}.steps"),
            Tensor::from_slice(&[self.steps as i64]),
        ));
        out
    }

    /// Restores moments written by [`Adam::state`]; every one must be there with its shape.
    pub fn load_state(
        &mut self,
        prefix: &str,
        get: &dyn Fn(&str) -> Option<Tensor>,
    ) -> Result<(), String> {
        let steps = get(&format!("{prefix}.steps")).ok_or(format!("{prefix}.steps is missing"))?;
        tch::no_grad(|| {
            for (((name, p), m), v) in self.params.iter().zip(&mut self.m).zip(&mut self.v) {
                for (which, dst) in [("m", &mut *m), ("v", &mut *v)] {
                    let key = format!("{prefix}.{which}.{name}");
                    let src = get(&key).ok_or(format!("{key} is missing"))?;
                    if src.size() != p.size() {
                        return Err(format!(
                            "{key} has shape {:?}, the parameter {:?}",
                            src.size(),
                            p.size()
                        ));
                    }
                    dst.copy_(&src.to_kind(Kind::Float));
                }
            }
            Ok(())
        })?;
        self.steps = steps.int64_value(&[0]) as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::{self, OptimizerConfig};
    use tch::Device;

    #[test]
    fn it_takes_the_same_steps_as_libtorch_adam() {
        tch::manual_seed(5);
        let vs_a = nn::VarStore::new(Device::Cpu);
        let vs_b = nn::VarStore::new(Device::Cpu);
        let w_a = vs_a.root().randn("w", &[4, 3], 0.0, 1.0);
        let w_b = vs_b.root().zeros("w", &[4, 3]);
        tch::no_grad(|| w_b.shallow_clone().copy_(&w_a));
        let mut ours = Adam::new(vec![("w".into(), w_a.shallow_clone())], 1e-2);
        let mut theirs = nn::Adam::default().build(&vs_b, 1e-2).unwrap();
        let x = Tensor::randn([8, 4], (Kind::Float, Device::Cpu));
        for _ in 0..25 {
            ours.zero_grad();
            x.matmul(&w_a).sin().sum(Kind::Float).backward();
            ours.step();
            theirs.zero_grad();
            x.matmul(&w_b).sin().sum(Kind::Float).backward();
            theirs.step();
        }
        let d = (&w_a - &w_b).abs().max().double_value(&[]);
        assert!(d < 1e-6, "max difference {d}");
    }

    #[test]
    fn its_state_round_trips() {
        tch::manual_seed(6);
        let w = Tensor::randn([3], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let mut a = Adam::new(vec![("w".into(), w.shallow_clone())], 1e-3);
        a.zero_grad();
        w.square().sum(Kind::Float).backward();
        a.step();
        let state = a.state("opt");
        let w2 = w.detach().copy().set_requires_grad(true);
        let mut b = Adam::new(vec![("w".into(), w2)], 1e-3);
        b.load_state("opt", &|k| {
            state.iter().find(|(n, _)| n == k).map(|(_, t)| t.copy())
        })
        .unwrap();
        assert_eq!(b.steps, 1);
        assert!(b.m[0].equal(&a.m[0]) && b.v[0].equal(&a.v[0]));
        let e = b.load_state("other", &|_| None).unwrap_err();
        assert!(e.contains("other.steps"), "{e}");
    }
}
