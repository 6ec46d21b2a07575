//! Dataset statistics as LeRobot keeps them: per feature min, max, mean, std (population), count
//! and the quantiles q01, q10, q50, q90, q99, per dimension for vectors and per channel (pixel
//! values scaled to [0, 1]) for images. Per-episode statistics are exact; statistics over many
//! episodes are aggregated from them the way LeRobot aggregates (exact min, max, mean and std;
//! count-weighted quantiles), so a dataset grown by new episodes needs only their statistics.

use serde::{Deserialize, Serialize};

/// The quantile levels kept, with their names.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// Statistics of one feature, one entry per dimension (or per colour channel).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Smallest value.
    pub min: Vec<f64>,
    /// Largest value.
    pub max: Vec<f64>,
    /// Mean.
    pub mean: Vec<f64>,
    /// Population standard deviation.
    pub std: Vec<f64>,
    /// Samples (rows, or image frames).
    pub count: u64,
    /// The quantiles of [`QUANTILES`], in that order.
    pub quantiles: [Vec<f64>; 5],
}

/// Linear interpolation between order statistics, as numpy's default `quantile` does; `nth(k)`
/// returns the k-th smallest of `n` values.
fn interpolated(n: u64, q: f64, nth: impl Fn(u64) -> f64) -> f64 {
    let pos = q * (n - 1) as f64;
    let lo = pos.floor() as u64;
    let hi = (lo + 1).min(n - 1);
    let (a, b) = (nth(lo), nth(hi));
    a + (pos - lo as f64) * (b - a)
}

impl Stats {
    /// Exact statistics of `rows` rows of `dim` values each (row-major).
    ///
    /// # Panics
    /// If there are no rows.
    pub fn of_rows(values: &[f64], dim: usize) -> Stats {
        let n = values.len() / dim.max(1);
        assert!(n > 0 && dim > 0, "statistics of nothing");
        let mut s = Stats::empty(dim, n as u64);
        let mut col = Vec::with_capacity(n);
        for d in 0..dim {
            col.clear();
            col.extend(values.iter().skip(d).step_by(dim).copied());
            col.sort_by(f64::total_cmp);
            let mean = col.iter().sum::<f64>() / n as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
            s.min[d] = col[0];
            s.max[d] = col[n - 1];
            s.mean[d] = mean;
            s.std[d] = var.sqrt();
            for (qi, (_, q)) in QUANTILES.iter().enumerate() {
                s.quantiles[qi][d] = interpolated(n as u64, *q, |k| col[k as usize]);
            }
        }
        s
    }

    /// Exact per-channel statistics of `frames` RGB images (packed, 3 bytes per pixel), values
    /// scaled to [0, 1]; `count` is the number of frames.
    ///
    /// # Panics
    /// If there are no frames.
    pub fn of_images(pixels: &[u8], frames: usize) -> Stats {
        assert!(frames > 0 && !pixels.is_empty(), "statistics of no images");
        let mut hist = [[0u64; 256]; 3];
        for p in pixels.chunks_exact(3) {
            hist[0][p[0] as usize] += 1;
            hist[1][p[1] as usize] += 1;
            hist[2][p[2] as usize] += 1;
        }
        Stats::of_histograms(&hist, frames)
    }

    /// The same as [`Stats::of_images`] for frames stored channel-major (CHW, `plane` pixels per
    /// channel), as replay buffers hold them.
    ///
    /// # Panics
    /// If there are no frames.
    pub fn of_chw_images(data: &[u8], frames: usize, plane: usize) -> Stats {
        assert!(frames > 0 && plane > 0, "statistics of no images");
        let mut hist = [[0u64; 256]; 3];
        for frame in data.chunks_exact(3 * plane) {
            for (c, h) in hist.iter_mut().enumerate() {
                for &v in &frame[c * plane..(c + 1) * plane] {
                    h[v as usize] += 1;
                }
            }
        }
        Stats::of_histograms(&hist, frames)
    }

