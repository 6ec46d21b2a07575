//! What a latent knows of the world: a linear read-out (ridge regression) of the detectors'
//! environment state (where the object, the target, the pot are) from the encoding h(o), fitted
//! on some held-out episodes and scored on the others. A world model that plans a grasp has to
//! carry where the object is; an image encoder that does not is one reason its rollouts can
//! promise rewards the arm never gets. The same read-out from the proprioceptive state alone is
//! the baseline: what the latent adds over knowing where the arm is.

use serde::Serialize;
use tch::{Device, Kind, Tensor};

/// The ridge penalty on standardised inputs: small beside the hundreds of observations fitted,
/// there only to keep a latent with collinear dimensions solvable.
pub const RIDGE: f64 = 1e-2;

/// The environment state of a buffer's observations, as the detectors recorded it.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvTargets {
    /// Its variables' names (`object_x_mm`, `object_seen`…).
    pub names: Vec<String>,
    /// `observations × names.len()`, aligned with the buffer's observations.
    pub values: Vec<f32>,
}

/// One variable read out of the latent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReadoutVariable {
    /// The environment-state variable.
    pub name: String,
    /// R² on the scoring episodes of the read-out from the latent (1: exact; 0: no better than
    /// the scoring episodes' mean; below 0: worse).
    pub r2_latent: f64,
    /// Its root mean squared error, in the variable's unit.
    pub rmse_latent: f64,
    /// R² of the same read-out from the proprioceptive state alone (without any environment
    /// state the model takes as input).
    pub r2_state: Option<f64>,
    /// The scoring values' standard deviation: the error of guessing their mean.
    pub std: f64,
}

/// The read-out figure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReadoutFigure {
    /// Episodes fitted on (the held-out episodes at even positions).
    pub fit_episodes: usize,
    /// Episodes scored on (the odd ones).
    pub score_episodes: usize,
    /// Observations used, of both: those where every detector with a `_seen` flag saw its
    /// object.
    pub observations: usize,
    /// One row per variable that is not a `_seen` flag and varies over the scored episodes.
    pub variables: Vec<ReadoutVariable>,
}

/// Ridge regression of `y` [N, D] on `x` [N, F] over the rows `fit`, scored on `score`: per
/// output column (R², RMSE, std of the scored values). Inputs are standardised by the fitting
/// rows' statistics, with an intercept.
pub fn ridge_readout(x: &Tensor, y: &Tensor, fit: &[i64], score: &[i64]) -> Vec<(f64, f64, f64)> {
    tch::no_grad(|| {
        let dev = x.device();
        let x = x.to_kind(Kind::Double);
        let y = y.to_kind(Kind::Double);
        let take =
            |t: &Tensor, rows: &[i64]| t.index_select(0, &Tensor::from_slice(rows).to_device(dev));
        let (xf, yf) = (take(&x, fit), take(&y, fit));
        let (xs, ys) = (take(&x, score), take(&y, score));
        let mean = xf.mean_dim(0, true, Kind::Double);
        let std = xf.std_dim(0, false, true).clamp_min(1e-8);
        let design = |t: &Tensor| {
            let s = (t - &mean) / &std;
            let ones = Tensor::ones([s.size()[0], 1], (Kind::Double, dev));
            Tensor::cat(&[s, ones], 1)
        };
        let (df, ds) = (design(&xf), design(&xs));
        let f = df.size()[1];
        let penalty = Tensor::eye(f, (Kind::Double, dev)) * RIDGE;
        // The intercept is not shrunk.
        let _ = penalty.get(f - 1).get(f - 1).fill_(0.0);
        let w = Tensor::linalg_solve(
            &(df.transpose(0, 1).matmul(&df) + penalty),
            &df.transpose(0, 1).matmul(&yf),
            true,
        );
        let pred = ds.matmul(&w);
        let sse = (&pred - &ys)
            .square()
            .sum_dim_intlist(0, false, Kind::Double);
        let centred = &ys - ys.mean_dim(0, true, Kind::Double);
        let sst = centred.square().sum_dim_intlist(0, false, Kind::Double);
        let n = ys.size()[0] as f64;
        let col = |t: &Tensor| -> Vec<f64> {
            Vec::<f64>::try_from(t.to_device(Device::Cpu)).expect("a double tensor")
        };
        let (sse, sst) = (col(&sse), col(&sst));
        sse.iter()
            .zip(&sst)
            .map(|(&e, &t)| {
                let r2 = if t > 1e-12 { 1.0 - e / t } else { f64::NAN };
                (r2, (e / n).sqrt(), (t / n).sqrt())
            })
            .collect()
    })
}

