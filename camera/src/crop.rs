//! Centre-crop and resize: a 640×480 capture becomes the pipeline's square image (224 or 84).
//! The crop is the central `min(w, h)` square; colour is resized with an area filter (every
//! source pixel weighted by how much of it an output pixel covers), depth with nearest neighbour
//! (averaging depths invents surfaces between objects). Intrinsics are shifted by the crop and
//! scaled by the resize, so pixels keep mapping to the same rays.

use crate::calibration::Intrinsics;
use crate::frame::{Frame, PixelFormat};
use crate::source::CameraError;

/// The crop-and-resize recipe from one capture size to one square output size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SquareCrop {
    /// Capture width.
    pub in_width: usize,
    /// Capture height.
    pub in_height: usize,
    /// Output side.
    pub size: usize,
}

impl SquareCrop {
    /// The recipe for `in_width × in_height` → `size × size`.
    pub fn new(in_width: usize, in_height: usize, size: usize) -> Self {
        SquareCrop {
            in_width,
            in_height,
            size,
        }
    }

    /// Side of the central square cut out of the capture.
    pub fn side(&self) -> usize {
        self.in_width.min(self.in_height)
    }

    /// Top-left corner of the cut, in capture pixels.
    pub fn offset(&self) -> (usize, usize) {
        let s = self.side();
        ((self.in_width - s) / 2, (self.in_height - s) / 2)
    }

    /// Output pixels per capture pixel.
    pub fn scale(&self) -> f32 {
        self.size as f32 / self.side() as f32
    }

    /// A human-readable description for channel metadata (`crop 480x480+80+0 -> 224x224`).
    pub fn describe(&self) -> String {
        let (x, y) = self.offset();
        let s = self.side();
        format!(
            "centre crop {s}x{s}+{x}+{y} of {}x{}, resized to {}x{} (colour: area, depth: nearest)",
            self.in_width, self.in_height, self.size, self.size
        )
    }

    /// The intrinsics of the output image.
    pub fn intrinsics(&self, k: &Intrinsics) -> Intrinsics {
        let s = self.scale();
        let (x0, y0) = self.offset();
        Intrinsics {
            fx: k.fx * s,
            fy: k.fy * s,
            ppx: (k.ppx - x0 as f32) * s,
            ppy: (k.ppy - y0 as f32) * s,
            width: self.size,
            height: self.size,
        }
    }

    /// Crops and resizes `frame`, keeping its timing; the output is packed (stride = width × bpp).
    pub fn apply(&self, frame: &Frame) -> Result<Frame, CameraError> {
        let bpp = frame.format.bytes_per_pixel();
        if frame.width != self.in_width || frame.height != self.in_height {
            return Err(CameraError::BadFrame {
                camera: frame.camera.clone(),
                reason: format!(
                    "frame is {}x{}, the crop expects {}x{}",
                    frame.width, frame.height, self.in_width, self.in_height
                ),
            });
        }
        if frame.stride < frame.width * bpp || frame.data.len() < frame.stride * frame.height {
            return Err(CameraError::BadFrame {
                camera: frame.camera.clone(),
                reason: format!(
                    "{} bytes with stride {} cannot hold {}x{} {:?}",
                    frame.data.len(),
                    frame.stride,
                    frame.width,
                    frame.height,
                    frame.format
                ),
            });
        }
        let data = match frame.format {
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => self.area(&frame.data, frame.stride),
            PixelFormat::Z16 => self.nearest(frame),
        };
        Ok(Frame {
            width: self.size,
            height: self.size,
            stride: self.size * bpp,
            data,
            intrinsics: self.intrinsics(&frame.intrinsics),
            ..frame.clone()
        })
    }

    fn nearest(&self, f: &Frame) -> Vec<u8> {
        let (x0, y0) = self.offset();
        let side = self.side();
        let mut out = Vec::with_capacity(self.size * self.size * 2);
        let src = |o: usize| ((o as f64 + 0.5) * side as f64 / self.size as f64) as usize;
        for oy in 0..self.size {
            let row = (y0 + src(oy).min(side - 1)) * f.stride;
            for ox in 0..self.size {
                let i = row + (x0 + src(ox).min(side - 1)) * 2;
                out.extend_from_slice(&f.data[i..i + 2]);
            }
        }
        out
    }

    /// Crops and area-resizes 3-byte pixels (`stride` bytes per row, `in_width` × `in_height`
    /// of them) into a packed `size` × `size` image: how converters bring recorded images to a
    /// training size without a [`Frame`].
    ///
    /// # Panics
    /// If `data` is shorter than `stride * in_height` or `stride < in_width * 3`.
    pub fn resize_rgb(&self, data: &[u8], stride: usize) -> Vec<u8> {
        assert!(stride >= self.in_width * 3 && data.len() >= stride * self.in_height);
        self.area(data, stride)
    }

