//! 95 % intervals for success rates: Wilson's score interval for one rate (k successes of n
//! episodes, pooled over seeds), and Newcombe's interval for the difference of two rates built
//! from their Wilson intervals (his method 10). Unlike the normal approximation, both stay inside
//! [0, 100] and do not collapse to a point at 0 or n successes, which is where most cells of a
//! few-trial table sit.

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
    }
}