    fn of_histograms(hist: &[[u64; 256]; 3], frames: usize) -> Stats {
        let mut s = Stats::empty(3, frames as u64);
        for (c, h) in hist.iter().enumerate() {
            let n: u64 = h.iter().sum();
            let mean = h
                .iter()
                .enumerate()
                .map(|(v, &k)| v as f64 * k as f64)
                .sum::<f64>()
                / n as f64;
            let var = h
                .iter()
                .enumerate()
                .map(|(v, &k)| (v as f64 - mean).powi(2) * k as f64)
                .sum::<f64>()
                / n as f64;
            let mut cum = [0u64; 256];
            let mut acc = 0;
            for (v, &k) in h.iter().enumerate() {
                acc += k;
                cum[v] = acc;
            }
            let nth = |k: u64| cum.partition_point(|&c| c <= k) as f64;
            s.min[c] = nth(0) / 255.0;
            s.max[c] = nth(n - 1) / 255.0;
            s.mean[c] = mean / 255.0;
            s.std[c] = var.sqrt() / 255.0;
            for (qi, (_, q)) in QUANTILES.iter().enumerate() {
                s.quantiles[qi][c] = interpolated(n, *q, nth) / 255.0;
            }
        }
        s
    }

    fn empty(dim: usize, count: u64) -> Stats {
        let z = vec![0.0; dim];
        Stats {
            min: z.clone(),
            max: z.clone(),
            mean: z.clone(),
            std: z.clone(),
            count,
            quantiles: [z.clone(), z.clone(), z.clone(), z.clone(), z],
        }
    }

