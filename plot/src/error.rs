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
    /// The drawing library failed.
    #[error("chart {title:?} could not be drawn: {why}")]
    Draw {
        /// The chart's title.
        title: String,
        /// The library's message.
        why: String,
    },
}
