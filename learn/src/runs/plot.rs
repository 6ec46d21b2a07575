//! Line charts as PNG files (losses against updates, evaluation success against updates or
//! trials), drawn here so a run's plots need no plotting stack or system fonts: axes with tick
//! labels, one line per series (its own colour, dash pattern and marker, so coinciding series all
//! show) and a legend, text in a built-in 5×7 pixel font.

use std::path::Path;

use crate::error::LearnError;

const W: usize = 720;
const H: usize = 420;
const LEFT: usize = 70;
const RIGHT: usize = 170;
const TOP: usize = 34;
const BOTTOM: usize = 46;

/// One line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// (x, y) points, in x order; non-finite ones are skipped.
    pub points: Vec<(f64, f64)>,
}

/// A chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Title, above the plot.
    pub title: String,
    /// Under the x axis.
    pub x_label: String,
    /// Beside the y axis.
    pub y_label: String,
    /// Logarithmic y (losses); non-positive values are skipped.
    pub log_y: bool,
    /// Fixed y range (success rates: 0..100), else from the data.
    pub y_range: Option<(f64, f64)>,
    /// The lines.
    pub series: Vec<Series>,
}

const COLOURS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// A dash pattern in pixels along the line.
#[derive(Debug, Clone, Copy)]
struct Dash {
    on: f64,
    off: f64,
    phase: f64,
}

/// Series 0 is solid; later ones are dashed, each with its own pattern and phase, so where
/// two series take the same values (every method at 0 %) the colours alternate along the
/// line instead of the last one drawn hiding the others.
fn dash_for(i: usize) -> Option<Dash> {
    (i > 0).then(|| {
        let k = (i - 1) % 3;
        Dash {
            on: 7.0,
            off: 7.0 + 7.0 * k as f64,
            phase: 7.0 * k as f64,
        }
    })
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A thin solid line (axes, ticks, grid).
    fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
        self.stroke(&[a, b], c, false, None);
    }

    /// Draws a polyline through `pts`, solid or with `dash`'s (on, off, phase) pixel pattern
    /// running on along the whole line, so lines that coincide still each show.
    fn stroke(&mut self, pts: &[(f64, f64)], c: [u8; 3], thick: bool, dash: Option<Dash>) {
        let mut run = 0.0;
        for w in pts.windows(2) {
            let ((x0, y0), (x1, y1)) = (w[0], w[1]);
            let len = (x1 - x0).hypot(y1 - y0);
            let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
            for i in 0..=n {
                let t = i as f64 / n as f64;
                if let Some(d) = dash {
                    if (run + t * len + d.phase).rem_euclid(d.on + d.off) >= d.on {
                        continue;
                    }
                }
                let (x, y) = (
                    (x0 + t * (x1 - x0)).round() as i64,
                    (y0 + t * (y1 - y0)).round() as i64,
                );
                self.set(x, y, c);
                if thick {
                    self.set(x + 1, y, c);
                    self.set(x, y + 1, c);
                }
            }
            run += len;
        }
    }

    /// Draws marker `kind` (plus, cross, square, diamond, cycling) centred on (x, y).
    fn marker(&mut self, x: i64, y: i64, kind: usize, c: [u8; 3]) {
        match kind % 4 {
            0 => {
                for d in -3..=3 {
                    self.set(x + d, y, c);
                    self.set(x, y + d, c);
                }
            }
            1 => {
                for d in -3..=3 {
                    self.set(x + d, y + d, c);
                    self.set(x + d, y - d, c);
                }
            }
            2 => {
                for d in -3..=3 {
                    self.set(x + d, y - 3, c);
                    self.set(x + d, y + 3, c);
                    self.set(x - 3, y + d, c);
                    self.set(x + 3, y + d, c);
                }
            }
            _ => {
                for d in 0..=4 {
                    self.set(x - 4 + d, y - d, c);
                    self.set(x + 4 - d, y - d, c);
                    self.set(x - 4 + d, y + d, c);
                    self.set(x + 4 - d, y + d, c);
                }
            }
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        self.set(x + (k * 6 + col) as i64, y + row as i64, c);
                    }
                }
            }
        }
    }
}

/// Pixels a string takes across.
fn text_width(s: &str) -> i64 {
    s.chars().count() as i64 * 6
}

/// A tick label: few digits, no trailing zeros.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').to_string()
    }
}

/// About five round tick values covering lo..hi.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut v = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while v <= hi + step * 1e-9 {
        out.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
        v += step;
    }
    out
}

