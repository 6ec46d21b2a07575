//! Evaluation on a rig: a model acts (no exploration noise) from each of the task's fixed
//! evaluation starts in turn, every episode is recorded into the catalog as an `rl` episode
//! tagged `eval` and linked to its run and checkpoint, and the success rate is what the
//! detectors (or, on a real rig, the operator) said.

use std::sync::atomic::{AtomicBool, Ordering};

use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::{Rig, Start};
use fowm_schemas::Source;

use crate::error::LearnError;
use crate::runs::actor::Actor;

/// The tag every evaluation episode carries.
pub const EVAL_TAG: &str = "eval";

/// How an evaluation runs.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Episodes; episode i starts at evaluation start i (the task's 18 fixed positions, then
    /// further seeded ones: `fowm_sim::task::TaskSpec::eval_start`).
    pub episodes: usize,
    /// The first episode to run: 0, or how many a cut-short evaluation of the same checkpoint
    /// already recorded, so that resuming it runs only the rest, each as it would have run.
    pub first: usize,
    /// The run the episodes belong to.
    pub run: Option<String>,
    /// The checkpoint that acted (`RUN@STEP`).
    pub checkpoint: Option<String>,
    /// Steps before the time limit (default: the task's).
    pub max_steps: Option<u64>,
    /// Seeds the actor's randomness (episode i uses seed + i).
    pub seed: u64,
    /// More metadata for each episode.
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl EvalOptions {
    /// `episodes` evaluation episodes of `run`'s checkpoint `checkpoint` (`RUN@STEP`) from
    /// episode `first` on, at the task's time limit and seed 0, with `extra` metadata.
    pub fn of_checkpoint(
        run: &str,
        checkpoint: &str,
        episodes: usize,
        first: usize,
        extra: serde_json::Map<String, serde_json::Value>,
    ) -> Self {
        EvalOptions {
            episodes,
            first,
            run: Some(run.to_string()),
            checkpoint: Some(checkpoint.to_string()),
            max_steps: None,
            seed: 0,
            extra,
        }
    }
}

/// What an evaluation found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalSummary {
    /// Episodes run to their end.
    pub episodes: usize,
    /// Of which successful.
    pub successes: usize,
    /// successes / episodes, in percent.
    pub success_rate: f64,
    /// Mean detector return.
    pub mean_return: f64,
    /// The recorded episodes' ids.
    pub ids: Vec<String>,
    /// Whether a stop request ended it early.
    pub stopped: bool,
}

/// Runs `actor` on `rig` for episodes `opts.first..opts.episodes` at the evaluation starts, recording
/// each; the summary covers the episodes this call ran.
pub fn evaluate(
    recorder: &mut Recorder,
    rig: &mut dyn Rig,
    actor: &mut Actor,
    opts: &EvalOptions,
    stop: &AtomicBool,
) -> Result<EvalSummary, LearnError> {
    let was = actor.eval;
    actor.eval = true;
    let spec = rig.spec();
    let mut s = EvalSummary {
        episodes: 0,
        successes: 0,
        success_rate: 0.0,
        mean_return: 0.0,
        ids: Vec::new(),
        stopped: false,
    };
    let mut total_return = 0.0;
    for i in opts.first..opts.episodes {
        if stop.load(Ordering::SeqCst) {
            s.stopped = true;
            break;
        }
        let mut extra = opts.extra.clone();
        extra.insert("eval".into(), true.into());
        let eo = EpisodeOptions {
            source: Source::Rl,
            operator: None,
            start: Start::Eval(i),
            seed: opts.seed + i as u64,
            max_steps: opts.max_steps.unwrap_or_else(|| spec.episode_steps()),
            end_on_success: true,
            run: opts.run.clone(),
            checkpoint: opts.checkpoint.clone(),
            trial: None,
            extra,
            id: None,
        };
        let out = recorder.record(rig, actor, &eo, stop)?;
        recorder
            .catalog_mut()
            .tag(std::slice::from_ref(&out.id), &[EVAL_TAG.to_string()], &[])?;
        s.ids.push(out.id.clone());
        if let Some(why) = &out.aborted {
            if stop.load(Ordering::SeqCst) {
                s.stopped = true;
                break;
            }
            actor.eval = was;
            return Err(LearnError::Evaluation(format!(
                "evaluation episode {} ({}) was aborted: {why}",
                i + 1,
                out.id
            )));
        }
        s.episodes += 1;
        if out.meta.success == Some(true) {
            s.successes += 1;
        }
        total_return += out.meta.return_.unwrap_or(0.0);
        if out.quit {
            s.stopped = true;
            break;
        }
    }
    actor.eval = was;
    if s.episodes > 0 {
        s.success_rate = 100.0 * s.successes as f64 / s.episodes as f64;
        s.mean_return = total_return / s.episodes as f64;
    }
    Ok(s)
}
