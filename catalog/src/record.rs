//! Episodes as the catalog returns them.

use serde::Serialize;

use fowm_schemas::EpisodeMeta;

use crate::backend::{Db, Row};
use crate::{params, CatalogError, Result};

/// One line of a listing: the fields people filter and sort by.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeRow {
    /// Episode id.
    pub id: String,
    /// Task name.
    pub task: String,
    /// Where the actions came from.
    pub source: String,
    /// Task variant.
    pub variant: String,
    /// File status.
    pub status: String,
    /// Task achieved; `None` when unknown.
    pub success: Option<bool>,
    /// Sum of rewards, when known.
    #[serde(rename = "return")]
    pub return_: Option<f64>,
    /// Control steps.
    pub length: u64,
    /// Seconds.
    pub duration_s: f64,
    /// First step (RFC 3339).
    pub started_at: String,
    /// Operator, when recorded.
    pub operator: Option<String>,
    /// Run the episode belongs to.
    pub run: Option<String>,
    /// The episode file as stored (relative to the episodes folder when inside it).
    pub file: String,
}

impl EpisodeRow {
    /// The `SELECT` list matching [`EpisodeRow::from_row`].
    pub(crate) const COLUMNS: &'static str = "id, task, source, variant, status, success, return, \
         length, duration_s, started_at, operator, run, file";

    pub(crate) fn from_row(r: &Row) -> Result<Self> {
        Ok(EpisodeRow {
            id: r.get(0)?,
            task: r.get(1)?,
            source: r.get(2)?,
            variant: r.get(3)?,
            status: r.get(4)?,
            success: r.get::<Option<bool>>(5)?,
            return_: r.get(6)?,
            length: r.get(7)?,
            duration_s: r.get(8)?,
            started_at: r.get(9)?,
            operator: r.get(10)?,
            run: r.get(11)?,
            file: r.get(12)?,
        })
    }
}

/// Everything the catalog knows about one episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// The metadata as catalogued (id assigned, file path as stored, hash filled in).
    pub meta: EpisodeMeta,
    /// Tags, sorted.
    pub tags: Vec<String>,
    /// Names of the subsets that contain it, sorted.
    pub subsets: Vec<String>,
    /// When the row was last written (RFC 3339).
    pub added_at: String,
    /// The station that pushed it, in a lab's catalog.
    pub station: Option<String>,
}

/// Parses a stored `meta_json` column, naming the episode if it is damaged.
pub(crate) fn parse_meta(id: &str, json: &str) -> Result<EpisodeMeta> {
    serde_json::from_str(json).map_err(|e| CatalogError::Meta {
        origin: format!("catalogued episode {id}"),
        source: fowm_schemas::SchemaError::Invalid(format!("stored metadata unreadable: {e}")),
    })
}

impl crate::Catalog {
    /// Episodes matching `query`, oldest first (ties by id), at most `limit` of them.
    pub fn query(&self, query: &crate::Query, limit: Option<usize>) -> Result<Vec<EpisodeRow>> {
        let mut sql = format!(
            "SELECT {} FROM episodes WHERE {} ORDER BY started_at, id",
            EpisodeRow::COLUMNS,
            query.where_sql(self.conn().dialect())
        );
        if let Some(n) = limit {
            sql.push_str(&format!(" LIMIT {n}"));
        }
        self.conn()
            .rows_for_values(&sql, query.params())?
            .iter()
            .map(EpisodeRow::from_row)
            .collect()
    }

    /// Ids of the episodes matching `query`, in the same order as [`Catalog::query`]: what
    /// converters and scripts read. The common filters are answered from covering indexes.
    pub fn query_ids(&self, query: &crate::Query) -> Result<Vec<String>> {
        let sql = format!(
            "SELECT id FROM episodes WHERE {} ORDER BY started_at, id",
            query.where_sql(self.conn().dialect())
        );
        self.conn()
            .rows_for_values(&sql, query.params())?
            .iter()
            .map(|r| r.get(0))
            .collect()
    }

