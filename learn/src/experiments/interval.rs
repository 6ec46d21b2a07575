//! 95 % intervals for success rates: Wilson's score interval for one rate (k successes of n
//! episodes, pooled over seeds), and Newcombe's interval for the difference of two rates built
//! from their Wilson intervals (his method 10). Unlike the normal approximation, both stay inside
//! [0, 100] and do not collapse to a point at 0 or n successes, which is where most cells of a
//! few-trial table sit.
//!
//! Pooling treats every episode as an independent draw, but the episodes of one run share its
//! model: two finetuning runs of one setting can differ by more than their episodes' binomial
//! noise allows. [`RunDifference`] is the check at the level of runs: Welch's interval for the
//! difference of the mean rates over runs, each run one draw, with Student's t quantile at
//! Welch–Satterthwaite's degrees of freedom.

/// The normal quantile of a two-sided 95 % interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A success rate with its 95 % interval, in percent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Rate {
    /// Successes.
    pub successes: usize,
    /// Episodes.
    pub episodes: usize,
    /// successes / episodes, %.
    pub percent: f64,
    /// Wilson's lower bound, %.
    pub lo: f64,
    /// Wilson's upper bound, %.
    pub hi: f64,
}

impl Rate {
    /// `successes` of `episodes` (`None` when there are no episodes).
    pub fn of(successes: usize, episodes: usize) -> Option<Rate> {
        if episodes == 0 || successes > episodes {
            return None;
        }
        let (n, z2) = (episodes as f64, Z95 * Z95);
        let p = successes as f64 / n;
        let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
        let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
        Some(Rate {
            successes,
            episodes,
            percent: 100.0 * p,
            lo: 100.0 * (centre - half).max(0.0),
            hi: 100.0 * (centre + half).min(1.0),
        })
    }
}

/// The difference a − b of two rates, in points, with Newcombe's 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// a − b, points.
    pub delta: f64,
    /// Lower bound, points.
    pub lo: f64,
    /// Upper bound, points.
    pub hi: f64,
}

impl Difference {
    /// a − b.
    pub fn of(a: Rate, b: Rate) -> Difference {
        let delta = a.percent - b.percent;
        Difference {
            delta,
            lo: delta - ((a.percent - a.lo).powi(2) + (b.hi - b.percent).powi(2)).sqrt(),
            hi: delta + ((a.hi - a.percent).powi(2) + (b.percent - b.lo).powi(2)).sqrt(),
        }
    }

    /// Whether a is higher than b beyond the interval (it excludes 0).
    pub fn clears(&self) -> bool {
        self.lo > 0.0
    }

    /// Whether a and b differ beyond the interval, either way (it excludes 0).
    pub fn excludes_zero(&self) -> bool {
        self.lo > 0.0 || self.hi < 0.0
    }
}

/// The difference a − b of two methods' mean success over their runs, in points, with Welch's
/// 95 % interval (clamped to ±100 points): each run's rate is one draw, so the interval widens
/// with the spread between runs, which the episode-level [`Difference`] does not see.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunDifference {
    /// mean(a) − mean(b), points.
    pub delta: f64,
    /// Lower bound, points.
    pub lo: f64,
    /// Upper bound, points.
    pub hi: f64,
    /// Welch–Satterthwaite's degrees of freedom (`inf` when neither side varies).
    pub df: f64,
}

/// One side of a [`RunDifference`]: the mean and the spread of its runs' rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunRates {
    /// Mean rate over the runs, %.
    pub mean: f64,
    /// Their standard deviation with divisor k (the tables' ±), %.
    pub std: f64,
    /// Runs, k.
    pub runs: usize,
}

