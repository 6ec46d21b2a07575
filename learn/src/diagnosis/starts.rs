//! The evaluation episodes by how far their start was: in thirds by the planar distance the arm
//! had to cover (docs/model-report.md), each third's successes, steps and progress per step. A
//! model that fails only in the far third, with less progress per step than before, is too slow
//! for the episode limit rather than lost; one that fails near the goal does not know it.

use serde::Serialize;

/// One evaluation episode, as the starts figure sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartOutcome {
    /// Distance to go at the start, mm.
    pub start_mm: f64,
    /// Distance to go at its last observation, mm.
    pub end_mm: f64,
    /// Whether it succeeded.
    pub success: bool,
    /// Control steps it took.
    pub steps: usize,
}

/// A third of the evaluation episodes, by distance to go at the start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartBand {
    /// The nearest start in it, mm.
    pub nearest_mm: f64,
    /// The farthest, mm.
    pub farthest_mm: f64,
    /// Episodes in it.
    pub episodes: usize,
    /// Those that succeeded.
    pub successes: usize,
    /// Their mean steps, all episodes of the band.
    pub mean_steps: f64,
    /// Mean distance closed per step, (start − end) / steps, mm.
    pub mean_progress_mm: f64,
}

/// The evaluation episodes in thirds by start distance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartsFigure {
    /// The task's episode limit, control steps.
    pub step_limit: u64,
    /// Nearest third first (fewer bands when there are fewer than 3 episodes).
    pub bands: Vec<StartBand>,
    /// Episodes without a distance (a needed object not seen, or no environment state).
    pub unmeasured: usize,
}

/// The starts figure of `episodes` (`None` for an episode without a distance) under a limit of
/// `step_limit` steps. The thirds are as equal as can be; the nearer ones take the remainder.
pub fn starts_figure(episodes: &[Option<StartOutcome>], step_limit: u64) -> StartsFigure {
    let mut known: Vec<StartOutcome> = episodes.iter().flatten().copied().collect();
    known.sort_by(|a, b| a.start_mm.total_cmp(&b.start_mm));
    let n = known.len();
    let k = n.min(3);
    let mut bands = Vec::with_capacity(k);
    let mut from = 0;
    for b in 0..k {
        let size = n / k + usize::from(b < n % k);
        let part = &known[from..from + size];
        from += size;
        let mean = |f: &dyn Fn(&StartOutcome) -> f64| part.iter().map(f).sum::<f64>() / size as f64;
        bands.push(StartBand {
            nearest_mm: part[0].start_mm,
            farthest_mm: part[size - 1].start_mm,
            episodes: size,
            successes: part.iter().filter(|e| e.success).count(),
            mean_steps: mean(&|e| e.steps as f64),
            mean_progress_mm: mean(&|e| (e.start_mm - e.end_mm) / e.steps.max(1) as f64),
        });
    }
    StartsFigure {
        step_limit,
        bands,
        unmeasured: episodes.len() - n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(start_mm: f64, end_mm: f64, success: bool, steps: usize) -> Option<StartOutcome> {
        Some(StartOutcome {
            start_mm,
            end_mm,
            success,
            steps,
        })
    }

    #[test]
    fn thirds_by_start_distance_with_their_successes_steps_and_progress() {
        // Seven episodes, given out of order, and one with no distance. Thirds of 3, 2, 2.
        let f = starts_figure(
            &[
                ep(300.0, 100.0, false, 15),
                ep(50.0, 20.0, true, 2),
                None,
                ep(100.0, 20.0, true, 4),
                ep(250.0, 25.0, true, 10),
                ep(80.0, 20.0, true, 3),
                ep(150.0, 30.0, true, 6),
                ep(200.0, 20.0, true, 9),
            ],
            15,
        );
        assert_eq!(f.unmeasured, 1);
        assert_eq!(f.step_limit, 15);
        let sizes: Vec<usize> = f.bands.iter().map(|b| b.episodes).collect();
        assert_eq!(sizes, [3, 2, 2]);
        let near = &f.bands[0];
        assert_eq!((near.nearest_mm, near.farthest_mm), (50.0, 100.0));
        assert_eq!(near.successes, 3);
        assert!((near.mean_steps - 3.0).abs() < 1e-12);
        // (30/2 + 60/3 + 80/4) / 3 = (15 + 20 + 20) / 3.
        assert!((near.mean_progress_mm - 55.0 / 3.0).abs() < 1e-12);
        let far = &f.bands[2];
        assert_eq!((far.nearest_mm, far.farthest_mm), (250.0, 300.0));
        assert_eq!(far.successes, 1);
        assert!((far.mean_steps - 12.5).abs() < 1e-12);
        // (225/10 + 200/15) / 2.
        assert!((far.mean_progress_mm - (22.5 + 200.0 / 15.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn fewer_than_three_episodes_make_fewer_bands_and_none_make_none() {
        let f = starts_figure(&[ep(10.0, 0.0, true, 1), ep(20.0, 0.0, true, 2)], 15);
        assert_eq!(f.bands.len(), 2);
        let f = starts_figure(&[None, None], 15);
        assert!(f.bands.is_empty());
        assert_eq!(f.unmeasured, 2);
    }
}
