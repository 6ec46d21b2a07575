//! Pixels to points: the pixels of a colour class in one view, each as a 3-D point in the base
//! frame (from depth) or as a footprint on a horizontal plane (for flat things on the table).

use crate::detect::colour::ColourClass;
use crate::observation::CameraView;
use fowm_camera::calibration::CameraModel;

/// Points (mm, base frame) of the pixels of `class` that have a depth reading and pass `keep`.
pub fn points(
    view: &CameraView,
    class: ColourClass,
    keep: impl Fn([f32; 3]) -> bool,
) -> Vec<[f32; 3]> {
    let Some(depth) = &view.depth else {
        return Vec::new();
    };
    let c = &view.color;
    let mut out = Vec::new();
    for y in 0..c.height {
        for x in 0..c.width {
            if !class.matches(c.rgb(x, y)) {
                continue;
            }
            if let Some(d) = depth.depth_mm(x, y) {
                let p = view.model.point(x, y, d);
                if keep(p) {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// The area-weighted centroid (x, y) and total area (mm²) of the pixels of `class`, placed on the
/// horizontal plane at height `z`.
pub fn on_plane(view: &CameraView, class: ColourClass, z: f32) -> Option<([f32; 2], f32)> {
    let c = &view.color;
    let m: &CameraModel = &view.model;
    let (mut sx, mut sy, mut sa) = (0.0f64, 0.0f64, 0.0f64);
    for y in 0..c.height {
        for x in 0..c.width {
            if !class.matches(c.rgb(x, y)) {
                continue;
            }
            if let Some((p, a)) = m.on_plane(x, y, z) {
                sx += p[0] as f64 * a as f64;
                sy += p[1] as f64 * a as f64;
                sa += a as f64;
            }
        }
    }
    (sa > 0.0).then(|| ([(sx / sa) as f32, (sy / sa) as f32], sa as f32))
}

/// The centre of the vertical cylinder of radius `r` whose surface best fits `pts` (x, y), by
/// Gauss–Newton from `start`. Points on a prism's faces fit it too, to within the gap between the
/// prism's inner and outer radius.
pub fn fit_axis(pts: &[[f32; 3]], r: f32, start: [f32; 2]) -> [f32; 2] {
    let mut c = [start[0] as f64, start[1] as f64];
    for _ in 0..30 {
        // Normal equations of the residuals |p − c| − r.
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in pts {
            let (dx, dy) = (c[0] - p[0] as f64, c[1] - p[1] as f64);
            let d = dx.hypot(dy).max(1e-6);
            let (jx, jy) = (dx / d, dy / d);
            let res = d - r as f64;
            a11 += jx * jx;
            a12 += jx * jy;
            a22 += jy * jy;
            b1 += jx * res;
            b2 += jy * res;
        }
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-9 {
            break;
        }
        let step = [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det];
        c = [c[0] - step[0], c[1] - step[1]];
        if step[0].hypot(step[1]) < 1e-3 {
            break;
        }
    }
    [c[0] as f32, c[1] as f32]
}

/// Points fewer than this are noise, not an object.
pub const MIN_OBJECT_POINTS: usize = 10;

/// The mean of `pts`, when there are enough of them to be an object.
pub fn centroid(pts: &[[f32; 3]]) -> Option<[f32; 3]> {
    if pts.len() < MIN_OBJECT_POINTS {
        return None;
    }
    let n = pts.len() as f32;
    let mut c = [0.0f32; 3];
    for p in pts {
        for (a, b) in c.iter_mut().zip(p) {
            *a += b;
        }
    }
    Some(c.map(|x| x / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_fit_finds_a_half_seen_cylinder() {
        // The half of a circle facing +x, as a camera at +x sees it.
        let pts: Vec<[f32; 3]> = (0..40)
            .map(|i| {
                let a = -1.5 + 3.0 * i as f32 / 39.0;
                [100.0 + 25.0 * a.cos(), -40.0 + 25.0 * a.sin(), 0.0]
            })
            .collect();
        let c = fit_axis(&pts, 25.0, [120.0, -30.0]);
        assert!(
            (c[0] - 100.0).abs() < 0.01 && (c[1] + 40.0).abs() < 0.01,
            "{c:?}"
        );
    }
}