impl RunDifference {
    /// a − b, or `None` when a side has fewer than 2 runs (one run has no spread to measure).
    pub fn of(a: RunRates, b: RunRates) -> Option<RunDifference> {
        if a.runs < 2 || b.runs < 2 {
            return None;
        }
        // The sample variance of the mean: std² · k/(k − 1), over k.
        let var_of_mean = |r: RunRates| {
            let k = r.runs as f64;
            r.std * r.std * k / (k - 1.0) / k
        };
        let (va, vb) = (var_of_mean(a), var_of_mean(b));
        let delta = a.mean - b.mean;
        let se = (va + vb).sqrt();
        if se == 0.0 {
            return Some(RunDifference {
                delta,
                lo: delta,
                hi: delta,
                df: f64::INFINITY,
            });
        }
        let df =
            (va + vb).powi(2) / (va * va / (a.runs as f64 - 1.0) + vb * vb / (b.runs as f64 - 1.0));
        let half = student_t_975(df) * se;
        // A difference of two rates lies in [−100, 100] points; the t interval does not know.
        Some(RunDifference {
            delta,
            lo: (delta - half).max(-100.0),
            hi: (delta + half).min(100.0),
            df,
        })
    }

    /// Whether a is higher than b beyond the interval.
    pub fn clears(&self) -> bool {
        self.lo > 0.0
    }

    /// Whether a and b differ beyond the interval, either way.
    pub fn excludes_zero(&self) -> bool {
        self.lo > 0.0 || self.hi < 0.0
    }
}

