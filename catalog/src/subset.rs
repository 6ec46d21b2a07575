//! Named subsets: a query's result frozen as ordered episode ids plus a content hash.
//!
//! Adding episodes later never changes a subset; `refresh` re-runs its query and reports what
//! changed, so "base" and "diverse" mean the same episodes until someone decides otherwise, and a
//! run can record exactly which data it trained on.

use std::collections::{HashMap, HashSet};

use serde::Serialize;

use fowm_schemas::Timestamp;

use crate::backend::{Db, Row};
use crate::hash::members_hash;
use crate::record::members_matching;
use crate::tag::check_name;
use crate::{params, Catalog, CatalogError, Query, Result};

/// A frozen subset.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Subset {
    /// Its name.
    pub name: String,
    /// The query it was made from.
    pub query: String,
    /// `sha256:` over the ordered (id, episode hash) pairs.
    pub content_hash: String,
    /// Number of episodes.
    pub episode_count: u64,
    /// When it was created.
    pub created_at: String,
    /// When it was last refreshed, if ever.
    pub refreshed_at: Option<String>,
}

/// A subset with its members and their state today.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SubsetDetail {
    /// The subset.
    #[serde(flatten)]
    pub subset: Subset,
    /// Episode ids in frozen order.
    pub members: Vec<String>,
    /// Members no longer in the catalog.
    pub missing: Vec<String>,
    /// Members whose episode file hash differs from the one frozen.
    pub changed: Vec<String>,
}

/// Two subsets compared.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SubsetDiff {
    /// Name of the first.
    pub a: String,
    /// Name of the second.
    pub b: String,
    /// Ids only in the first, in its order.
    pub only_a: Vec<String>,
    /// Ids only in the second, in its order.
    pub only_b: Vec<String>,
    /// Number of ids in both.
    pub common: usize,
}

/// What re-running a subset's query found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SubsetRefresh {
    /// The subset.
    pub name: String,
    /// Hash before.
    pub old_hash: String,
    /// Hash the new result has.
    pub new_hash: String,
    /// Ids the query now matches that the subset lacked.
    pub added: Vec<String>,
    /// Ids the subset had that the query no longer matches.
    pub removed: Vec<String>,
    /// Ids in both whose episode hash changed.
    pub changed: Vec<String>,
    /// Whether the subset was rewritten (false for a dry run or when nothing changed).
    pub applied: bool,
}

impl Catalog {
    /// Freezes the episodes matching `query` under `name`. An existing name is an error.
    pub fn create_subset(&mut self, name: &str, query: &str) -> Result<SubsetDetail> {
        check_name("subset name", name)?;
        let q = Query::parse(query)?;
        let now = Timestamp::now().to_string();
        self.write(|tx| {
            let taken = tx
                .row("SELECT 1 FROM subsets WHERE name = ?1", params![name])?
                .is_some();
            if taken {
                return Err(CatalogError::SubsetExists(name.to_string()));
            }
            let members = members_matching(tx, &q)?;
            tx.execute(
                "INSERT INTO subsets (name, query, content_hash, episode_count, created_at) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![name, q.text(), hash_of(&members), members.len() as i64, now],
            )?;
            write_members(tx, name, &members)?;
            Ok(())
        })?;
        self.subset(name)
    }

    /// Every subset, by name (members not included).
    pub fn subsets(&self) -> Result<Vec<Subset>> {
        self.conn()
            .rows(
                "SELECT name, query, content_hash, episode_count, created_at, refreshed_at \
                 FROM subsets ORDER BY name",
                &[],
            )?
            .iter()
            .map(subset_from_row)
            .collect()
    }

    /// One subset, its members in frozen order, and which of them are missing or changed now.
    pub fn subset(&self, name: &str) -> Result<SubsetDetail> {
        let subset = self
            .conn()
            .row(
                "SELECT name, query, content_hash, episode_count, created_at, refreshed_at \
                 FROM subsets WHERE name = ?1",
                params![name],
            )?
            .as_ref()
            .map(subset_from_row)
            .transpose()?
            .ok_or_else(|| CatalogError::NoSuchSubset(name.to_string()))?;
        let frozen = self.subset_members(name)?;
        let rows = self.conn().rows(
            "SELECT m.episode_id, e.id IS NOT NULL, e.content_hash IS NOT DISTINCT FROM m.episode_hash \
             FROM subset_members m LEFT JOIN episodes e ON e.id = m.episode_id \
             WHERE m.subset = ?1 ORDER BY m.position",
            params![name],
        )?;
        let (mut missing, mut changed) = (Vec::new(), Vec::new());
        for r in &rows {
            let (id, present, same): (String, bool, bool) = (r.get(0)?, r.get(1)?, r.get(2)?);
            if !present {
                missing.push(id);
            } else if !same {
                changed.push(id);
            }
        }
        Ok(SubsetDetail {
            subset,
            members: frozen.into_iter().map(|(id, _)| id).collect(),
            missing,
            changed,
        })
    }