/// The read-out figure of the latents `z` [observations, L] (and, for the baseline, the
/// proprioceptive states `state` [observations, S]) of a buffer whose episodes start at the
/// observations `episode_starts` (each running to the next one's start), against its
/// environment state `env`. `None` when fewer than 2 episodes, or fewer than 4 observations per
/// side, have every object seen.
pub fn readout(
    z: &Tensor,
    state: Option<&Tensor>,
    episode_starts: &[usize],
    env: &EnvTargets,
) -> Option<ReadoutFigure> {
    let dim = env.names.len();
    let observations = z.size()[0] as usize;
    if dim == 0 || env.values.len() != observations * dim {
        return None;
    }
    let flags: Vec<usize> = (0..dim)
        .filter(|&i| env.names[i].ends_with("_seen"))
        .collect();
    let targets: Vec<usize> = (0..dim).filter(|i| !flags.contains(i)).collect();
    let seen = |obs: usize| flags.iter().all(|&f| env.values[obs * dim + f] >= 0.5);
    let (mut fit, mut score) = (Vec::new(), Vec::new());
    let (mut fit_eps, mut score_eps) = (0, 0);
    for (e, &start) in episode_starts.iter().enumerate() {
        let end = episode_starts.get(e + 1).copied().unwrap_or(observations);
        let rows: Vec<i64> = (start..end)
            .filter(|&o| seen(o))
            .map(|o| o as i64)
            .collect();
        if rows.is_empty() {
            continue;
        }
        if e % 2 == 0 {
            fit.extend(rows);
            fit_eps += 1;
        } else {
            score.extend(rows);
            score_eps += 1;
        }
    }
    if targets.is_empty() || fit.len() < 4 || score.len() < 4 {
        return None;
    }
    let y: Vec<f32> = (0..observations)
        .flat_map(|o| targets.iter().map(move |&t| (o, t)))
        .map(|(o, t)| env.values[o * dim + t])
        .collect();
    let y = Tensor::from_slice(&y)
        .view([observations as i64, targets.len() as i64])
        .to_device(z.device());
    let from_latent = ridge_readout(z, &y, &fit, &score);
    let from_state = state.map(|s| ridge_readout(s, &y, &fit, &score));
    // A constant (the sink, measured once on the rig) has nothing to read out: no R².
    let variables = targets
        .iter()
        .enumerate()
        .filter(|&(j, _)| from_latent[j].0.is_finite())
        .map(|(j, &t)| ReadoutVariable {
            name: env.names[t].clone(),
            r2_latent: from_latent[j].0,
            rmse_latent: from_latent[j].1,
            r2_state: from_state.as_ref().map(|s| s[j].0),
            std: from_latent[j].2,
        })
        .collect();
    Some(ReadoutFigure {
        fit_episodes: fit_eps,
        score_episodes: score_eps,
        observations: fit.len() + score.len(),
        variables,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 6 episodes of 20 observations: an object at (x, y) = (10·e + t, 5·t mod 7), seen except
    /// at each episode's first observation, and a sink that never moves.
    fn world() -> (Vec<usize>, EnvTargets) {
        let names = ["object_x_mm", "object_y_mm", "object_seen", "sink_x_mm"].map(String::from);
        let mut values = Vec::new();
        for e in 0..6 {
            for t in 0..20 {
                values.extend([(10 * e + t) as f32, ((5 * t) % 7) as f32]);
                values.push(if t == 0 { 0.0 } else { 1.0 });
                values.push(250.0);
            }
        }
        let starts = (0..6).map(|e| e * 20).collect();
        (
            starts,
            EnvTargets {
                names: names.to_vec(),
                values,
            },
        )
    }

    #[test]
    fn a_latent_that_holds_the_object_reads_it_out_and_noise_does_not() {
        tch::manual_seed(0);
        let (starts, env) = world();
        let n = 120;
        // A latent mixing both coordinates linearly, plus three noise dimensions.
        let xy = Tensor::from_slice(&env.values).view([n, 4]).narrow(1, 0, 2);
        let mix = Tensor::from_slice(&[1.0f32, 2.0, -0.5, 1.0]).view([2, 2]);
        let noise = Tensor::randn([n, 3], (Kind::Float, Device::Cpu));
        let z = Tensor::cat(&[xy.matmul(&mix), noise.shallow_clone()], 1);
        let f = readout(&z, Some(&noise), &starts, &env).unwrap();
        // The flag is no target, nor the constant sink; the unseen rows are left out: 19 per
        // episode, 3 episodes a side.
        assert_eq!(f.variables.len(), 2);
        assert_eq!(
            (f.fit_episodes, f.score_episodes, f.observations),
            (3, 3, 114)
        );
        for v in &f.variables {
            assert!(v.r2_latent > 0.99 && v.rmse_latent < 0.1 * v.std, "{v:?}");
            // Noise as the "state": nothing to read.
            assert!(v.r2_state.unwrap() < 0.2, "{v:?}");
        }
        assert_eq!(f.variables[0].name, "object_x_mm");
        // A latent of noise alone reads nothing out either.
        let f = readout(&noise, None, &starts, &env).unwrap();
        assert!(f
            .variables
            .iter()
            .all(|v| v.r2_latent < 0.2 && v.r2_state.is_none()));
    }

    #[test]
    fn r2_and_rmse_are_the_textbook_ones() {
        // y = 2x exactly on the fitting rows; scored where y is off by +1 on every row: RMSE 1,
        // R² = 1 − n/Σ(y − ȳ)².
        let x = Tensor::from_slice(&[0.0f32, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0]).view([8, 1]);
        let y = Tensor::from_slice(&[0.0f32, 2.0, 4.0, 6.0, 1.0, 3.0, 5.0, 7.0]).view([8, 1]);
        let out = ridge_readout(&x, &y, &[0, 1, 2, 3], &[4, 5, 6, 7]);
        let (r2, rmse, std) = out[0];
        // Σ(y − ȳ)² over 1, 3, 5, 7 = 20; std = √(20/4).
        assert!((rmse - 1.0).abs() < 1e-2, "{rmse}");
        assert!((r2 - (1.0 - 4.0 / 20.0)).abs() < 1e-2, "{r2}");
        assert!((std - 5f64.sqrt()).abs() < 1e-9, "{std}");
    }

    #[test]
    fn too_few_seen_observations_give_no_figure() {
        let (starts, mut env) = world();
        for v in env.values.chunks_mut(4) {
            v[2] = 0.0;
        }
        let z = Tensor::zeros([120, 2], (Kind::Float, Device::Cpu));
        assert!(readout(&z, None, &starts, &env).is_none());
    }
}