    /// Statistics of the union of the parts: min, max, mean and std exactly (pooled variance),
    /// quantiles as count-weighted means of the parts' (LeRobot's approximation), clamped into
    /// [min, max].
    ///
    /// # Panics
    /// If `parts` is empty or the parts differ in dimension.
    pub fn aggregate<'a>(parts: impl IntoIterator<Item = &'a Stats>) -> Stats {
        let parts: Vec<&Stats> = parts.into_iter().collect();
        let dim = parts[0].mean.len();
        assert!(
            parts.iter().all(|p| p.mean.len() == dim),
            "statistics of different shapes"
        );
        let n: u64 = parts.iter().map(|p| p.count).sum();
        let mut s = Stats::empty(dim, n);
        for d in 0..dim {
            let w = |p: &Stats| p.count as f64 / n as f64;
            s.min[d] = parts.iter().map(|p| p.min[d]).fold(f64::INFINITY, f64::min);
            s.max[d] = parts
                .iter()
                .map(|p| p.max[d])
                .fold(f64::NEG_INFINITY, f64::max);
            let mean: f64 = parts.iter().map(|p| w(p) * p.mean[d]).sum();
            let var: f64 = parts
                .iter()
                .map(|p| w(p) * (p.std[d].powi(2) + (p.mean[d] - mean).powi(2)))
                .sum();
            s.mean[d] = mean;
            s.std[d] = var.max(0.0).sqrt();
            for qi in 0..QUANTILES.len() {
                let q: f64 = parts.iter().map(|p| w(p) * p.quantiles[qi][d]).sum();
                s.quantiles[qi][d] = q.clamp(s.min[d], s.max[d]);
            }
        }
        s
    }

    /// Dimensions (or channels).
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// `(name, values)` for every statistic, in LeRobot's order, `count` as one value.
    pub fn named(&self) -> Vec<(&'static str, Vec<f64>)> {
        let mut v = vec![
            ("min", self.min.clone()),
            ("max", self.max.clone()),
            ("mean", self.mean.clone()),
            ("std", self.std.clone()),
            ("count", vec![self.count as f64]),
        ];
        for (qi, (name, _)) in QUANTILES.iter().enumerate() {
            v.push((*name, self.quantiles[qi].clone()));
        }
        v
    }

    /// The stats.json form: `{"min": [...], ...}`, images nested per channel as `[[[r]],[[g]],[[b]]]`;
    /// `count` is an integer and everything else a float, as LeRobot writes them.
    pub fn to_json(&self, image: bool) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        for (name, vals) in self.named() {
            let as_int = name == "count";
            let v: Vec<serde_json::Value> = vals
                .iter()
                .map(|&x| {
                    let x = if as_int {
                        serde_json::json!(x.round() as i64)
                    } else {
                        serde_json::json!(x)
                    };
                    if image && name != "count" {
                        serde_json::json!([[x]])
                    } else {
                        x
                    }
                })
                .collect();
            m.insert(name.to_string(), serde_json::Value::Array(v));
        }
        serde_json::Value::Object(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_match_numpy() {
        // numpy: a = [[1, 10], [2, 20], [3, 30], [10, 40]]; quantile(a, q, axis=0)
        let v = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 10.0, 40.0];
        let s = Stats::of_rows(&v, 2);
        assert_eq!(s.count, 4);
        assert_eq!(s.min, vec![1.0, 10.0]);
        assert_eq!(s.max, vec![10.0, 40.0]);
        assert_eq!(s.mean, vec![4.0, 25.0]);
        assert!((s.std[0] - 3.5355339059327378).abs() < 1e-12);
        assert!((s.quantiles[2][0] - 2.5).abs() < 1e-12); // q50
        assert!((s.quantiles[0][0] - 1.03).abs() < 1e-12); // q01
        assert!((s.quantiles[4][1] - 39.7).abs() < 1e-12); // q99
    }

    #[test]
    fn images_are_per_channel_in_unit_range() {
        // Two 1x2 frames: red channel 0 and 255, green 51 everywhere, blue 0..3.
        let px = [0, 51, 0, 255, 51, 1, 0, 51, 2, 255, 51, 3];
        let s = Stats::of_images(&px, 2);
        assert_eq!(s.count, 2);
        assert_eq!(s.min, vec![0.0, 0.2, 0.0]);
        assert_eq!(s.max, vec![1.0, 0.2, 3.0 / 255.0]);
        assert!((s.mean[0] - 0.5).abs() < 1e-12 && (s.std[0] - 0.5).abs() < 1e-12);
        assert!((s.quantiles[2][2] - 1.5 / 255.0).abs() < 1e-12);
        let j = s.to_json(true);
        assert_eq!(j["mean"].as_array().unwrap().len(), 3);
        assert!(j["mean"][1][0][0].is_f64() && j["count"] == serde_json::json!([2]));
    }

    #[test]
    fn channel_major_frames_give_the_same_statistics() {
        let hwc: Vec<u8> = (0..2 * 4 * 3).map(|i| (i * 37 % 256) as u8).collect();
        let mut chw = Vec::new();
        for f in hwc.chunks_exact(12) {
            for c in 0..3 {
                chw.extend(f.chunks_exact(3).map(|p| p[c]));
            }
        }
        assert_eq!(Stats::of_images(&hwc, 2), Stats::of_chw_images(&chw, 2, 4));
    }

    #[test]
    fn aggregation_is_exact_for_moments() {
        let a = [1.0, 2.0, 3.0];
        let b = [10.0, 20.0];
        let all = [1.0, 2.0, 3.0, 10.0, 20.0];
        let agg = Stats::aggregate([&Stats::of_rows(&a, 1), &Stats::of_rows(&b, 1)]);
        let exact = Stats::of_rows(&all, 1);
        assert_eq!(agg.count, 5);
        assert_eq!((agg.min.clone(), agg.max.clone()), (exact.min, exact.max));
        assert!((agg.mean[0] - exact.mean[0]).abs() < 1e-12);
        assert!((agg.std[0] - exact.std[0]).abs() < 1e-12);
        for q in &agg.quantiles {
            assert!(q[0] >= agg.min[0] && q[0] <= agg.max[0]);
        }
    }
}