    /// The frozen (id, episode hash) pairs of a subset, in order.
    pub fn subset_members(&self, name: &str) -> Result<Vec<(String, Option<String>)>> {
        let v = members_of(self.conn(), name)?;
        if v.is_empty() && !self.subset_exists(name)? {
            return Err(CatalogError::NoSuchSubset(name.to_string()));
        }
        Ok(v)
    }

    fn subset_exists(&self, name: &str) -> Result<bool> {
        Ok(self
            .conn()
            .row("SELECT 1 FROM subsets WHERE name = ?1", params![name])?
            .is_some())
    }

    /// Compares two subsets by membership.
    pub fn diff_subsets(&self, a: &str, b: &str) -> Result<SubsetDiff> {
        let ma = self.subset_members(a)?;
        let mb = self.subset_members(b)?;
        let sa: HashSet<&str> = ma.iter().map(|(i, _)| i.as_str()).collect();
        let sb: HashSet<&str> = mb.iter().map(|(i, _)| i.as_str()).collect();
        Ok(SubsetDiff {
            a: a.to_string(),
            b: b.to_string(),
            only_a: ma
                .iter()
                .filter(|(i, _)| !sb.contains(i.as_str()))
                .map(|(i, _)| i.clone())
                .collect(),
            only_b: mb
                .iter()
                .filter(|(i, _)| !sa.contains(i.as_str()))
                .map(|(i, _)| i.clone())
                .collect(),
            common: sa.intersection(&sb).count(),
        })
    }

    /// Re-runs a subset's query and reports the difference; unless `dry_run`, the subset then
    /// holds the new result (with a new hash). The comparison and the rewrite happen in one
    /// transaction.
    pub fn refresh_subset(&mut self, name: &str, dry_run: bool) -> Result<SubsetRefresh> {
        let detail = self.subset(name)?;
        let q = Query::parse(&detail.subset.query)?;
        let now = Timestamp::now().to_string();
        self.write(|tx| {
            let old = members_of(tx, name)?;
            let new = members_matching(tx, &q)?;
            let old_map: HashMap<&str, &Option<String>> =
                old.iter().map(|(i, h)| (i.as_str(), h)).collect();
            let new_set: HashSet<&str> = new.iter().map(|(i, _)| i.as_str()).collect();
            let added = new.iter().filter(|(i, _)| !old_map.contains_key(i.as_str())).map(|(i, _)| i.clone()).collect();
            let removed = old.iter().filter(|(i, _)| !new_set.contains(i.as_str())).map(|(i, _)| i.clone()).collect();
            let changed = new
                .iter()
                .filter(|(i, h)| old_map.get(i.as_str()).is_some_and(|oh| *oh != h))
                .map(|(i, _)| i.clone())
                .collect();
            let old_hash = detail.subset.content_hash.clone();
            let new_hash = hash_of(&new);
            let applied = !dry_run && new_hash != old_hash;
            if applied {
                tx.execute("DELETE FROM subset_members WHERE subset = ?1", params![name])?;
                write_members(tx, name, &new)?;
                tx.execute(
                    "UPDATE subsets SET content_hash = ?2, episode_count = ?3, refreshed_at = ?4 WHERE name = ?1",
                    params![name, new_hash, new.len() as i64, now],
                )?;
            }
            Ok(SubsetRefresh {
                name: name.to_string(),
                old_hash,
                new_hash,
                added,
                removed,
                changed,
                applied,
            })
        })
    }

    /// Deletes a subset (its episodes stay in the catalog).
    pub fn delete_subset(&mut self, name: &str) -> Result<()> {
        let n =
            self.write(|tx| tx.execute("DELETE FROM subsets WHERE name = ?1", params![name]))?;
        if n == 0 {
            return Err(CatalogError::NoSuchSubset(name.to_string()));
        }
        Ok(())
    }
}

fn hash_of(members: &[(String, Option<String>)]) -> String {
    members_hash(members.iter().map(|(i, h)| (i.as_str(), h.as_deref())))
}

fn subset_from_row(r: &Row) -> Result<Subset> {
    Ok(Subset {
        name: r.get(0)?,
        query: r.get(1)?,
        content_hash: r.get(2)?,
        episode_count: r.get(3)?,
        created_at: r.get(4)?,
        refreshed_at: r.get(5)?,
    })
}

fn members_of(db: &impl Db, name: &str) -> Result<Vec<(String, Option<String>)>> {
    db.rows(
        "SELECT episode_id, episode_hash FROM subset_members WHERE subset = ?1 ORDER BY position",
        params![name],
    )?
    .iter()
    .map(|r| Ok((r.get(0)?, r.get(1)?)))
    .collect()
}

fn write_members(db: &impl Db, name: &str, members: &[(String, Option<String>)]) -> Result<()> {
    for (pos, (id, h)) in members.iter().enumerate() {
        db.execute(
            "INSERT INTO subset_members (subset, position, episode_id, episode_hash) VALUES (?1, ?2, ?3, ?4)",
            params![name, pos as i64, id, h],
        )?;
    }
    Ok(())
}
