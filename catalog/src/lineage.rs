//! Lineage: where an episode or a run came from. An online trial or evaluation episode names the
//! checkpoint that acted; the checkpoint belongs to a run; the run names its offline data (a
//! subset, or the query in its notes) with the content hash it had, and the run it continued
//! from, back to the first.

use serde::Serialize;

use crate::backend::Db;
use crate::{params, Catalog, CatalogError, Checkpoint, Result, Run};

/// The episode a lineage starts from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeLink {
    /// Its id.
    pub id: String,
    /// Its task.
    pub task: String,
    /// Its variant.
    pub variant: String,
    /// `online`, `rl`, ...
    pub source: String,
    /// Whether it succeeded, when known.
    pub success: Option<bool>,
    /// Its trial index within its run (online trials).
    pub trial: Option<u32>,
    /// Whether it is an evaluation episode (tagged `eval`).
    pub eval: bool,
    /// The run it belongs to.
    pub run: Option<String>,
    /// The checkpoint that acted (`RUN@STEP`).
    pub checkpoint: Option<String>,
}

/// One run of the chain, with what it produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunLink {
    /// The run as catalogued.
    pub run: Run,
    /// Its checkpoints.
    pub checkpoints: usize,
    /// Its online trials (episodes of source `online`).
    pub trials: usize,
    /// Its evaluation episodes (tagged `eval`).
    pub evaluations: usize,
    /// The episodes of its offline data it held out of training, when it kept any back.
    pub holdout: Option<crate::Holdout>,
}

impl RunLink {
    /// What the run trained on, in words: its subset, or the query its notes record
    /// (`offline query: Q`, as the learner writes it).
    pub fn offline(&self) -> Option<String> {
        match (&self.run.offline_subset, &self.run.notes) {
            (Some(s), _) => Some(format!("subset {s}")),
            (None, Some(n)) => n
                .strip_prefix(OFFLINE_QUERY)
                .map(|q| format!("query {q:?}")),
            (None, None) => None,
        }
    }
}

/// How a run's notes record a query it trained on (the rest of the notes is the query).
pub const OFFLINE_QUERY: &str = "offline query: ";

/// Everything upstream of an episode or run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Lineage {
    /// The episode asked about (none when a run was).
    pub episode: Option<EpisodeLink>,
    /// The checkpoint that acted in it, when the catalog has it.
    pub checkpoint: Option<Checkpoint>,
    /// The run, then the run it continued from, and so on.
    pub runs: Vec<RunLink>,
}

impl Catalog {
    /// The lineage of `target`: a run's name, or an episode's id (or unique id prefix). A name
    /// that is neither is refused, naming it.
    pub fn lineage(&self, target: &str) -> Result<Lineage> {
        let (episode, checkpoint, first_run) = match self.run(target) {
            Ok(_) => (None, None, Some(target.to_string())),
            Err(CatalogError::NoSuchRun(_)) => {
                let rec = self.get(target).map_err(|e| match e {
                    CatalogError::NoSuchEpisode(_) => {
                        CatalogError::NoSuchTarget(target.to_string())
                    }
                    other => other,
                })?;
                let m = &rec.meta;
                let checkpoint = match &m.checkpoint {
                    Some(id) => self.checkpoint(id)?,
                    None => None,
                };
                let run = m
                    .run
                    .clone()
                    .or_else(|| checkpoint.as_ref().map(|c| c.run.clone()));
                let link = EpisodeLink {
                    id: m
                        .id
                        .as_ref()
                        .map_or_else(|| target.to_string(), |i| i.to_string()),
                    task: m.task.clone(),
                    variant: m.variant.clone(),
                    source: m.source.to_string(),
                    success: m.success,
                    trial: m.trial,
                    eval: rec.tags.iter().any(|t| t == "eval"),
                    run: m.run.clone(),
                    checkpoint: m.checkpoint.clone(),
                };
                (Some(link), checkpoint, run)
            }
            Err(e) => return Err(e),
        };
        let mut runs: Vec<RunLink> = Vec::new();
        let mut next = first_run;
        while let Some(name) = next {
            if runs.iter().any(|r| r.run.name == name) {
                break; // a cycle would be a damaged catalog; show each run once
            }
            let run = match self.run(&name) {
                Ok(r) => r,
                // An episode may name a run this catalog never recorded (copied in from another).
                Err(CatalogError::NoSuchRun(_)) if !runs.is_empty() || episode.is_some() => break,
                Err(e) => return Err(e),
            };
            next = run.parent_run.clone();
            runs.push(self.run_link(run)?);
        }
        Ok(Lineage {
            episode,
            checkpoint,
            runs,
        })
    }

    /// The checkpoint with this id, if catalogued.
    pub fn checkpoint(&self, id: &str) -> Result<Option<Checkpoint>> {
        self.conn()
            .row(
                "SELECT id, run, step, path, content_hash, created_at FROM checkpoints \
                 WHERE id = ?1",
                params![id],
            )?
            .as_ref()
            .map(crate::run::checkpoint_from_row)
            .transpose()
    }

    fn run_link(&self, run: Run) -> Result<RunLink> {
        let count = |sql: &str| -> Result<usize> {
            Ok(self.conn().scalar::<i64>(sql, params![run.name])? as usize)
        };
        Ok(RunLink {
            checkpoints: count("SELECT count(*) FROM checkpoints WHERE run = ?1")?,
            trials: count("SELECT count(*) FROM episodes WHERE run = ?1 AND source = 'online'")?,
            evaluations: count(
                "SELECT count(*) FROM episodes e JOIN tags t ON t.seq = e.seq \
                 WHERE e.run = ?1 AND t.tag = 'eval'",
            )?,
            holdout: self.holdout(&run.name)?,
            run,
        })
    }
}
