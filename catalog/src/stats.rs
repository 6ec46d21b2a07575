//! Grouped statistics: counts, success rate, mean return and total duration.

use std::str::FromStr;

use serde::Serialize;

use crate::backend::Db;
use crate::{Catalog, CatalogError, Query, Result};

/// A field to group statistics by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroupKey {
    /// Task name.
    Task,
    /// Episode source.
    Source,
    /// Task variant.
    Variant,
    /// File status.
    Status,
    /// Operator.
    Operator,
    /// Robot.
    Robot,
    /// Run.
    Run,
    /// The station that pushed it (lab catalogs).
    Station,
    /// Success label.
    Success,
}

impl GroupKey {
    /// The default grouping: task × source × variant.
    pub const DEFAULT: [GroupKey; 3] = [GroupKey::Task, GroupKey::Source, GroupKey::Variant];

    const ALL: [(GroupKey, &'static str); 9] = [
        (GroupKey::Task, "task"),
        (GroupKey::Source, "source"),
        (GroupKey::Variant, "variant"),
        (GroupKey::Status, "status"),
        (GroupKey::Operator, "operator"),
        (GroupKey::Robot, "robot"),
        (GroupKey::Run, "run"),
        (GroupKey::Station, "station"),
        (GroupKey::Success, "success"),
    ];

    /// The key's name (also its column).
    pub fn as_str(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .expect("listed")
            .1
    }

    /// Parses a comma-separated list such as `task,source`.
    pub fn parse_list(s: &str) -> Result<Vec<GroupKey>> {
        s.split(',').map(|p| p.trim().parse()).collect()
    }
}

impl FromStr for GroupKey {
    type Err = CatalogError;
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == s)
            .map(|(k, _)| *k)
            .ok_or_else(|| {
                CatalogError::Query(format!(
                    "cannot group by {s:?}; valid keys: {}",
                    Self::ALL.map(|(_, n)| n).join(", ")
                ))
            })
    }
}

/// Statistics of one group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatsRow {
    /// (key, value) per grouping key, in grouping order; `None` where the value is unknown. In
    /// JSON, an object such as `{"task": "reach", "source": "bc"}`.
    #[serde(serialize_with = "group_as_object")]
    pub group: Vec<(String, Option<String>)>,
    /// Episodes in the group.
    pub episodes: u64,
    /// Episodes with a success label.
    pub labelled: u64,
    /// Episodes labelled successful.
    pub successes: u64,
    /// successes / labelled, when any are labelled.
    pub success_rate: Option<f64>,
    /// Mean return over episodes that have one.
    pub mean_return: Option<f64>,
    /// Sum of durations in seconds.
    pub total_duration_s: f64,
}

impl Catalog {
    /// Statistics of the episodes matching `query`, grouped by `by` (in that order), sorted by
    /// group. An empty `by` gives a single total row.
    pub fn stats(&self, query: &Query, by: &[GroupKey]) -> Result<Vec<StatsRow>> {
        let cols: Vec<String> = by
            .iter()
            .map(|k| match k {
                // Text form so every group value reads the same way.
                GroupKey::Success => {
                    "CASE success WHEN 1 THEN 'true' WHEN 0 THEN 'false' END".to_string()
                }
                k => k.as_str().to_string(),
            })
            .collect();
        let select_groups = if cols.is_empty() {
            String::new()
        } else {
            format!("{}, ", cols.join(", "))
        };
        let group_by = if cols.is_empty() {
            String::new()
        } else {
            let pos: Vec<String> = (1..=cols.len()).map(|i| i.to_string()).collect();
            // Unknown values first on both databases (PostgreSQL would put them last).
            let order: Vec<String> = pos.iter().map(|p| format!("{p} NULLS FIRST")).collect();
            format!(" GROUP BY {} ORDER BY {}", pos.join(", "), order.join(", "))
        };
        let sql = format!(
            "SELECT {select_groups}count(*), count(success), coalesce(sum(success), 0), \
             avg(return), coalesce(sum(duration_s), 0.0) FROM episodes WHERE {}{group_by}",
            query.where_sql(self.conn().dialect())
        );
        let n = by.len();
        let rows = self
            .conn()
            .rows_for_values(&sql, query.params())?
            .iter()
            .map(|r| {
                let mut group = Vec::with_capacity(n);
                for (i, k) in by.iter().enumerate() {
                    group.push((k.as_str().to_string(), r.get::<Option<String>>(i)?));
                }
                let episodes: u64 = r.get(n)?;
                let labelled: u64 = r.get(n + 1)?;
                let successes: u64 = r.get(n + 2)?;
                Ok(StatsRow {
                    group,
                    episodes,
                    labelled,
                    successes,
                    success_rate: (labelled > 0).then(|| successes as f64 / labelled as f64),
                    mean_return: r.get(n + 3)?,
                    total_duration_s: r.get(n + 4)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        // An empty catalog still has a total.
        Ok(rows
            .into_iter()
            .filter(|r| r.episodes > 0 || by.is_empty())
            .collect())
    }
}

fn group_as_object<S: serde::Serializer>(
    group: &[(String, Option<String>)],
    s: S,
) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(group.len()))?;
    for (k, v) in group {
        m.serialize_entry(k, v)?;
    }
    m.end()
}
