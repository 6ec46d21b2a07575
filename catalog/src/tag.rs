//! Tags: free labels people put on episodes (`checked`, `blurry`, `demo-day`).

use serde::Serialize;

use crate::backend::Db;
use crate::{params, Catalog, CatalogError, Result};

/// What a tagging call changed.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct TagReport {
    /// Full ids of the episodes touched.
    pub episodes: Vec<String>,
    /// (episode, tag) pairs newly added.
    pub added: usize,
    /// (episode, tag) pairs removed.
    pub removed: usize,
}

/// Checks a tag (or subset or run) name: 1 to 64 characters of letters, digits and `-_.:/+`, so it
/// can be written in a query without quoting.
pub fn check_name(what: &'static str, name: &str) -> Result<()> {
    let why = if name.is_empty() || name.len() > 64 {
        Some("it must be 1 to 64 characters")
    } else if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "-_.:/+".contains(c))
    {
        Some("use letters, digits and - _ . : / + only")
    } else {
        None
    };
    match why {
        Some(why) => Err(CatalogError::BadName {
            what,
            name: name.to_string(),
            why,
        }),
        None => Ok(()),
    }
}

impl Catalog {
    /// Adds and removes tags on the episodes named by id or unique prefix, in one transaction.
    /// Adding a tag already present and removing one that is absent are not errors.
    pub fn tag(&mut self, ids: &[String], add: &[String], remove: &[String]) -> Result<TagReport> {
        for t in add.iter().chain(remove) {
            check_name("tag", t)?;
        }
        let episodes = ids
            .iter()
            .map(|i| self.resolve_id(i))
            .collect::<Result<Vec<_>>>()?;
        self.write(|tx| {
            let mut report = TagReport {
                episodes: episodes.clone(),
                ..Default::default()
            };
            for id in &episodes {
                for t in add {
                    report.added += tx.execute(
                        "INSERT INTO tags (tag, seq) SELECT ?1, seq FROM episodes WHERE id = ?2 \
                         ON CONFLICT DO NOTHING",
                        params![t, id],
                    )? as usize;
                }
                for t in remove {
                    report.removed += tx.execute(
                        "DELETE FROM tags WHERE tag = ?1 AND seq = (SELECT seq FROM episodes WHERE id = ?2)",
                        params![t, id],
                    )? as usize;
                }
            }
            Ok(report)
        })
    }

    /// The tags of the episodes matching `query`, with how many of those episodes carry each,
    /// most used first: a browser's tag counts for the current query.
    pub fn tags_matching(&self, query: &crate::Query) -> Result<Vec<(String, u64)>> {
        let sql = format!(
            "SELECT tag, count(*) FROM tags WHERE seq IN (SELECT seq FROM episodes WHERE {}) \
             GROUP BY tag ORDER BY count(*) DESC, tag",
            query.where_sql(self.conn().dialect())
        );
        self.conn()
            .rows_for_values(&sql, query.params())?
            .iter()
            .map(|r| Ok((r.get(0)?, r.get(1)?)))
            .collect()
    }

    /// Every tag in use with its episode count, most used first.
    pub fn tags(&self) -> Result<Vec<(String, u64)>> {
        self.conn()
            .rows(
                "SELECT tag, count(*) FROM tags GROUP BY tag ORDER BY count(*) DESC, tag",
                &[],
            )?
            .iter()
            .map(|r| Ok((r.get(0)?, r.get(1)?)))
            .collect()
    }
}
