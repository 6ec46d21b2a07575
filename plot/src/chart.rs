//! A line chart: series over one x axis, with optional bands, a legend and axis titles, drawn as
//! SVG. The drawn plot area's pixel bounds come back with the SVG, so a page can put a cursor at
//! any x value without re-deriving the layout.

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::PlotError;

/// Okabe–Ito colours: distinguishable with the common colour-vision deficiencies.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// An (x, y) range pair: ((x low, x high), (y low, y high)).
type Extents = ((f64, f64), (f64, f64));

/// Markers per series at most: enough to tell coinciding lines apart, few enough not to clutter.
const MARKERS: usize = 12;

/// The spread around a series, one (low, high) per point.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Lower edge, one per point.
    pub lo: Vec<f64>,
    /// Upper edge, one per point.
    pub hi: Vec<f64>,
}

/// One line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Its legend entry.
    pub name: String,
    /// (x, y) points in x order; non-finite y values leave a gap.
    pub points: Vec<(f64, f64)>,
    /// The spread to shade around it, when there is one.
    pub band: Option<Band>,
}

impl Series {
    /// A series with no band.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            name: name.into(),
            points,
            band: None,
        }
    }

    /// The same series with `band` shaded around it.
    pub fn with_band(mut self, band: Band) -> Self {
        self.band = Some(band);
        self
    }
}

/// A chart to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Caption above the plot.
    pub title: String,
    /// Title of the x axis.
    pub x_label: String,
    /// Title of the y axis.
    pub y_label: String,
    /// The lines, drawn in order (each on top of the one before).
    pub series: Vec<Series>,
    /// A fixed y range (such as 0 to 100 for a success rate); otherwise the data's, padded.
    pub y_range: Option<(f64, f64)>,
    /// A fixed x range (charts that share a cursor share it); otherwise the data's.
    pub x_range: Option<(f64, f64)>,
    /// A logarithmic y axis (losses, which fall by decades); points and band edges at or
    /// below zero then leave a gap.
    pub log_y: bool,
    /// The legend's width in pixels (charts stacked on one page line up with the same one);
    /// otherwise room for its longest entry.
    pub legend_width: Option<u32>,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// A drawn chart: the SVG text and where its plot area lies in it.
#[derive(Debug, Clone, PartialEq)]
pub struct SvgChart {
    /// The SVG document.
    pub svg: String,
    /// The x values at the left and right edges of the plot area.
    pub x_range: (f64, f64),
    /// Pixel x of the plot area's left and right edges.
    pub x_pixels: (i32, i32),
    /// Pixel y of the plot area's top and bottom edges.
    pub y_pixels: (i32, i32),
}

impl SvgChart {
    /// The pixel x at which `x` is drawn.
    pub fn pixel_x(&self, x: f64) -> f64 {
        let (a, b) = self.x_range;
        let (p, q) = self.x_pixels;
        if b == a {
            return p as f64;
        }
        p as f64 + (x - a) / (b - a) * (q - p) as f64
    }
}

