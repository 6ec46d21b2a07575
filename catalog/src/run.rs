//! Training runs and their checkpoints: the other half of lineage (episode → checkpoint → run →
//! offline subset and its hash → parent run).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use fowm_schemas::Timestamp;

use crate::backend::{Db, Row};
use crate::tag::check_name;
use crate::{params, Catalog, CatalogError, Result};

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunKind {
    /// Offline pretraining from a subset.
    Pretrain,
    /// Online finetuning on a rig.
    Finetune,
    /// Evaluation of a checkpoint.
    Eval,
    /// Behaviour cloning.
    Bc,
}

impl RunKind {
    /// The lower-case name stored in the catalog.
    pub fn as_str(self) -> &'static str {
        match self {
            RunKind::Pretrain => "pretrain",
            RunKind::Finetune => "finetune",
            RunKind::Eval => "eval",
            RunKind::Bc => "bc",
        }
    }
}

impl FromStr for RunKind {
    type Err = CatalogError;
    fn from_str(s: &str) -> Result<Self> {
        [
            RunKind::Pretrain,
            RunKind::Finetune,
            RunKind::Eval,
            RunKind::Bc,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
        .ok_or_else(|| CatalogError::BadName {
            what: "run kind",
            name: s.to_string(),
            why: "expected pretrain, finetune, eval or bc",
        })
    }
}

impl fmt::Display for RunKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A training or evaluation run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Run {
    /// Unique name, e.g. `reach-pretrain-s1`.
    pub name: String,
    /// What it did.
    pub kind: RunKind,
    /// Task trained or evaluated.
    pub task: Option<String>,
    /// The full configuration it ran with (TOML or JSON text).
    pub config: Option<String>,
    /// The offline subset it trained on.
    pub offline_subset: Option<String>,
    /// That subset's content hash when the run started.
    pub subset_hash: Option<String>,
    /// The run it continued from (finetuning from pretraining, say).
    pub parent_run: Option<String>,
    /// When it was recorded (set by the catalog).
    pub created_at: String,
    /// Free text.
    pub notes: Option<String>,
}

/// A checkpoint written by a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Unique id; `RUN@STEP` when not given.
    pub id: String,
    /// The run that wrote it.
    pub run: String,
    /// Training step.
    pub step: u64,
    /// The file.
    pub path: String,
    /// `sha256:` of the file.
    pub content_hash: Option<String>,
    /// When it was recorded.
    pub created_at: String,
}

impl Catalog {
    /// Records a new run. If it names an offline subset without a hash, the subset's current hash
    /// is filled in, so the run always says exactly what it trained on.
    pub fn create_run(&mut self, run: &Run) -> Result<Run> {
        check_name("run name", &run.name)?;
        let mut run = run.clone();
        if let Some(s) = &run.offline_subset {
            let d = self.subset(s)?;
            if run.subset_hash.is_none() {
                run.subset_hash = Some(d.subset.content_hash);
            }
        }
        if let Some(p) = &run.parent_run {
            self.run(p)?;
        }
        run.created_at = Timestamp::now().to_string();
        self.write(|tx| {
            let n = tx.execute(
                "INSERT INTO runs (name, kind, task, config, offline_subset, subset_hash, \
                 parent_run, created_at, notes) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9) \
                 ON CONFLICT DO NOTHING",
                params![
                    run.name,
                    run.kind.as_str(),
                    run.task,
                    run.config,
                    run.offline_subset,
                    run.subset_hash,
                    run.parent_run,
                    run.created_at,
                    run.notes
                ],
            )?;
            if n == 0 {
                return Err(CatalogError::RunExists(run.name.clone()));
            }
            Ok(())
        })?;
        Ok(run)
    }

    /// One run by name.
    pub fn run(&self, name: &str) -> Result<Run> {
        let row = self
            .conn()
            .row(
                "SELECT name, kind, task, config, offline_subset, subset_hash, parent_run, \
                 created_at, notes FROM runs WHERE name = ?1",
                params![name],
            )?
            .ok_or_else(|| CatalogError::NoSuchRun(name.to_string()))?;
        run_from_row(&row)
    }

