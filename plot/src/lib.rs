//! fowm's charts, drawn with `plotters`: line charts of one or more series over a shared x axis,
//! each series optionally with a band (the spread over seeds, the interval a table shows as ±).
//! Charts come out as SVG, whose text the viewer draws with its own fonts, so the same chart
//! reads well in the web application and in the docs, and as PNG ([`raster`]: the same SVG
//! rasterised with a real system font). Series that coincide stay visible without
//! being moved off their values: each is drawn narrower than the one before it, on top of it,
//! with its own marker; and the y range is padded so a line at 0 % does not merge with the axis.

pub mod chart;
pub mod error;
pub mod raster;

pub use chart::{Band, Chart, Series, SvgChart};
pub use error::PlotError;