impl Chart {
    /// An empty chart of 640×320 pixels.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            y_range: None,
            x_range: None,
            log_y: false,
            legend_width: None,
            width: 640,
            height: 320,
        }
    }

    /// The same chart with `series` added.
    pub fn with(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// The same chart at `width`×`height` pixels.
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// The same chart with a fixed x range.
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    /// The same chart with a fixed y range.
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// The same chart with a logarithmic y axis.
    pub fn log_y(mut self) -> Self {
        self.log_y = true;
        self
    }

    /// The same chart with its legend `px` wide (0: no legend).
    pub fn legend_width(mut self, px: u32) -> Self {
        self.legend_width = Some(px);
        self
    }

    /// Whether `y` can be drawn on this chart's y axis.
    fn drawable(&self, y: f64) -> bool {
        y.is_finite() && (!self.log_y || y > 0.0)
    }

    fn draw_error(&self, e: impl std::fmt::Display) -> PlotError {
        PlotError::Draw {
            title: self.title.clone(),
            why: e.to_string(),
        }
    }

    /// The x and y extents of every finite point and band edge.
    fn extents(&self) -> Result<Extents, PlotError> {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for s in &self.series {
            if let Some(b) = &s.band {
                if b.lo.len() != s.points.len() || b.hi.len() != s.points.len() {
                    return Err(PlotError::BandLength {
                        title: self.title.clone(),
                        series: s.name.clone(),
                        points: s.points.len(),
                        band: b.lo.len().min(b.hi.len()),
                    });
                }
            }
            for (i, &(x, y)) in s.points.iter().enumerate() {
                if !x.is_finite() {
                    continue;
                }
                let mut ys = vec![y];
                if let Some(b) = &s.band {
                    ys.extend([b.lo[i], b.hi[i]]);
                }
                for y in ys.into_iter().filter(|&y| self.drawable(y)) {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        if x0 > x1 {
            return Err(PlotError::Empty {
                title: self.title.clone(),
            });
        }
        if let Some((lo, hi)) = self.x_range {
            (x0, x1) = (lo, hi);
        }
        if x1 == x0 {
            x0 -= 0.5;
            x1 += 0.5;
        }
        let (y0, y1) = match self.y_range {
            Some(r) => r,
            None if y1 == y0 && self.log_y => (y0 / 2.0, y1 * 2.0),
            None if y1 == y0 => (y0 - 1.0, y1 + 1.0),
            None => (y0, y1),
        };
        // Padding keeps a line at the range's edge (0 % success) off the axis line; on a log
        // axis it is the same share of the decades shown.
        if self.log_y {
            let pad = (y1 / y0).powf(0.05);
            return Ok(((x0, x1), (y0 / pad, y1 * pad)));
        }
        let pad = (y1 - y0) * 0.05;
        Ok(((x0, x1), (y0 - pad, y1 + pad)))
    }

    /// Draws the chart as SVG.
    pub fn svg(&self) -> Result<SvgChart, PlotError> {
        let ((x0, x1), (y0, y1)) = self.extents()?;
        let mut svg = String::new();
        let (x_pixels, y_pixels);
        {
            let root =
                SVGBackend::with_string(&mut svg, (self.width, self.height)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| self.draw_error(e))?;
            let legend_w = self.legend_px();
            let (plot, legend) = root.split_horizontally(self.width - legend_w);
            let builder = || {
                let mut b = ChartBuilder::on(&plot);
                b.caption(&self.title, ("sans-serif", 16))
                    .margin(8)
                    .x_label_area_size(36)
                    .y_label_area_size(52);
                b
            };
            let (xp, yp) = if self.log_y {
                let mut chart = builder()
                    .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                    .map_err(|e| self.draw_error(e))?;
                self.draw_on(&mut chart, (x0, x1), (y0, y1), &|v: &f64| tick_label(*v))?
            } else {
                let mut chart = builder()
                    .build_cartesian_2d(x0..x1, y0..y1)
                    .map_err(|e| self.draw_error(e))?;
                self.draw_on(&mut chart, (x0, x1), (y0, y1), &|v: &f64| {
                    linear_label(*v, y1 - y0)
                })?
            };
            x_pixels = xp;
            y_pixels = yp;
            if legend_w > 0 {
                self.draw_legend(&legend, yp.0)?;
            }
            root.present().map_err(|e| self.draw_error(e))?;
        }
        Ok(SvgChart {
            svg,
            x_range: (x0, x1),
            x_pixels,
            y_pixels,
        })
    }

    /// The legend's width: none for a single series (the axis title names it), else room for
    /// the longest entry, at most a third of the chart.
    fn legend_px(&self) -> u32 {
        if let Some(px) = self.legend_width {
            return px.min(self.width / 2);
        }
        if self.series.len() < 2 {
            return 0;
        }
        let longest = self
            .series
            .iter()
            .map(|s| self.legend_entry(s).chars().count())
            .max()
            .unwrap_or(0) as u32;
        (40 + 6 * longest).min(self.width / 3)
    }

    /// A series' legend text: its name, saying so when none of its values can be drawn on a
    /// log axis (a loss that is exactly zero), so a series never vanishes unexplained.
    fn legend_entry(&self, s: &Series) -> String {
        let finite = s.points.iter().any(|p| p.1.is_finite());
        let drawn = s.points.iter().any(|p| self.drawable(p.1));
        if self.log_y && finite && !drawn {
            format!("{} (≤ 0, off the axis)", s.name)
        } else {
            s.name.clone()
        }
    }

    /// Draws the legend in `area`, right of the plot, one entry per series from `top`: each
    /// with its line, marker and name, so no entry covers the data.
    fn draw_legend<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        top: i32,
    ) -> Result<(), PlotError> {
        let err = |e: plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>| self.draw_error(e);
        let n = self.series.len();
        let font = ("sans-serif", 12)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Left, VPos::Center));
        for (i, s) in self.series.iter().enumerate() {
            let y = top + 8 + 18 * i as i32;
            let colour = PALETTE[i % PALETTE.len()];
            area.draw(&PathElement::new(vec![(6, y), (30, y)], line_style(i, n)))
                .map_err(err)?;
            draw_marker(area, i, n, (18, y), colour).map_err(err)?;
            let text = Text::new(self.legend_entry(s), (36, y), font.clone());
            area.draw(&text).map_err(err)?;
        }
        Ok(())
    }

    /// Draws the mesh, bands, lines and markers on `chart`, whose y axis is linear or
    /// logarithmic; returns the plot area's pixel bounds.
    #[allow(clippy::type_complexity)]
    fn draw_on<'a, DB: DrawingBackend + 'a, Y>(
        &self,
        chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
        (x0, x1): (f64, f64),
        (y0, y1): (f64, f64),
        y_label: &dyn Fn(&f64) -> String,
    ) -> Result<((i32, i32), (i32, i32)), PlotError>
    where
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let err = |e: plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>| self.draw_error(e);
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .x_label_formatter(&|v| linear_label(*v, x1 - x0))
            .y_label_formatter(y_label)
            .bold_line_style(RGBColor(225, 225, 225))
            .light_line_style(TRANSPARENT)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        let n = self.series.len();
        for (i, s) in self.series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            if let Some(b) = &s.band {
                let upper = s.points.iter().zip(&b.hi).map(|(p, &h)| (p.0, h));
                let lower = s.points.iter().zip(&b.lo).rev().map(|(p, &l)| (p.0, l));
                let outline: Vec<(f64, f64)> = upper
                    .chain(lower)
                    .filter(|&(x, y)| x.is_finite() && self.drawable(y))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        outline,
                        colour.mix(0.18).filled(),
                    )))
                    .map_err(err)?;
            }
        }
        for (i, s) in self.series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let style = line_style(i, n);
            // A run of one point has no line (an SVG polyline needs two points; renderers drop
            // it with a warning): it always gets its marker instead, below.
            let runs = drawable_runs(&s.points, |y| self.drawable(y));
            let (lines, lone): (Vec<_>, Vec<_>) = runs.into_iter().partition(|r| r.len() > 1);
            for run in lines {
                chart
                    .draw_series(LineSeries::new(run, style))
                    .map_err(err)?;
            }
            // Markers, offset along the line per series so coinciding ones do not hide.
            let finite: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && self.drawable(p.1))
                .collect();
            if !finite.is_empty() {
                let every = finite.len().div_ceil(MARKERS).max(1);
                let offset = (i * every / n.max(1)).min(every - 1);
                let mut marks: Vec<(f64, f64)> =
                    finite.iter().copied().skip(offset).step_by(every).collect();
                for p in lone.iter().flatten() {
                    if !marks.contains(p) {
                        marks.push(*p);
                    }
                }
                for p in marks {
                    draw_marker(chart.plotting_area(), i, n, p, colour).map_err(err)?;
                }
            }
        }
        let (left, top) = chart.backend_coord(&(x0, y1));
        let (right, bottom) = chart.backend_coord(&(x1, y0));
        Ok(((left, right), (top, bottom)))
    }
}

