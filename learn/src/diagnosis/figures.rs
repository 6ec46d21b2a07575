//! The statistics of a model report, as pure functions of what the model predicted and what the
//! data says: the reward head's confusion between the task's reward levels, the calibration of a
//! value against the return obtained, and rank correlation (which is what "the ensemble's spread
//! follows the error" means for λ·std(Q): a planner only compares candidates, so only the order
//! of the spreads matters).

use serde::Serialize;

/// The reward head against the true reward, at the task's levels.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RewardFigure {
    /// The task's reward levels, lowest first.
    pub levels: Vec<f32>,
    /// `confusion[i][j]`: transitions whose true reward is level i and whose predicted reward is
    /// nearest level j.
    pub confusion: Vec<Vec<usize>>,
    /// Per true level: transitions, mean predicted reward, mean |predicted − true|.
    pub per_level: Vec<LevelError>,
    /// Share of transitions whose prediction is nearest their true level.
    pub accuracy: f64,
    /// Mean |predicted − true| over all transitions.
    pub mean_abs_error: f64,
}

/// The reward head at one true level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelError {
    /// The level.
    pub level: f32,
    /// Transitions at it.
    pub n: usize,
    /// Their mean predicted reward (NaN when none).
    pub mean_predicted: f64,
    /// Their mean |predicted − true| (NaN when none).
    pub mean_abs_error: f64,
}

/// The index of the level nearest `x` (the lower one on a tie).
pub fn nearest_level(levels: &[f32], x: f64) -> usize {
    let mut best = 0;
    for (i, &l) in levels.iter().enumerate() {
        if (x - l as f64).abs() < (x - levels[best] as f64).abs() {
            best = i;
        }
    }
    best
}

/// The reward figure of `predicted` against `truth` (one per transition) at `levels`.
pub fn reward_figure(levels: &[f32], predicted: &[f64], truth: &[f32]) -> RewardFigure {
    let k = levels.len();
    let mut confusion = vec![vec![0usize; k]; k];
    let mut sum_pred = vec![0.0; k];
    let mut sum_err = vec![0.0; k];
    for (&p, &t) in predicted.iter().zip(truth) {
        let i = nearest_level(levels, t as f64);
        let j = nearest_level(levels, p);
        confusion[i][j] += 1;
        sum_pred[i] += p;
        sum_err[i] += (p - t as f64).abs();
    }
    let n: usize = confusion.iter().flatten().sum();
    let right: usize = (0..k).map(|i| confusion[i][i]).sum();
    let per_level = (0..k)
        .map(|i| {
            let c: usize = confusion[i].iter().sum();
            LevelError {
                level: levels[i],
                n: c,
                mean_predicted: sum_pred[i] / c as f64,
                mean_abs_error: sum_err[i] / c as f64,
            }
        })
        .collect();
    RewardFigure {
        levels: levels.to_vec(),
        confusion,
        per_level,
        accuracy: right as f64 / n as f64,
        mean_abs_error: sum_err.iter().sum::<f64>() / n as f64,
    }
}

/// A value's predictions against the return obtained.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// Pairs compared.
    pub n: usize,
    /// Mean of predicted − obtained: positive is optimism.
    pub bias: f64,
    /// Root mean squared difference.
    pub rmse: f64,
    /// Spearman's rank correlation of predicted and obtained (`None` when either is constant).
    pub spearman: Option<f64>,
    /// Equal-count bins by predicted value, lowest first: what a calibration plot draws.
    pub bins: Vec<CalibrationBin>,
}

/// One bin of a calibration plot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationBin {
    /// Mean predicted value in the bin.
    pub predicted: f64,
    /// Mean obtained return in the bin.
    pub obtained: f64,
    /// Pairs in it.
    pub n: usize,
}

/// The calibration of `predicted` against `obtained`, in `bins` equal-count bins.
pub fn calibration(predicted: &[f64], obtained: &[f64], bins: usize) -> Calibration {
    let n = predicted.len().min(obtained.len());
    let diff: Vec<f64> = (0..n).map(|i| predicted[i] - obtained[i]).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| predicted[a].total_cmp(&predicted[b]));
    let bins = bins.clamp(1, n.max(1));
    let out = (0..bins)
        .filter_map(|b| {
            let part = &order[b * n / bins..(b + 1) * n / bins];
            (!part.is_empty()).then(|| CalibrationBin {
                predicted: part.iter().map(|&i| predicted[i]).sum::<f64>() / part.len() as f64,
                obtained: part.iter().map(|&i| obtained[i]).sum::<f64>() / part.len() as f64,
                n: part.len(),
            })
        })
        .collect();
    Calibration {
        n,
        bias: diff.iter().sum::<f64>() / n as f64,
        rmse: (diff.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt(),
        spearman: spearman(&predicted[..n], &obtained[..n]),
        bins: out,
    }
}