impl Chart {
    /// Renders the chart as RGB pixels, `W × H`.
    fn render(&self) -> Vec<u8> {
        let mut c = Canvas {
            px: vec![255; W * H * 3],
        };
        let ty = |y: f64| if self.log_y { y.log10() } else { y };
        let pts: Vec<Vec<(f64, f64)>> = self
            .series
            .iter()
            .map(|s| {
                s.points
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite() && (!self.log_y || *y > 0.0))
                    .map(|(x, y)| (x, ty(y)))
                    .collect()
            })
            .collect();
        let all = pts.iter().flatten();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in all {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if let Some((a, b)) = self.y_range {
            (y0, y1) = (ty(a), ty(b));
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-12 {
            y0 -= 0.5;
            y1 += 0.5;
        }
        let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
        let sx = |x: f64| LEFT as f64 + (x - x0) / (x1 - x0) * pw;
        let sy = |y: f64| TOP as f64 + (1.0 - (y - y0) / (y1 - y0)) * ph;
        let grey = [200, 200, 200];
        let black = [0, 0, 0];
        let yt = if self.log_y {
            (y0.floor() as i64..=y1.ceil() as i64)
                .map(|e| e as f64)
                .filter(|e| *e >= y0 - 1e-9 && *e <= y1 + 1e-9)
                .collect()
        } else {
            ticks(y0, y1)
        };
        for &t in &yt {
            let y = sy(t);
            c.line((LEFT as f64, y), ((W - RIGHT) as f64, y), grey);
            let label = tick_label(if self.log_y { 10f64.powf(t) } else { t });
            c.text(
                LEFT as i64 - 6 - text_width(&label),
                y as i64 - 3,
                &label,
                black,
            );
        }
        for t in ticks(x0, x1) {
            let x = sx(t);
            c.line(
                (x, (H - BOTTOM) as f64),
                (x, (H - BOTTOM + 4) as f64),
                black,
            );
            let label = tick_label(t);
            c.text(
                x as i64 - text_width(&label) / 2,
                (H - BOTTOM + 8) as i64,
                &label,
                black,
            );
        }
        let (l, r, t, b) = (
            LEFT as f64,
            (W - RIGHT) as f64,
            TOP as f64,
            (H - BOTTOM) as f64,
        );
        c.line((l, t), (l, b), black);
        c.line((l, b), (r, b), black);
        c.text(
            (W / 2) as i64 - text_width(&self.title) / 2,
            12,
            &self.title,
            black,
        );
        c.text(
            (LEFT + (W - LEFT - RIGHT) / 2) as i64 - text_width(&self.x_label) / 2,
            (H - 16) as i64,
            &self.x_label,
            black,
        );
        c.text(4, (TOP - 14) as i64, &self.y_label, black);
        for (i, (s, p)) in self.series.iter().zip(&pts).enumerate() {
            let col = COLOURS[i % COLOURS.len()];
            let screen: Vec<(f64, f64)> = p.iter().map(|&(x, y)| (sx(x), sy(y))).collect();
            c.stroke(&screen, col, true, dash_for(i));
            let ly = (TOP + 10 + i * 14) as f64;
            let lx = (W - RIGHT + 12) as f64;
            // The legend's sample starts its dash "on" so even the sparsest pattern shows.
            let sample = dash_for(i).map(|d| Dash { phase: 0.0, ..d });
            c.stroke(&[(lx, ly), (lx + 36.0, ly)], col, true, sample);
            c.marker(lx as i64 + 18, ly as i64, i, col);
            c.text(lx as i64 + 42, ly as i64 - 3, &s.name, black);
        }
        // Markers last, each series its own shape, so coinciding points show every series.
        for (i, p) in pts.iter().enumerate() {
            let col = COLOURS[i % COLOURS.len()];
            for &(x, y) in p {
                c.marker(sx(x) as i64, sy(y) as i64, i, col);
            }
        }
        c.px
    }

    /// Writes the chart as a PNG (through a temporary file, so a reader never sees half).
    pub fn write_png(&self, path: &Path) -> Result<(), LearnError> {
        let px = self.render();
        let mut out = Vec::new();
        {
            let mut e = png::Encoder::new(&mut out, W as u32, H as u32);
            e.set_color(png::ColorType::Rgb);
            e.set_depth(png::BitDepth::Eight);
            let mut w = e.write_header().expect("PNG header into memory");
            w.write_image_data(&px).expect("PNG data into memory");
        }
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(LearnError::io(d))?;
        }
        let tmp = path.with_extension("png.tmp");
        std::fs::write(&tmp, out).map_err(LearnError::io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(LearnError::io(path))
    }
}

/// The 5×7 bitmap of `c` (lower case drawn as upper case; unknown characters as a box).
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        ' ' => [0; 7],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '@' => [0x0E, 0x11, 0x17, 0x15, 0x17, 0x10, 0x0E],
        'λ' => [0x08, 0x04, 0x04, 0x0A, 0x0A, 0x11, 0x11],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A success-rate chart (0..100 %) of `series`.
    fn success_chart(series: Vec<Series>) -> Chart {
        Chart {
            title: "success".into(),
            x_label: "trials".into(),
            y_label: "%".into(),
            log_y: false,
            y_range: Some((0.0, 100.0)),
            series,
        }
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 100.0), vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        let t = ticks(0.013, 0.94);
        assert!(
            t.first().unwrap() >= &0.013 && t.last().unwrap() <= &0.94,
            "{t:?}"
        );
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(2000.0), "2000");
    }

    #[test]
    fn series_with_the_same_values_each_stay_visible() {
        // Every method at 0 % is a real outcome (pick on cpu configs): the plot must still show
        // all of them, not only the last one drawn.
        let flat = |name: &str| Series {
            name: name.into(),
            points: vec![(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)],
        };
        let chart = success_chart(vec![flat("scratch"), flat("+offline"), flat("ours")]);
        let px = chart.render();
        let plot_row = |y: usize| &px[(y * W + LEFT + 20) * 3..(y * W + W - RIGHT - 20) * 3];
        let y0 = H - BOTTOM;
        for (i, col) in COLOURS.iter().take(3).enumerate() {
            let on_line = (y0 - 1..=y0 + 1)
                .flat_map(|y| plot_row(y).chunks_exact(3))
                .filter(|p| p == col)
                .count();
            assert!(
                on_line > 40,
                "series {i}: {on_line} pixels on the shared line"
            );
        }
    }

    #[test]
    fn a_chart_draws_its_lines_in_their_colours() {
        let chart = success_chart(vec![Series {
            name: "ours".into(),
            points: vec![(0.0, 0.0), (10.0, 50.0), (20.0, 100.0)],
        }]);
        let px = chart.render();
        let blue = px.chunks_exact(3).filter(|p| p == &COLOURS[0]).count();
        assert!(blue > 200, "{blue} line pixels");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        chart.write_png(&p).unwrap();
        let d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let r = d.read_info().unwrap();
        assert_eq!((r.info().width, r.info().height), (W as u32, H as u32));
    }
}
