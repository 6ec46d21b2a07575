//! Floating-point work of one update and one planning call, counted from the architecture
//! (multiply-accumulates of every convolution and linear layer, 2 FLOP each), so a measured time
//! can be set against what the hardware can do. Backward passes count twice their forward (the
//! input and the weight gradients); elementwise ops, LayerNorms and the optimiser are left out, as
//! they are a few percent of the matmuls here. [`matmul_peak`] measures the machine's own float32
//! matmul rate on the threads libtorch uses.

use std::time::Instant;

use tch::{Device, Kind, Tensor};

use crate::model::planner::PlannerConfig;
use crate::model::told::ModelConfig;

/// Multiply-accumulates of one image through one camera's encoder.
pub fn image_encoder_macs(cfg: &ModelConfig) -> f64 {
    let c = cfg.arch.num_channels as f64;
    let mut n = cfg.arch.image_size;
    let mut c_in = 3.0;
    let mut macs = 0.0;
    for k in [7i64, 5, 3, 3] {
        n = (n - k) / 2 + 1;
        macs += (n * n) as f64 * c * c_in * (k * k) as f64;
        c_in = c;
    }
    macs + c * (n * n) as f64 * cfg.arch.latent_dim as f64
}

/// MACs of `mlp(in, M, out)` (two hidden layers) per row.
fn mlp(i: i64, m: i64, o: i64) -> f64 {
    (i * m + m * m + m * o) as f64
}

/// MACs of a Q or V network per row.
fn qnet(i: i64, m: i64) -> f64 {
    (i * m + m * m + m) as f64
}

/// FLOP of one update at batch `b` and horizon `h` (encoders online with and without gradient
/// and target, the rollout, the ensemble, V, the targets, and the policy step).
pub fn update_flops(cfg: &ModelConfig, b: i64, h: i64) -> f64 {
    let (l, a, m) = (cfg.arch.latent_dim, cfg.action_dim, cfg.arch.mlp_dim);
    let k = cfg.arch.num_q as f64;
    let (bf, hf) = (b as f64, h as f64);
    let per_image = image_encoder_macs(cfg) * cfg.cameras as f64
        + cfg.state_dim.map_or(0.0, |s| {
            (s * cfg.arch.enc_dim + cfg.arch.enc_dim * l) as f64
        });
    // o_0 forward and backward; o_1..o_H through the online (no grad) and target encoders.
    let encoders = per_image * bf * 3.0 + per_image * bf * hf * 2.0;
    let rows = bf * hf;
    let with_grad = 3.0; // forward + backward
    let heads = rows
        * (with_grad * (mlp(l + a, m, l) + mlp(l + a, m, 1))
            + with_grad * k * qnet(l + a, m)
            + with_grad * qnet(l, m)
            + qnet(l, m) // V for the TD target
            + 2.0 * qnet(l + a, m)); // V's target, two target Qs
    let policy = rows * (2.0 * qnet(l + a, m) + qnet(l, m) + with_grad * mlp(l, m, a));
    2.0 * (encoders + heads + policy)
}

/// FLOP of one planning call (policy trajectories, then per CEM iteration every candidate's
/// H-step rollout with rewards and all K Qs, and the terminal policy action and Qs).
pub fn plan_flops(cfg: &ModelConfig, pc: &PlannerConfig) -> f64 {
    let (l, a, m) = (cfg.arch.latent_dim, cfg.action_dim, cfg.arch.mlp_dim);
    let k = cfg.arch.num_q as f64;
    let h = pc.horizon as f64;
    let dynamics = mlp(l + a, m, l);
    let pi_trajectories = pc.pi_trajectories() as f64 * h * (mlp(l, m, a) + dynamics);
    let candidates = (pc.samples + pc.pi_trajectories()) as f64;
    let q = if pc.lambda > 0.0 { k } else { 2.0 };
    let per_candidate =
        h * (dynamics + mlp(l + a, m, 1) + q * qnet(l + a, m)) + mlp(l, m, a) + k * qnet(l + a, m);
    2.0 * (pi_trajectories + pc.iterations as f64 * candidates * per_candidate)
}

/// This machine's float32 matmul rate in GFLOP/s on `device` with all the threads libtorch may
/// use (the encoders' count under a [`crate::runtime::ThreadSplit`]): the median of several
/// n×n products, n = 1024.
pub fn matmul_peak(device: Device) -> f64 {
    let _threads = crate::runtime::AllThreads::enter();
    let n = 1024i64;
    let x = Tensor::randn([n, n], (Kind::Float, device));
    let y = Tensor::randn([n, n], (Kind::Float, device));
    let out = x.matmul(&y);
    let sync = || {
        if let Device::Cuda(i) = device {
            tch::Cuda::synchronize(i as i64);
        }
    };
    let mut rates = Vec::new();
    for i in 0..12 {
        sync();
        let t = Instant::now();
        let _ = out.matmul_out(&x, &y);
        sync();
        if i >= 2 {
            rates.push(2.0 * (n * n * n) as f64 / t.elapsed().as_secs_f64() / 1e9);
        }
    }
    rates.sort_by(|a, b| a.total_cmp(b));
    rates[rates.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_the_references_estimate_at_the_papers_sizes() {
        // The estimate of docs/learning-algorithm.md §7 for xarm_lift, one 84 px camera: ≈ 16.1 M
        // MAC per image and ≈ 130–140 GFLOP per update at batch 256, horizon 5.
        let cfg = ModelConfig::paper(1, Some(4), 4);
        let per_image = image_encoder_macs(&cfg) / 1e6;
        assert!((per_image - 16.1).abs() < 0.5, "{per_image} M MAC");
        let g = update_flops(&cfg, 256, 5) / 1e9;
        assert!((120.0..150.0).contains(&g), "{g} GFLOP");
        // Planning: 6 iterations of 563 candidates, 5 steps of dynamics, reward and 5 Qs
        // (≈ 2.1 M MAC a step) and the terminal action and Qs: ≈ 12 M MAC a candidate.
        let p = plan_flops(&cfg, &PlannerConfig::paper()) / 1e9;
        assert!((75.0..90.0).contains(&p), "{p} GFLOP");
    }
}
