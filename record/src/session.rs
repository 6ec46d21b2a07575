//! A recording session: several episodes on one rig with one policy, as `fowm record policy`,
//! `explore` and `teleop` record them. Episode `i` starts from seed `seed + i` (or, for
//! evaluation, from fixed start `(seed + i) mod 18`), the session stops early when asked to, when
//! the policy is not ready for another episode (a teleoperator pressing q) or when the operator
//! quits mid-episode, and every finished episode is reported as it is saved.

use std::sync::atomic::{AtomicBool, Ordering};

use fowm_schemas::Source;
use fowm_sim::task::EVAL_STARTS;

use crate::cli::RigArgs;
use crate::error::RecordError;
use crate::policy::Policy;
use crate::recorder::{EpisodeOptions, EpisodeOutcome, Recorder};
use crate::rig::{Rig, Start};

/// What a session records: how many episodes, from which seeds, with which limits, under which
/// source and operator.
#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    /// Where the episodes come from.
    pub source: Source,
    /// Who operates the rig.
    pub operator: Option<String>,
    /// The most episodes to record.
    pub episodes: u64,
    /// The first episode's seed; episode `i` uses `seed + i`.
    pub seed: u64,
    /// Start at the task's fixed evaluation starts (`(seed + i) mod 18`) instead of seeded ones.
    pub eval: bool,
    /// Control steps before an episode's time limit.
    pub max_steps: u64,
    /// End an episode when the detector reports success.
    pub end_on_success: bool,
}

impl Session {
    /// The session `args` describe, for episodes of `source`; `default_max_steps` applies when
    /// `--max-steps` is not given.
    pub fn from_args(args: &RigArgs, source: Source, default_max_steps: u64) -> Self {
        Session {
            source,
            operator: args.operator.clone(),
            episodes: args.episodes,
            seed: args.seed,
            eval: args.eval,
            max_steps: args.max_steps.unwrap_or(default_max_steps),
            end_on_success: !args.no_end_on_success,
        }
    }

    /// Where episode `i` of the session starts.
    pub fn start(&self, i: u64) -> Start {
        if self.eval {
            Start::Eval(((self.seed + i) % EVAL_STARTS as u64) as usize)
        } else {
            Start::Seed(self.seed + i)
        }
    }

    /// The recorder's options for episode `i` of the session.
    pub fn options(&self, i: u64) -> EpisodeOptions {
        EpisodeOptions {
            operator: self.operator.clone(),
            start: self.start(i),
            end_on_success: self.end_on_success,
            ..EpisodeOptions::seeded(self.source, self.seed + i, self.max_steps)
        }
    }
}

/// What a session reports as it goes.
#[derive(Debug)]
pub enum SessionEvent<'a> {
    /// Episode `index` (from 0) is about to start, once the policy is ready.
    Starting {
        /// Its index in the session.
        index: u64,
        /// Where it starts.
        start: Start,
    },
    /// Episode `index` was saved and catalogued.
    Finished {
        /// Its index in the session.
        index: u64,
        /// Where it started.
        start: Start,
        /// What the recorder made of it.
        outcome: &'a EpisodeOutcome,
    },
}

/// A session stopped by an episode that could not be recorded; the episodes before it are saved.
#[derive(Debug, thiserror::Error)]
#[error("recording episode {} of {of}", .index + 1)]
pub struct SessionError {
    /// The failed episode's index in the session (from 0).
    pub index: u64,
    /// The session's episode count.
    pub of: u64,
    /// Why.
    #[source]
    pub source: RecordError,
}

/// Records `session` on `rig` with `policy` into `recorder`'s catalog, telling `on_event` about
/// each episode, until every episode is recorded, `stop` is set, the policy is not ready for
/// another episode, or an operator quits. Returns the recorded episodes in order.
pub fn record_session(
    recorder: &mut Recorder,
    rig: &mut dyn Rig,
    policy: &mut dyn Policy,
    session: &Session,
    stop: &AtomicBool,
    on_event: &mut dyn FnMut(SessionEvent<'_>),
) -> Result<Vec<EpisodeOutcome>, SessionError> {
    let mut outcomes = Vec::new();
    for index in 0..session.episodes {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let start = session.start(index);
        on_event(SessionEvent::Starting { index, start });
        if !policy.ready() {
            break;
        }
        let outcome = recorder
            .record(rig, policy, &session.options(index), stop)
            .map_err(|source| SessionError {
                index,
                of: session.episodes,
                source,
            })?;
        on_event(SessionEvent::Finished {
            index,
            start,
            outcome: &outcome,
        });
        let quit = outcome.quit;
        outcomes.push(outcome);
        if quit {
            break;
        }
    }
    Ok(outcomes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_and_evaluation_starts_follow_the_episode_index() {
        let s = Session {
            source: Source::Scripted,
            operator: None,
            episodes: 3,
            seed: 17,
            eval: true,
            max_steps: 40,
            end_on_success: false,
        };
        assert_eq!(
            (s.start(0), s.start(1), s.start(2)),
            (Start::Eval(17), Start::Eval(0), Start::Eval(1))
        );
        let o = s.options(1);
        assert_eq!((o.seed, o.max_steps, o.end_on_success), (18, 40, false));
        let s = Session { eval: false, ..s };
        assert_eq!(s.start(2), Start::Seed(19));
    }
}