/// Student's t quantile at 0.975 for `df` ≥ 1 degrees of freedom (fractional ones too).
/// Substituting t = √ν·tan θ turns the density into cos^(ν−1) θ on (−π/2, π/2), a smooth
/// integrand, so the CDF is a ratio of two Simpson integrals and the quantile a bisection.
pub fn student_t_975(df: f64) -> f64 {
    if !df.is_finite() {
        return Z95;
    }
    let df = df.max(1.0);
    let kernel = |theta: f64| theta.cos().max(0.0).powf(df - 1.0);
    let simpson = |a: f64, b: f64| {
        let n = 2000;
        let h = (b - a) / n as f64;
        let mut sum = kernel(a) + kernel(b);
        for i in 1..n {
            let w = if i % 2 == 1 { 4.0 } else { 2.0 };
            sum += w * kernel(a + i as f64 * h);
        }
        sum * h / 3.0
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    // The upper half's mass: P(0 < T < t) = ∫₀^θ / ∫₀^(π/2); 0.975 is 0.475 of it.
    let whole = simpson(0.0, half_pi);
    let (mut lo, mut hi) = (0.0, half_pi);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if simpson(0.0, mid) / whole < 0.95 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    df.sqrt() * (0.5 * (lo + hi)).tan()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 0.01
    }

    #[test]
    fn wilson_intervals_match_hand_computed_values() {
        // 0 of 18: [0, z²/(n + z²)] = [0, 3.8415/21.8415] = [0, 17.59] %.
        let r = Rate::of(0, 18).unwrap();
        assert!(r.lo == 0.0 && close(r.hi, 17.59), "{r:?}");
        // 18 of 18 mirrors it.
        let r = Rate::of(18, 18).unwrap();
        assert!(close(r.lo, 82.41) && r.hi == 100.0, "{r:?}");
        // 9 of 18: centre 0.5, half-width 1.96·√(0.25/18 + 3.8415/1296)/(1 + 3.8415/18) = 0.2097.
        let r = Rate::of(9, 18).unwrap();
        assert!(close(r.lo, 29.03) && close(r.hi, 70.97), "{r:?}");
        // 27 of 36 (75 %): [58.93, 86.25] %.
        let r = Rate::of(27, 36).unwrap();
        assert!(close(r.lo, 58.93) && close(r.hi, 86.25), "{r:?}");
        assert_eq!(Rate::of(0, 0), None);
        assert_eq!(Rate::of(3, 2), None);
    }

    #[test]
    fn newcombe_differences_match_hand_computed_values() {
        // 27/36 against 9/36 (Wilson [58.93, 86.25] and [13.75, 41.07]): Δ 50; lower
        // 50 − √((75 − 58.93)² + (41.07 − 25)²) = 27.27, upper 50 + √((86.25 − 75)² + (25 − 13.75)²)
        // = 65.91.
        let a = Rate::of(27, 36).unwrap();
        let b = Rate::of(9, 36).unwrap();
        let d = Difference::of(a, b);
        assert!(close(d.delta, 50.0), "{d:?}");
        assert!(close(d.lo, 27.27) && close(d.hi, 65.91), "{d:?}");
        assert!(d.clears());
        // 10/18 against 8/18 is within noise either way.
        let d = Difference::of(Rate::of(10, 18).unwrap(), Rate::of(8, 18).unwrap());
        assert!(!d.clears() && d.lo < 0.0 && d.hi > 0.0, "{d:?}");
        // Equal rates never clear, even at 0 of 36 each.
        let z = Rate::of(0, 36).unwrap();
        assert!(!Difference::of(z, z).clears());
        // A drop beyond the interval excludes 0 without clearing.
        let d = Difference::of(b, a);
        assert!(!d.clears() && d.excludes_zero(), "{d:?}");
    }

    #[test]
    fn student_t_quantiles_match_the_tables() {
        // t(0.975, ν) from the printed tables; ν = 1 is tan(0.45π) exactly.
        for (df, want) in [
            (1.0, 12.706),
            (2.0, 4.303),
            (3.0, 3.182),
            (4.0, 2.776),
            (10.0, 2.228),
            (30.0, 2.042),
        ] {
            let t = student_t_975(df);
            assert!((t - want).abs() < 0.002, "ν {df}: {t}");
        }
        assert!((student_t_975(f64::INFINITY) - Z95).abs() < 1e-12);
        assert!(student_t_975(3.6) < 3.182 && student_t_975(3.6) > 2.776);
    }

    #[test]
    fn run_differences_match_hand_computed_values() {
        // Runs at 16, 16, 11 of 36 against 9, 11, 7 of 36: means 39.81 and 25.00, sample
        // variances 64.30 and 30.86 (so variances of the means 21.43 and 10.29), se 5.632,
        // Welch's ν = 31.72² / (21.43²/2 + 10.29²/2) = 3.56, t(0.975, 3.56) = 2.917:
        // Δ 14.81 ± 16.43, so [−1.61, +31.24].
        let side = |counts: &[usize]| {
            let rates: Vec<f64> = counts.iter().map(|&c| 100.0 * c as f64 / 36.0).collect();
            let k = rates.len() as f64;
            let mean = rates.iter().sum::<f64>() / k;
            let std = (rates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / k).sqrt();
            RunRates {
                mean,
                std,
                runs: rates.len(),
            }
        };
        let d = RunDifference::of(side(&[16, 16, 11]), side(&[9, 11, 7])).unwrap();
        assert!(close(d.delta, 14.81), "{d:?}");
        assert!((d.df - 3.56).abs() < 0.01, "{d:?}");
        assert!(close(d.lo, -1.61) && close(d.hi, 31.24), "{d:?}");
        assert!(!d.clears() && !d.excludes_zero());
        // Six runs a side, the same spread: it clears.
        let d =
            RunDifference::of(side(&[16, 16, 11, 12, 15, 19]), side(&[9, 11, 7, 2, 7, 4])).unwrap();
        assert!(d.clears(), "{d:?}");
        // One run has no spread to measure; runs that never vary give a point.
        assert_eq!(RunDifference::of(side(&[3]), side(&[1, 2])), None);
        let d = RunDifference::of(side(&[9, 9]), side(&[3, 3])).unwrap();
        assert!(d.lo == d.hi && d.clears(), "{d:?}");
        // No bound beyond a whole rate's difference.
        let d = RunDifference::of(side(&[36, 20]), side(&[0, 0])).unwrap();
        assert!(d.hi == 100.0 && d.lo < 0.0, "{d:?}");
    }
}