/// Series `i` of `n`'s line. Earlier series are wider and later ones narrower on top, so
/// coinciding lines show as nested stripes, each still on its own values (1 px steps past
/// four series, so the first line of a busy chart is not a bar).
fn line_style(i: usize, n: usize) -> ShapeStyle {
    let rank = (n - 1 - i) as u32;
    ShapeStyle {
        color: PALETTE[i % PALETTE.len()].to_rgba(),
        filled: false,
        stroke_width: if n <= 4 { 1 + 2 * rank } else { 1 + rank },
    }
}

/// Draws series `i` of `n`'s marker at `at` in `area`: circle, triangle or cross by series,
/// larger for the earlier (wider) series so a later one's marker sits inside it.
fn draw_marker<DB: DrawingBackend, CT: CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    i: usize,
    n: usize,
    at: CT::From,
    colour: RGBColor,
) -> Result<(), plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>> {
    let size = 3 + (n - 1 - i).min(3) as i32;
    match i % 3 {
        0 => area.draw(&Circle::new(at, size, colour.filled())),
        1 => area.draw(&TriangleMarker::new(at, size + 1, colour.filled())),
        _ => area.draw(&Cross::new(at, size + 1, colour.stroke_width(2))),
    }
}

/// A linear axis's tick label on an axis `span` long: whole numbers without a decimal point
/// (`100`, not `100.0`), a tick a rounding error from zero as `0` (not `-0.0`), other values as
/// plotters prints them.
fn linear_label(v: f64, span: f64) -> String {
    let v = if v.abs() < span * 1e-9 { 0.0 } else { v };
    if v.fract() == 0.0 && v.abs() < 1e9 {
        format!("{v:.0}")
    } else {
        <RangedCoordf64 as ValueFormatter<f64>>::format(&v)
    }
}

