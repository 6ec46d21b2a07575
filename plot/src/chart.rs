//! A line chart: series over one x axis, with optional bands, a legend and axis titles, drawn as
//! SVG. The drawn plot area's pixel bounds come back with the SVG, so a page can put a cursor at
//! any x value without re-deriving the layout.

use plotters::coord::Shift;
use plotters::prelude::*;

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
                for y in ys.into_iter().filter(|y| y.is_finite()) {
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
            None if y1 == y0 => (y0 - 1.0, y1 + 1.0),
            None => (y0, y1),
        };
        // Padding keeps a line at the range's edge (0 % success) off the axis line.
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
            let (xp, yp) = self.draw_on(&root, (x0, x1), (y0, y1))?;
            x_pixels = xp;
            y_pixels = yp;
            root.present().map_err(|e| self.draw_error(e))?;
        }
        Ok(SvgChart {
            svg,
            x_range: (x0, x1),
            x_pixels,
            y_pixels,
        })
    }

    #[allow(clippy::type_complexity)]
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        (x0, x1): (f64, f64),
        (y0, y1): (f64, f64),
    ) -> Result<((i32, i32), (i32, i32)), PlotError> {
        let err = |e: plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>| self.draw_error(e);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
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
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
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
            // Earlier series wider, later ones narrower on top: coinciding lines show as
            // nested stripes, each still on its own values (1 px steps past four series, so
            // the first line of a busy chart is not a bar).
            let rank = (n - 1 - i) as u32;
            let width = if n <= 4 { 1 + 2 * rank } else { 1 + rank };
            let style = ShapeStyle {
                color: colour.to_rgba(),
                filled: false,
                stroke_width: width,
            };
            let mut first = true;
            for run in finite_runs(&s.points) {
                let drawn = chart
                    .draw_series(LineSeries::new(run, style))
                    .map_err(err)?;
                if first {
                    let legend_style = style;
                    drawn.label(&s.name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], legend_style)
                    });
                    first = false;
                }
            }
            // Markers, offset along the line per series so coinciding ones do not hide.
            let finite: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.1.is_finite())
                .collect();
            if !finite.is_empty() {
                let every = finite.len().div_ceil(MARKERS).max(1);
                let offset = (i * every / n.max(1)).min(every - 1);
                let marks = finite.iter().copied().skip(offset).step_by(every);
                let size = 3 + (n - 1 - i).min(3) as i32;
                match i % 3 {
                    0 => chart
                        .draw_series(marks.map(|p| Circle::new(p, size, colour.filled())))
                        .map(|_| ()),
                    1 => chart
                        .draw_series(
                            marks.map(|p| TriangleMarker::new(p, size + 1, colour.filled())),
                        )
                        .map(|_| ()),
                    _ => chart
                        .draw_series(marks.map(|p| Cross::new(p, size + 1, colour.stroke_width(2))))
                        .map(|_| ()),
                }
                .map_err(err)?;
            }
        }
        if self.series.iter().any(|s| !s.name.is_empty()) {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 12))
                .position(SeriesLabelPosition::UpperLeft)
                .draw()
                .map_err(err)?;
        }
        let (left, top) = chart.backend_coord(&(x0, y1));
        let (right, bottom) = chart.backend_coord(&(x1, y0));
        Ok(((left, right), (top, bottom)))
    }
}

/// The runs of consecutive finite points, each drawn as its own line so gaps stay gaps.
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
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
}
