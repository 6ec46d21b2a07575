//! What can go wrong drawing a chart.

/// A chart that cannot be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Nothing to draw: no series has a finite point.
    #[error("chart {title:?} has no finite points to draw")]
    Empty {
        /// The chart's title.
        title: String,
    },
    /// A series' band does not match its points.
    #[error("chart {title:?}: series {series:?} has {points} points but a band of {band}")]
    BandLength {
        /// The chart's title.
        title: String,
        /// The series.
        series: String,
        /// Its points.
        points: usize,
        /// Its band's entries.
        band: usize,
    },
    /// No font to set a PNG's text in.
    #[error("chart {title:?} cannot be drawn as PNG: no system font among {wanted} (install Debian's fonts-dejavu-core)")]
    NoFont {
        /// The chart's title.
        title: String,
        /// The families looked for.
        wanted: String,
    },
    /// The drawing library failed.
    #[error("chart {title:?} could not be drawn: {why}")]
    Draw {
        /// The chart's title.
        title: String,
        /// The library's message.
        why: String,
    },
}