/// A log axis's tick label: four significant digits at most, exponent form past 10⁴ or
/// below 10⁻³, so decade ticks read `0.01`, not `0.010000000000000002`.
fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-3..1e4).contains(&a) {
        return format!("{v:.0e}");
    }
    let digits = (3 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The runs of consecutive drawable points, each drawn as its own line so gaps stay gaps.
fn drawable_runs(points: &[(f64, f64)], drawable: impl Fn(f64) -> bool) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && drawable(y) {
            run.push((x, y));
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart() -> Chart {
        Chart::new("success", "trials", "success (%)")
            .with(Series::new(
                "ours",
                vec![(0.0, 0.0), (10.0, 0.0), (20.0, 50.0)],
            ))
            .with(Series::new(
                "TD-MPC",
                vec![(0.0, 0.0), (10.0, 0.0), (20.0, 50.0)],
            ))
            .y_range(0.0, 100.0)
    }

    #[test]
    fn coinciding_series_are_both_drawn_with_distinct_widths() {
        let out = chart().svg().unwrap();
        assert!(out.svg.starts_with("<svg"), "{}", &out.svg[..40]);
        // Both series' strokes are there, the first wider than the second.
        assert!(
            out.svg.contains("stroke-width=\"3\""),
            "first series is 3 px wide"
        );
        assert!(out.svg.contains("stroke-width=\"1\""));
        assert!(
            out.svg.contains("\nours\n") && out.svg.contains("\nTD-MPC\n"),
            "both legend entries"
        );
    }

    #[test]
    fn a_line_at_zero_is_above_the_axis() {
        let out = chart().svg().unwrap();
        let (_top, bottom) = out.y_pixels;
        // The y range is padded: 0 % sits inside the plot area, not on its bottom edge.
        let ((_, _), (y0, y1)) = chart().extents().unwrap();
        assert!(y0 < 0.0 && y1 > 100.0);
        let zero_px = bottom as f64 - (0.0 - y0) / (y1 - y0) * (bottom - out.y_pixels.0) as f64;
        assert!(
            bottom as f64 - zero_px >= 5.0,
            "0 % is drawn {zero_px} px vs axis {bottom}"
        );
    }

    #[test]
    fn cursor_positions_follow_the_plot_area() {
        let out = chart().svg().unwrap();
        let (l, r) = out.x_pixels;
        assert!(l > 0 && r > l && r <= 640);
        assert_eq!(out.pixel_x(0.0), l as f64);
        assert_eq!(out.pixel_x(20.0), r as f64);
        assert!((out.pixel_x(10.0) - (l + r) as f64 / 2.0).abs() < 1.0);
    }

    #[test]
    fn bands_must_match_points_and_empty_charts_are_refused() {
        let bad = Chart::new("t", "x", "y").with(
            Series::new("s", vec![(0.0, 1.0), (1.0, 2.0)]).with_band(Band {
                lo: vec![0.0],
                hi: vec![2.0],
            }),
        );
        assert!(matches!(bad.svg(), Err(PlotError::BandLength { .. })));
        let empty = Chart::new("t", "x", "y").with(Series::new("s", vec![(0.0, f64::NAN)]));
        assert!(matches!(empty.svg(), Err(PlotError::Empty { .. })));
        let banded = Chart::new("t", "x", "y").with(
            Series::new("s", vec![(0.0, 1.0), (1.0, 2.0)]).with_band(Band {
                lo: vec![0.5, 1.5],
                hi: vec![1.5, 2.5],
            }),
        );
        let svg = banded.svg().unwrap().svg;
        assert!(svg.contains("<polygon"), "the band is drawn");
    }

    #[test]
    fn a_log_axis_spans_the_decades_with_readable_ticks_and_skips_zeros() {
        let losses = Chart::new("losses", "updates", "loss")
            .with(Series::new(
                "total",
                vec![(0.0, 1.0), (1.0, 0.1), (2.0, 0.0), (3.0, 0.01)],
            ))
            .log_y();
        let ((_, _), (y0, y1)) = losses.extents().unwrap();
        assert!(y0 > 0.0 && y0 < 0.01 && y1 > 1.0, "{y0}..{y1}");
        let svg = losses.svg().unwrap().svg;
        assert!(!svg.contains("0000000"), "no float noise in tick labels");
        // Decade ticks, labelled plainly and equally spaced.
        let tick_y = |label: &str| -> i32 {
            let at = svg
                .find(&format!(">\n{label}\n</text>"))
                .unwrap_or_else(|| panic!("tick {label} in {svg}"));
            let open = svg[..at].rfind("<text").unwrap();
            let y = &svg[open..at].split("y=\"").nth(1).unwrap();
            y[..y.find('"').unwrap()].parse().unwrap()
        };
        let (a, b, c) = (tick_y("0.01"), tick_y("0.1"), tick_y("1"));
        assert!(a > b && b > c, "{a} {b} {c}");
        assert!(((a - b) - (b - c)).abs() <= 1, "{a} {b} {c}");
        // The zero cannot be drawn on a log axis: the line breaks there, and the 0.1 point does
        // not join the 0.01 one. The 0.01 point is alone, so it is its marker only: one line (a
        // single series has no legend) and no polyline of one point.
        assert_eq!(svg.matches("stroke=\"#0072B2\"").count(), 1, "{svg}");
        assert_eq!(
            svg.matches("<circle").count(),
            3,
            "a marker on each point: {svg}"
        );
        for line in svg.split("<polyline").skip(1) {
            let points = line.split("points=\"").nth(1).unwrap();
            let points = &points[..points.find('"').unwrap()];
            assert!(points.split_whitespace().count() >= 2, "{points}");
        }
    }

    #[test]
    fn the_legend_sits_beside_the_plot_and_names_a_series_the_log_axis_cannot_show() {
        let c = Chart::new("losses", "updates", "loss")
            .log_y()
            .with(Series::new("total", vec![(0.0, 1.0), (1.0, 0.5)]))
            .with(Series::new("reward", vec![(0.0, 0.0), (1.0, 0.0)]));
        let out = c.svg().unwrap();
        assert!(
            out.svg.contains("\nreward (≤ 0, off the axis)\n"),
            "{}",
            out.svg
        );
        // Every legend text starts right of the plot area, so no entry covers the data.
        let (_, right) = out.x_pixels;
        for name in ["total", "reward (≤ 0, off the axis)"] {
            let at = out.svg.find(&format!(">\n{name}\n</text>")).unwrap();
            let open = out.svg[..at].rfind("<text").unwrap();
            let x = &out.svg[open..at].split(" x=\"").nth(1).unwrap();
            let x: i32 = x[..x.find('"').unwrap()].parse().unwrap();
            assert!(x > right, "{name} at x {x}, plot ends at {right}");
        }
    }

    #[test]
    fn a_lone_point_among_many_keeps_its_marker() {
        // 40 points thin the markers to every 4th; the point left alone by gaps at 21 and 23
        // is one of those the thinning would skip.
        let mut points: Vec<(f64, f64)> = (0..40).map(|x| (x as f64, 1.0 + x as f64)).collect();
        points[21].1 = f64::NAN;
        points[23].1 = f64::NAN;
        let svg = Chart::new("t", "x", "y")
            .with(Series::new("s", points.clone()))
            .svg()
            .unwrap()
            .svg;
        let thinned = Chart::new("t", "x", "y")
            .with(Series::new("s", {
                let mut p = points;
                p[22].1 = f64::NAN;
                p
            }))
            .svg()
            .unwrap()
            .svg;
        assert_eq!(
            svg.matches("<circle").count(),
            thinned.matches("<circle").count() + 1,
            "{svg}"
        );
    }

    #[test]
    fn log_tick_labels_are_short() {
        assert_eq!(tick_label(0.010000000000000002), "0.01");
        assert_eq!(tick_label(2.0), "2");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(1e-5), "1e-5");
        assert_eq!(tick_label(30000.0), "3e4");
    }
}
