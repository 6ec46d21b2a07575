//! A run's charts as files. Each chart is drawn once with `fowm-plot` and written twice: as SVG
//! (`NAME.svg`, which the web application's run page shows and the docs link) and as PNG beside it
//! (`NAME.png`, the same chart rasterised with a system font, for viewers without SVG). Both go
//! through a temporary file and a rename, so a reader never sees half a chart.

use std::path::{Path, PathBuf};

use fowm_plot::{Chart, PlotError};

use crate::error::LearnError;

/// Writes `chart` as `STEM.svg` and `STEM.png`, where `stem` is a path without extension, and
/// returns the SVG's path. A chart with nothing to draw yet (no finite point) removes both files
/// and returns `None`, so a stale chart never outlives its data.
pub fn write_chart(chart: &Chart, stem: &Path) -> Result<Option<PathBuf>, LearnError> {
    let svg_path = stem.with_extension("svg");
    let png_path = stem.with_extension("png");
    let failed = |path: &Path, e: PlotError| LearnError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    };
    let drawn = match chart.svg() {
        Ok(d) => d,
        Err(PlotError::Empty { .. }) => {
            for p in [&svg_path, &png_path] {
                match std::fs::remove_file(p) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => return Err(LearnError::io(p)(e)),
                }
            }
            return Ok(None);
        }
        Err(e) => return Err(failed(&svg_path, e)),
    };
    let png = drawn.png(&chart.title).map_err(|e| failed(&png_path, e))?;
    if let Some(d) = stem.parent() {
        std::fs::create_dir_all(d).map_err(LearnError::io(d))?;
    }
    replace(&svg_path, drawn.svg.as_bytes())?;
    replace(&png_path, &png)?;
    Ok(Some(svg_path))
}

/// Writes `bytes` to `path` through `path.tmp` and a rename.
fn replace(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(LearnError::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(LearnError::io(path))
}

#[cfg(test)]
mod tests {
    use fowm_plot::Series;

    use super::*;

    #[test]
    fn a_chart_is_written_as_svg_and_png_and_an_empty_one_removes_both() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("plots/losses");
        let chart = Chart::new("training losses", "updates", "loss")
            .log_y()
            .with(Series::new("total", vec![(0.0, 1.0), (100.0, 0.05)]));
        let svg = write_chart(&chart, &stem).unwrap().unwrap();
        assert_eq!(svg, dir.path().join("plots/losses.svg"));
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg") && text.contains("training losses"));
        let png = std::fs::read(dir.path().join("plots/losses.png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert!(!dir.path().join("plots/losses.svg.tmp").exists());

        let empty = Chart::new("training losses", "updates", "loss")
            .with(Series::new("total", vec![(0.0, f64::NAN)]));
        assert_eq!(write_chart(&empty, &stem).unwrap(), None);
        assert!(!svg.exists() && !dir.path().join("plots/losses.png").exists());
    }
}