    /// Separable box filter with fractional edge weights: exact area averaging. The vertical pass
    /// runs first, on whole rows (contiguous, so it vectorises), which leaves only `size` rows for
    /// the horizontal pass.
    fn area(&self, data: &[u8], stride: usize) -> Vec<u8> {
        let (x0, y0) = self.offset();
        let side = self.side();
        let taps = taps(side, self.size);
        let width = side * 3;
        let mut vert = vec![0f32; self.size * width];
        for (acc, t) in vert.chunks_exact_mut(width).zip(&taps) {
            for &(sy, w) in t {
                let src = &data[(y0 + sy) * stride + x0 * 3..][..width];
                for (a, &v) in acc.iter_mut().zip(src) {
                    *a += v as f32 * w;
                }
            }
        }
        let mut out = vec![0u8; self.size * self.size * 3];
        for (row, orow) in vert
            .chunks_exact(width)
            .zip(out.chunks_exact_mut(self.size * 3))
        {
            for (px, t) in orow.chunks_exact_mut(3).zip(&taps) {
                let mut acc = [0f32; 3];
                for &(sx, w) in t {
                    let p = &row[sx * 3..sx * 3 + 3];
                    acc[0] += p[0] * w;
                    acc[1] += p[1] * w;
                    acc[2] += p[2] * w;
                }
                for (o, a) in px.iter_mut().zip(acc) {
                    // Non-negative sums: adding 0.5 and truncating rounds (and is much cheaper).
                    *o = (a + 0.5).min(255.0) as u8;
                }
            }
        }
        out
    }
}

/// For each output index, the source indices it covers and their normalised weights.
fn taps(side: usize, size: usize) -> Vec<Vec<(usize, f32)>> {
    let r = side as f64 / size as f64;
    (0..size)
        .map(|o| {
            let (a, b) = (o as f64 * r, (o + 1) as f64 * r);
            let mut t = Vec::new();
            let mut s = a.floor() as usize;
            while (s as f64) < b && s < side {
                let lo = a.max(s as f64);
                let hi = b.min(s as f64 + 1.0);
                if hi > lo {
                    t.push((s, ((hi - lo) / r) as f32));
                }
                s += 1;
            }
            t
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{StreamKind, TimeDomain};

    fn frame(
        format: PixelFormat,
        w: usize,
        h: usize,
        px: impl Fn(usize, usize) -> Vec<u8>,
    ) -> Frame {
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                data.extend(px(x, y));
            }
        }
        Frame {
            camera: "front".into(),
            kind: if format == PixelFormat::Z16 {
                StreamKind::Depth
            } else {
                StreamKind::Color
            },
            format,
            width: w,
            height: h,
            stride: w * format.bytes_per_pixel(),
            data,
            frame_number: 7,
            device_time_ms: 1.0,
            domain: TimeDomain::GlobalTime,
            host_time_ns: 2,
            intrinsics: Intrinsics {
                fx: 600.0,
                fy: 600.0,
                ppx: 320.0,
                ppy: 240.0,
                width: w,
                height: h,
            },
            depth_units: 0.001,
        }
    }

    #[test]
    fn intrinsics_follow_the_crop() {
        let c = SquareCrop::new(640, 480, 224);
        assert_eq!(c.offset(), (80, 0));
        let k = c.intrinsics(&frame(PixelFormat::Rgb8, 1, 1, |_, _| vec![0; 3]).intrinsics);
        let s = 224.0 / 480.0;
        assert!((k.fx - 600.0 * s).abs() < 1e-3);
        assert!(
            (k.ppx - 240.0 * s).abs() < 1e-3,
            "principal point stays central"
        );
        assert!((k.ppy - 240.0 * s).abs() < 1e-3);
    }

    #[test]
    fn area_filter_keeps_flat_colour_and_averages_stripes() {
        let c = SquareCrop::new(640, 480, 224);
        let flat = c
            .apply(&frame(PixelFormat::Rgb8, 640, 480, |_, _| {
                vec![10, 200, 30]
            }))
            .unwrap();
        assert!(flat.data.chunks(3).all(|p| p == [10, 200, 30]));
        assert_eq!((flat.width, flat.height, flat.stride), (224, 224, 672));
        assert_eq!(flat.frame_number, 7, "timing is kept");
        // Columns outside the crop are never read: paint them white and the output stays black.
        let framed = c
            .apply(&frame(PixelFormat::Rgb8, 640, 480, |x, _| {
                if (80..560).contains(&x) {
                    vec![0; 3]
                } else {
                    vec![255; 3]
                }
            }))
            .unwrap();
        assert!(framed.data.iter().all(|&v| v == 0));
        // 1-pixel stripes average to the mean at a non-integer ratio.
        let stripes = SquareCrop::new(480, 480, 240)
            .apply(&frame(PixelFormat::Rgb8, 480, 480, |x, _| {
                vec![if x % 2 == 0 { 0 } else { 200 }; 3]
            }))
            .unwrap();
        assert!(stripes.data.iter().all(|&v| v == 100));
    }

    #[test]
    fn depth_is_nearest_never_blended() {
        let c = SquareCrop::new(640, 480, 84);
        let f = frame(PixelFormat::Z16, 640, 480, |x, _| {
            (if x < 320 { 500u16 } else { 900 }).to_le_bytes().to_vec()
        });
        let out = c.apply(&f).unwrap();
        for y in 0..84 {
            for x in 0..84 {
                let d = out.depth_raw(x, y);
                assert!(d == 500 || d == 900, "{d} is a blend");
                assert_eq!(d == 500, x < 42);
            }
        }
    }

    #[test]
    fn wrong_sizes_are_errors() {
        let c = SquareCrop::new(640, 480, 224);
        let small = frame(PixelFormat::Rgb8, 320, 240, |_, _| vec![0; 3]);
        assert!(matches!(c.apply(&small), Err(CameraError::BadFrame { .. })));
        let mut short = frame(PixelFormat::Rgb8, 640, 480, |_, _| vec![0; 3]);
        short.data.truncate(1000);
        assert!(matches!(c.apply(&short), Err(CameraError::BadFrame { .. })));
    }
}
