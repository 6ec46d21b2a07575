//! Policies: whatever chooses the actions a rig takes. The recorder records whichever policy
//! drives the rig; this module has the scripted ones (a noisy expert for the sim tasks, and
//! random exploration); teleoperation and learned policies implement the same trait.

pub mod explore;
pub mod scripted;
pub mod supervised;
pub mod teleop;

use crate::observation::Observation;
use fowm_sim::task::TaskSpec;

pub use explore::Explore;
pub use scripted::NoisyExpert;

/// What can go wrong choosing an action.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// The policy needs the sim's ground truth, and the rig has none (a real robot).
    #[error("policy {0} plans from the sim's ground truth, so it runs on the sim rig only")]
    NeedsTruth(String),
    /// A policy could not choose an action (a learned model given inputs it cannot take).
    #[error("policy {policy}: {why}")]
    Failed {
        /// The policy.
        policy: String,
        /// What went wrong.
        why: String,
    },
    /// A policy description that does not parse.
    #[error("unknown policy {given:?}: {why}")]
    Unknown {
        /// What was given.
        given: String,
        /// What is wrong with it.
        why: String,
    },
}

/// How an operator ended an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorVerdict {
    /// Marked a success (overrides the detector).
    Success,
    /// Marked a failure (overrides the detector).
    Failure,
    /// Thrown away: kept on disk, catalogued as aborted and tagged `discarded`.
    Discard,
    /// End this episode and record no more.
    Quit,
}

/// A policy.
pub trait Policy: Send {
    /// A description for episode metadata (`scripted:noise=0.3`).
    fn name(&self) -> String;
    /// Starts a new episode; `seed` makes its randomness reproducible.
    fn reset(&mut self, seed: u64);
    /// The action for `obs`, in the task's action space.
    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, PolicyError>;
    /// An operator's verdict on the episode, once given (teleoperation); scripted and learned
    /// policies never give one.
    fn verdict(&mut self) -> Option<OperatorVerdict> {
        None
    }
    /// Waits until the next episode may start; `false` ends the recording session. A
    /// teleoperator presses Enter (or q to quit); every other policy is always ready.
    fn ready(&mut self) -> bool {
        true
    }
}

/// Builds a policy from its description: `scripted[:noise=N]` or `explore`.
pub fn parse(desc: &str, spec: TaskSpec) -> Result<Box<dyn Policy>, PolicyError> {
    let unknown = |why: &str| PolicyError::Unknown {
        given: desc.to_string(),
        why: why.to_string(),
    };
    let (kind, args) = desc.split_once(':').unwrap_or((desc, ""));
    match kind {
        "scripted" => {
            let mut noise = scripted::default_noise(spec.kind);
            for kv in args.split(',').filter(|s| !s.is_empty()) {
                match kv.split_once('=') {
                    Some(("noise", v)) => {
                        noise = v
                            .parse::<f32>()
                            .ok()
                            .filter(|n| (0.0..=1.0).contains(n))
                            .ok_or_else(|| unknown("noise must be a number from 0 to 1"))?
                    }
                    _ => return Err(unknown("scripted takes noise=N")),
                }
            }
            Ok(Box::new(NoisyExpert::new(spec, noise)))
        }
        "explore" if args.is_empty() => Ok(Box::new(Explore::new(spec))),
        "checkpoint" => Err(unknown(
            "learned policies (checkpoint:DIR) are loaded by the fowm binary, not this crate",
        )),
        _ => Err(unknown(
            "policies are scripted[:noise=N], explore and checkpoint:RUN_DIR[@STEP]",
        )),
    }
}
