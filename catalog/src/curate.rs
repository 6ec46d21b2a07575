//! Curation of catalogued episodes by a person: relabelling success, adding and removing tags,
//! discarding and restoring. Each change is one transaction that writes the change and a line of
//! the curation log (who, what, when), so a label a person changed can always be told from a
//! detector's and traced to them.
//!
//! Curation lives in the catalog, as tags do: the episode files are not rewritten (their hashes
//! are what frozen subsets hold), so `catalog rebuild`, which starts again from the files, does
//! not carry it over.

use serde::Serialize;

use fowm_schemas::{LabelProvenance, Timestamp};

use crate::backend::Db;
use crate::record::parse_meta;
use crate::tag::check_name;
use crate::{params, Catalog, CatalogError, Result};

/// The tag that marks an episode as thrown away (kept on disk, left out by `-tag=discarded`):
/// the same tag the recorder gives an episode the operator discards while recording.
pub const DISCARDED_TAG: &str = "discarded";

/// What a curator changed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum Change {
    /// Success set to a value, or to unknown (`None`).
    Label(Option<bool>),
    /// A tag added.
    AddTag(String),
    /// A tag removed.
    RemoveTag(String),
    /// Marked as discarded.
    Discard,
    /// A discarded episode taken back.
    Restore,
}

impl Change {
    /// The log's action name and value.
    fn action(&self) -> (&'static str, Option<String>) {
        match self {
            Change::Label(v) => (
                "label",
                Some(match v {
                    Some(true) => "true".into(),
                    Some(false) => "false".into(),
                    None => "unknown".into(),
                }),
            ),
            Change::AddTag(t) => ("tag", Some(t.clone())),
            Change::RemoveTag(t) => ("untag", Some(t.clone())),
            Change::Discard => ("discard", None),
            Change::Restore => ("restore", None),
        }
    }
}

/// One line of the curation log.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CurationEntry {
    /// The episode.
    pub episode_id: String,
    /// `label`, `tag`, `untag`, `discard` or `restore`.
    pub action: String,
    /// The label (`true`, `false`, `unknown`) or the tag.
    pub value: Option<String>,
    /// Who made the change.
    pub curator: String,
    /// When (RFC 3339).
    pub at: String,
}

/// Checks a curator's name: not empty, at most 100 characters, no control characters.
fn check_curator(who: &str) -> Result<()> {
    let why = if who.trim().is_empty() {
        Some("it is empty")
    } else if who.chars().count() > 100 {
        Some("it is longer than 100 characters")
    } else if who.chars().any(char::is_control) {
        Some("it holds control characters")
    } else {
        None
    };
    match why {
        Some(why) => Err(CatalogError::BadName {
            what: "curator",
            name: who.to_string(),
            why,
        }),
        None => Ok(()),
    }
}

impl Catalog {
    /// Applies `change` to the episode `id_or_prefix` on behalf of `curator`, in one transaction
    /// with its log line; returns the episode's full id. A relabel stores the label with human
    /// provenance (`{"by": "human", "operator": curator, "at": now}`) in the row and in its
    /// catalogued metadata. A change that changes nothing (adding a tag already there) is still
    /// logged, because the person did ask for it.
    pub fn curate(&mut self, id_or_prefix: &str, change: &Change, curator: &str) -> Result<String> {
        check_curator(curator)?;
        match change {
            Change::AddTag(t) | Change::RemoveTag(t) => check_name("tag", t)?,
            _ => {}
        }
        let id = self.resolve_id(id_or_prefix)?;
        let now = Timestamp::now();
        self.write(|tx| {
            match change {
                Change::Label(value) => {
                    let json: String = tx
                        .row(
                            "SELECT m.meta_json FROM episode_meta m JOIN episodes e \
                             ON e.seq = m.seq WHERE e.id = ?1",
                            params![id],
                        )?
                        .ok_or_else(|| CatalogError::NoSuchEpisode(id.clone()))?
                        .get(0)?;
                    let mut meta = parse_meta(&id, &json)?;
                    meta.success = *value;
                    meta.label = Some(LabelProvenance::Human {
                        operator: Some(curator.to_string()),
                        at: Some(now),
                    });
                    let json = serde_json::to_string(&meta).map_err(|e| {
                        CatalogError::Value(format!("metadata of {id} does not serialise: {e}"))
                    })?;
                    tx.execute(
                        "UPDATE episodes SET success = ?1 WHERE id = ?2",
                        params![value.map(i64::from), id],
                    )?;
                    tx.execute(
                        "UPDATE episode_meta SET meta_json = ?1 \
                         WHERE seq = (SELECT seq FROM episodes WHERE id = ?2)",
                        params![json, id],
                    )?;
                }
                Change::AddTag(t) => add_tag(tx, &id, t)?,
                Change::RemoveTag(t) => remove_tag(tx, &id, t)?,
                Change::Discard => add_tag(tx, &id, DISCARDED_TAG)?,
                Change::Restore => remove_tag(tx, &id, DISCARDED_TAG)?,
            }
            let (action, value) = change.action();
            tx.execute(
                "INSERT INTO curation (episode_id, action, value, curator, at) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![id, action, value, curator, now.to_string()],
            )?;
            Ok(())
        })?;
        Ok(id)
    }

    /// The curation log of one episode, oldest first.
    pub fn curation(&self, id: &str) -> Result<Vec<CurationEntry>> {
        self.conn()
            .rows(
                "SELECT episode_id, action, value, curator, at FROM curation \
                 WHERE episode_id = ?1 ORDER BY seq",
                params![id],
            )?
            .iter()
            .map(|r| {
                Ok(CurationEntry {
                    episode_id: r.get(0)?,
                    action: r.get(1)?,
                    value: r.get(2)?,
                    curator: r.get(3)?,
                    at: r.get(4)?,
                })
            })
            .collect()
    }
}

fn add_tag(tx: &impl Db, id: &str, tag: &str) -> Result<()> {
    tx.execute(
        "INSERT INTO tags (tag, seq) SELECT ?1, seq FROM episodes WHERE id = ?2 \
         ON CONFLICT DO NOTHING",
        params![tag, id],
    )?;
    Ok(())
}

fn remove_tag(tx: &impl Db, id: &str, tag: &str) -> Result<()> {
    tx.execute(
        "DELETE FROM tags WHERE tag = ?1 AND seq = (SELECT seq FROM episodes WHERE id = ?2)",
        params![tag, id],
    )?;
    Ok(())
}
