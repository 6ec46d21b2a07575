//! Wall-clock instants as fowm stores them.

use std::fmt;
use std::str::FromStr;

use chrono::{DateTime, NaiveDate, SecondsFormat, Utc};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::SchemaError;

/// A UTC instant with microsecond resolution. Its text form is fixed-width RFC 3339
/// (`2026-01-31T12:00:00.000000Z`), so text comparison equals time comparison: the catalog relies
/// on that for date-range queries. Input may carry any offset; it is converted to UTC.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[serde(try_from = "String", into = "String")]
#[schemars(
    with = "String",
    description = "RFC 3339 date-time, e.g. 2026-01-31T12:00:00Z"
)]
pub struct Timestamp(DateTime<Utc>);

impl Timestamp {
    /// The current time, truncated to microseconds.
    pub fn now() -> Self {
        Self::from_datetime(Utc::now())
    }

    /// Wraps a chrono instant, truncated to microseconds so text and value round-trip.
    pub fn from_datetime(t: DateTime<Utc>) -> Self {
        let micros = t.timestamp_micros();
        Timestamp(DateTime::from_timestamp_micros(micros).expect("in range"))
    }

    /// Microseconds since the Unix epoch.
    pub fn unix_micros(&self) -> i64 {
        self.0.timestamp_micros()
    }

    /// From microseconds since the Unix epoch; `None` if out of chrono's range.
    pub fn from_unix_micros(us: i64) -> Option<Self> {
        DateTime::from_timestamp_micros(us).map(Timestamp)
    }

    /// Seconds from `self` to `later` (negative if `later` is earlier).
    pub fn seconds_until(&self, later: &Timestamp) -> f64 {
        (later.unix_micros() - self.unix_micros()) as f64 / 1e6
    }

    /// Reads a date (`2026-01-31`, meaning its midnight UTC) or an RFC 3339 date-time.
    /// Returns the instant and whether the input was a bare date.
    pub fn parse_date_or_time(s: &str) -> Result<(Self, bool), SchemaError> {
        let t = s.trim();
        if let Ok(d) = NaiveDate::parse_from_str(t, "%Y-%m-%d") {
            let dt = d.and_hms_opt(0, 0, 0).expect("midnight").and_utc();
            return Ok((Timestamp(dt), true));
        }
        DateTime::parse_from_rfc3339(t)
            .map(|dt| (Self::from_datetime(dt.with_timezone(&Utc)), false))
            .map_err(|_| SchemaError::BadTimestamp(s.to_string()))
    }
}

impl FromStr for Timestamp {
    type Err = SchemaError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse_date_or_time(s).map(|(t, _)| t)
    }
}

impl TryFrom<String> for Timestamp {
    type Error = SchemaError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<Timestamp> for String {
    fn from(t: Timestamp) -> String {
        t.to_string()
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0.to_rfc3339_opts(SecondsFormat::Micros, true))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_order_is_time_order() {
        let a: Timestamp = "2026-01-31T23:00:00+02:00".parse().unwrap();
        let b: Timestamp = "2026-01-31T22:00:00Z".parse().unwrap();
        assert_eq!(a.to_string(), "2026-01-31T21:00:00.000000Z");
        assert!(a < b);
        assert!(a.to_string() < b.to_string());
    }

    #[test]
    fn dates_are_midnight_utc() {
        let (t, bare) = Timestamp::parse_date_or_time("2026-01-01").unwrap();
        assert!(bare);
        assert_eq!(t.to_string(), "2026-01-01T00:00:00.000000Z");
        assert!("yesterday".parse::<Timestamp>().is_err());
        assert!("2026-13-01".parse::<Timestamp>().is_err());
    }
}
