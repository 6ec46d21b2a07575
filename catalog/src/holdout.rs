//! A run's held-out episodes: the share of its offline selection it never trains on, kept so
//! that its model report (reward, value, dynamics and uncertainty against the truth) is measured
//! on data the model has not seen. The learner chooses them by hashing episode ids; the catalog
//! records which they were, so lineage shows them and a later report reads the same split.

use serde::Serialize;

use crate::backend::Db;
use crate::{params, Catalog, CatalogError, Result};

/// The episodes a run held out of its offline data.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Holdout {
    /// The share of episodes asked for (0.1 is one in ten, chosen by id hash).
    pub share: f64,
    /// The ids held out, sorted.
    pub episodes: Vec<String>,
}

impl Catalog {
    /// Records `holdout` as the held-out split of the existing run `run`, replacing any it had,
    /// in one transaction.
    pub fn set_holdout(&mut self, run: &str, holdout: &Holdout) -> Result<()> {
        self.run(run)?;
        if !(0.0..1.0).contains(&holdout.share) {
            return Err(CatalogError::BadName {
                what: "held-out share",
                name: holdout.share.to_string(),
                why: "expected a share in [0, 1)",
            });
        }
        let mut ids = holdout.episodes.clone();
        ids.sort();
        ids.dedup();
        self.write(|tx| {
            tx.execute(
                "UPDATE runs SET holdout_share = ?2 WHERE name = ?1",
                params![run, holdout.share],
            )?;
            tx.execute("DELETE FROM run_holdout WHERE run = ?1", params![run])?;
            for id in &ids {
                tx.execute(
                    "INSERT INTO run_holdout (run, episode_id) VALUES (?1, ?2)",
                    params![run, id],
                )?;
            }
            Ok(())
        })
    }

    /// The held-out split recorded for `run` (`None` for a run that kept none back, as runs
    /// recorded before splits existed); an unknown run is refused.
    pub fn holdout(&self, run: &str) -> Result<Option<Holdout>> {
        self.run(run)?;
        let share: Option<f64> = self
            .conn()
            .column::<Option<f64>>(
                "SELECT holdout_share FROM runs WHERE name = ?1",
                params![run],
            )?
            .into_iter()
            .next()
            .flatten();
        let Some(share) = share else {
            return Ok(None);
        };
        let episodes = self.conn().column(
            "SELECT episode_id FROM run_holdout WHERE run = ?1 ORDER BY episode_id",
            params![run],
        )?;
        Ok(Some(Holdout { share, episodes }))
    }
}