    /// Every run, oldest first.
    pub fn runs(&self) -> Result<Vec<Run>> {
        self.conn()
            .rows(
                "SELECT name, kind, task, config, offline_subset, subset_hash, parent_run, \
                 created_at, notes FROM runs ORDER BY created_at, name",
                &[],
            )?
            .iter()
            .map(run_from_row)
            .collect()
    }

    /// Records a checkpoint of an existing run. Its id defaults to `RUN@STEP`.
    pub fn add_checkpoint(
        &mut self,
        run: &str,
        step: u64,
        path: &str,
        content_hash: Option<&str>,
        id: Option<&str>,
    ) -> Result<Checkpoint> {
        self.run(run)?;
        let ck = Checkpoint {
            id: id.map_or_else(|| format!("{run}@{step}"), str::to_string),
            run: run.to_string(),
            step,
            path: path.to_string(),
            content_hash: content_hash.map(str::to_string),
            created_at: Timestamp::now().to_string(),
        };
        self.write(|tx| {
            tx.execute(
                "INSERT INTO checkpoints (id, run, step, path, content_hash, created_at) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![
                    ck.id,
                    ck.run,
                    ck.step as i64,
                    ck.path,
                    ck.content_hash,
                    ck.created_at
                ],
            )?;
            Ok(())
        })?;
        Ok(ck)
    }

    /// Deletes a run that nothing refers to: its record, its checkpoints' records and its
    /// held-out split, in one transaction. Files are the caller's to keep or move. A run that
    /// recorded episodes (trials, evaluations) or is another run's parent is refused with
    /// [`CatalogError::RunInUse`], so no recorded data loses the run it came from.
    pub fn delete_run(&mut self, name: &str) -> Result<()> {
        self.run(name)?;
        self.write(|tx| {
            let count = |sql: &str| -> Result<i64> {
                Ok(tx
                    .row(sql, params![name])?
                    .map(|r| r.get::<i64>(0))
                    .transpose()?
                    .unwrap_or(0))
            };
            let episodes = count("SELECT count(*) FROM episodes WHERE run = ?1")?;
            let children = count("SELECT count(*) FROM runs WHERE parent_run = ?1")?;
            if episodes > 0 || children > 0 {
                let mut why = Vec::new();
                if episodes > 0 {
                    why.push(format!(
                        "{episodes} episodes in the catalog were recorded by it"
                    ));
                }
                if children > 0 {
                    why.push(format!("{children} runs name it as their parent"));
                }
                return Err(CatalogError::RunInUse {
                    run: name.to_string(),
                    why: why.join(", and "),
                });
            }
            tx.execute("DELETE FROM checkpoints WHERE run = ?1", params![name])?;
            tx.execute("DELETE FROM run_holdout WHERE run = ?1", params![name])?;
            tx.execute("DELETE FROM runs WHERE name = ?1", params![name])?;
            Ok(())
        })
    }

    /// A run's checkpoints by step.
    pub fn checkpoints(&self, run: &str) -> Result<Vec<Checkpoint>> {
        self.conn()
            .rows(
                "SELECT id, run, step, path, content_hash, created_at FROM checkpoints \
                 WHERE run = ?1 ORDER BY step",
                params![run],
            )?
            .iter()
            .map(checkpoint_from_row)
            .collect()
    }
}

/// A checkpoint from a row of `SELECT id, run, step, path, content_hash, created_at`.
pub(crate) fn checkpoint_from_row(r: &Row) -> Result<Checkpoint> {
    Ok(Checkpoint {
        id: r.get(0)?,
        run: r.get(1)?,
        step: r.get(2)?,
        path: r.get(3)?,
        content_hash: r.get(4)?,
        created_at: r.get(5)?,
    })
}

fn run_from_row(r: &Row) -> Result<Run> {
    // A kind written by a newer fowm is reported, not guessed.
    let kind: RunKind = r.get::<String>(1)?.parse()?;
    Ok(Run {
        name: r.get(0)?,
        kind,
        task: r.get(2)?,
        config: r.get(3)?,
        offline_subset: r.get(4)?,
        subset_hash: r.get(5)?,
        parent_run: r.get(6)?,
        created_at: r.get(7)?,
        notes: r.get(8)?,
    })
}