    /// Number of episodes matching `query`.
    pub fn count(&self, query: &crate::Query) -> Result<u64> {
        let sql = format!(
            "SELECT count(*) FROM episodes WHERE {}",
            query.where_sql(self.conn().dialect())
        );
        match self.conn().rows_for_values(&sql, query.params())?.first() {
            Some(r) => r.get(0),
            None => Err(CatalogError::Value(format!("no count from {sql:?}"))),
        }
    }

    /// The full id of the one episode whose id is `id_or_prefix` or starts with it (case does not
    /// matter). No match and several matches are both errors.
    pub fn resolve_id(&self, id_or_prefix: &str) -> Result<String> {
        let p = id_or_prefix.trim();
        if p.is_empty() {
            return Err(CatalogError::NoSuchEpisode(id_or_prefix.to_string()));
        }
        if let Ok(id) = p.parse::<fowm_schemas::EpisodeId>() {
            let found: Vec<String> = self.conn().column(
                "SELECT id FROM episodes WHERE id = ?1",
                params![id.as_str()],
            )?;
            if let Some(id) = found.into_iter().next() {
                return Ok(id);
            }
        }
        // ULIDs are upper case, UUIDs lower: compare both folded, as SQLite's LIKE does and
        // PostgreSQL's does not.
        let escaped: String = p
            .to_ascii_lowercase()
            .chars()
            .flat_map(|c| match c {
                '%' | '_' | '\\' => vec!['\\', c],
                c => vec![c],
            })
            .collect();
        let ids: Vec<String> = self.conn().column(
            "SELECT id FROM episodes WHERE lower(id) LIKE ?1 || '%' ESCAPE '\\' LIMIT 2",
            params![escaped],
        )?;
        match ids.len() {
            0 => Err(CatalogError::NoSuchEpisode(p.to_string())),
            1 => Ok(ids.into_iter().next().expect("one")),
            _ => {
                let count: i64 = self.conn().scalar(
                    "SELECT count(*) FROM episodes WHERE lower(id) LIKE ?1 || '%' ESCAPE '\\'",
                    params![escaped],
                )?;
                Err(CatalogError::AmbiguousId {
                    prefix: p.to_string(),
                    count: count as usize,
                })
            }
        }
    }

    /// Everything known about one episode, by id or unique id prefix.
    pub fn get(&self, id_or_prefix: &str) -> Result<EpisodeRecord> {
        let id = self.resolve_id(id_or_prefix)?;
        let row = self
            .conn()
            .row(
                "SELECT m.meta_json, e.added_at, e.station FROM episodes e \
                 JOIN episode_meta m ON m.seq = e.seq WHERE e.id = ?1",
                params![id],
            )?
            .ok_or_else(|| CatalogError::NoSuchEpisode(id.clone()))?;
        let (json, added_at, station): (String, String, Option<String>) =
            (row.get(0)?, row.get(1)?, row.get(2)?);
        let meta = parse_meta(&id, &json)?;
        let strings = |sql: &str| -> Result<Vec<String>> { self.conn().column(sql, params![id]) };
        Ok(EpisodeRecord {
            meta,
            tags: strings(
                "SELECT t.tag FROM tags t JOIN episodes e ON e.seq = t.seq WHERE e.id = ?1 ORDER BY t.tag",
            )?,
            subsets: strings(
                "SELECT DISTINCT subset FROM subset_members WHERE episode_id = ?1 ORDER BY subset",
            )?,
            added_at,
            station,
        })
    }
}

/// (id, content hash) of the episodes matching `query`, in catalog order, on any connection or
/// transaction: what a subset freezes.
pub(crate) fn members_matching(
    db: &impl Db,
    query: &crate::Query,
) -> Result<Vec<(String, Option<String>)>> {
    let sql = format!(
        "SELECT id, content_hash FROM episodes WHERE {} ORDER BY started_at, id",
        query.where_sql(db.dialect())
    );
    db.rows_for_values(&sql, query.params())?
        .iter()
        .map(|r| Ok((r.get(0)?, r.get(1)?)))
        .collect()
}