/// Ranks from 1, ties sharing their mean rank.
fn ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && x[order[j + 1]] == x[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Pearson's correlation, `None` when either side is constant or there are under 2 pairs.
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len().min(y.len());
    if n < 2 {
        return None;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (dx, dy) = (x[i] - mx, y[i] - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// Spearman's rank correlation (Pearson's of the tie-averaged ranks).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len().min(y.len());
    pearson(&ranks(&x[..n]), &ranks(&y[..n]))
}

/// Whether the Q ensemble's spread follows the Q error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UncertaintyFigure {
    /// Transitions compared.
    pub n: usize,
    /// Spearman's correlation of std_k Q_k with |mean_k Q_k − return obtained|.
    pub spearman: Option<f64>,
    /// By quintile of spread, lowest first: (mean spread, mean error, transitions).
    pub quintiles: Vec<(f64, f64, usize)>,
}

/// The uncertainty figure of `spread` against `error`.
pub fn uncertainty(spread: &[f64], error: &[f64]) -> UncertaintyFigure {
    let n = spread.len().min(error.len());
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| spread[a].total_cmp(&spread[b]));
    let q = 5.min(n.max(1));
    let quintiles = (0..q)
        .filter_map(|b| {
            let part = &order[b * n / q..(b + 1) * n / q];
            (!part.is_empty()).then(|| {
                let m = |v: &[f64]| part.iter().map(|&i| v[i]).sum::<f64>() / part.len() as f64;
                (m(spread), m(error), part.len())
            })
        })
        .collect();
    UncertaintyFigure {
        n,
        spearman: spearman(&spread[..n], &error[..n]),
        quintiles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_right_reward_head_fills_the_diagonal_and_a_wrong_one_does_not() {
        let levels = [0.0, 0.5, 1.0];
        let truth = [0.0f32, 0.0, 0.5, 1.0, 1.0, 0.5];
        let right: Vec<f64> = truth.iter().map(|&t| t as f64 + 0.1).collect();
        let f = reward_figure(&levels, &right, &truth);
        assert_eq!(
            f.confusion,
            vec![vec![2, 0, 0], vec![0, 2, 0], vec![0, 0, 2]]
        );
        assert_eq!(f.accuracy, 1.0);
        assert!((f.mean_abs_error - 0.1).abs() < 1e-9);
        assert!((f.per_level[1].mean_predicted - 0.6).abs() < 1e-9);
        // A head that always says 0: every non-zero level lands in column 0.
        let f = reward_figure(&levels, &[0.0; 6], &truth);
        assert_eq!(
            f.confusion,
            vec![vec![2, 0, 0], vec![2, 0, 0], vec![2, 0, 0]]
        );
        assert!((f.accuracy - 2.0 / 6.0).abs() < 1e-9);
        // |0.5|·2 + |1|·2 over 6.
        assert!((f.mean_abs_error - 3.0 / 6.0).abs() < 1e-9);
        assert_eq!(f.per_level[2].mean_abs_error, 1.0);
    }

    #[test]
    fn calibration_by_hand() {
        let obtained = [0.0, 1.0, 2.0, 3.0];
        // Optimistic by exactly 1 everywhere: bias 1, rmse 1, ranks agree.
        let c = calibration(&[1.0, 2.0, 3.0, 4.0], &obtained, 2);
        assert_eq!((c.n, c.bias, c.rmse), (4, 1.0, 1.0));
        assert_eq!(c.spearman, Some(1.0));
        assert_eq!(
            c.bins,
            vec![
                CalibrationBin {
                    predicted: 1.5,
                    obtained: 0.5,
                    n: 2
                },
                CalibrationBin {
                    predicted: 3.5,
                    obtained: 2.5,
                    n: 2
                }
            ]
        );
        // Reversed: the order is wrong, whatever the scale.
        let c = calibration(&[30.0, 20.0, 10.0, 0.0], &obtained, 4);
        assert_eq!(c.spearman, Some(-1.0));
        // A constant prediction has no rank information.
        assert_eq!(calibration(&[1.0; 4], &obtained, 2).spearman, None);
    }

    #[test]
    fn spearman_with_ties_by_hand() {
        // x ranks 1, 2.5, 2.5, 4; y ranks 1, 2, 3, 4: Pearson of those.
        let r = spearman(&[1.0, 2.0, 2.0, 3.0], &[10.0, 20.0, 30.0, 40.0]).unwrap();
        // mean 2.5 each; Σdxdy = 2.25+0+0+2.25 = 4.5, Σdx² = 4.5, Σdy² = 5.
        assert!((r - 4.5 / (4.5f64 * 5.0).sqrt()).abs() < 1e-12);
        assert_eq!(spearman(&[1.0], &[2.0]), None);
        // Monotone but not linear: rank correlation 1, Pearson below.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y: Vec<f64> = x.iter().map(|v: &f64| v.powi(4)).collect();
        assert_eq!(spearman(&x, &y), Some(1.0));
        assert!(pearson(&x, &y).unwrap() < 0.99);
    }

    #[test]
    fn a_spread_that_follows_the_error_correlates_and_one_that_does_not_does_not() {
        let error: Vec<f64> = (0..100).map(|i| i as f64 / 10.0).collect();
        let follows: Vec<f64> = error.iter().map(|e| 0.2 * e + 0.01).collect();
        let f = uncertainty(&follows, &error);
        assert_eq!(f.spearman, Some(1.0));
        assert_eq!(f.quintiles.len(), 5);
        assert!(f.quintiles.windows(2).all(|w| w[0].1 < w[1].1));
        // A spread that ignores the error: a fixed pattern unrelated to it.
        let ignores: Vec<f64> = (0..100).map(|i| ((i * 37) % 100) as f64).collect();
        let r = uncertainty(&ignores, &error).spearman.unwrap();
        assert!(r.abs() < 0.2, "{r}");
    }
}
