//! Charts as PNG: the chart's own SVG rasterised with resvg, its text set in a real font from
//! the system (DejaVu Sans, from Debian's fonts-dejavu-core, or Liberation Sans). So a PNG is
//! the same chart as the SVG, pixel for pixel where the fonts agree, and never a hand-made
//! bitmap font.

use std::sync::{Arc, OnceLock};

use resvg::usvg::{self, fontdb};

use crate::{PlotError, SvgChart};

/// Sans-serif families looked for, in order of preference.
const SANS: [&str; 3] = ["DejaVu Sans", "Liberation Sans", "Arial"];

/// The system's fonts, loaded once, with `sans-serif` bound to the first of [`SANS`] found.
fn fonts() -> Option<Arc<fontdb::Database>> {
    static DB: OnceLock<Option<Arc<fontdb::Database>>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = fontdb::Database::new();
        db.load_system_fonts();
        let family = SANS.iter().find(|want| {
            db.faces()
                .any(|f| f.families.iter().any(|(name, _)| name == *want))
        })?;
        db.set_sans_serif_family(*family);
        Some(Arc::new(db))
    })
    .clone()
}

impl SvgChart {
    /// The chart as PNG bytes, at the SVG's size.
    pub fn png(&self, title: &str) -> Result<Vec<u8>, PlotError> {
        let fontdb = fonts().ok_or_else(|| PlotError::NoFont {
            title: title.to_string(),
            wanted: SANS.join(", "),
        })?;
        let draw = |why: String| PlotError::Draw {
            title: title.to_string(),
            why,
        };
        let opts = usvg::Options {
            fontdb,
            ..Default::default()
        };
        let tree = usvg::Tree::from_str(&self.svg, &opts).map_err(|e| draw(e.to_string()))?;
        let size = tree.size().to_int_size();
        let mut pixmap =
            resvg::tiny_skia::Pixmap::new(size.width(), size.height()).ok_or_else(|| {
                draw(format!(
                    "a {}×{} image cannot be made",
                    size.width(),
                    size.height()
                ))
            })?;
        resvg::render(
            &tree,
            resvg::tiny_skia::Transform::default(),
            &mut pixmap.as_mut(),
        );
        pixmap.encode_png().map_err(|e| draw(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use crate::{Chart, Series};

    fn decoded(png: &[u8]) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(std::io::Cursor::new(png));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        (info.width, info.height, buf)
    }

    #[test]
    fn the_png_is_the_chart_with_its_text_set_in_a_real_font() {
        let chart = |title: &str| {
            Chart::new(title, "trials", "success (%)")
                .with(Series::new("ours", vec![(0.0, 10.0), (20.0, 60.0)]))
                .y_range(0.0, 100.0)
                .svg()
                .unwrap()
        };
        let with = chart("a title that must show");
        let png = with
            .png("t")
            .expect("a system font (scripts/setup installs fonts-dejavu-core)");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let (w, h, px) = decoded(&png);
        assert_eq!((w, h), (640, 320));
        let (_, _, without) = decoded(&chart("").png("t").unwrap());
        // The title row differs only where text was drawn: a font rendered the glyphs.
        let row_bytes = (w * 4) as usize;
        let top = &px[..row_bytes * 28];
        let top_without = &without[..row_bytes * 28];
        let inked = top
            .chunks(4)
            .zip(top_without.chunks(4))
            .filter(|(a, b)| a != b)
            .count();
        assert!(inked > 200, "only {inked} pixels of title text");
    }
}
