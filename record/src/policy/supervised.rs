//! An operator watching another policy act (a learned model on a real robot): each control step
//! the keys pressed since the last one are read first. x aborts the episode (its file is kept,
//! catalogued as aborted and tagged `discarded`), q or Esc ends it and stops recording, y or n
//! end it marked a success or a failure (overriding the detector); any other key is ignored and
//! the policy acts. Between episodes [`wait_between`] holds until Enter (go on) or q (stop).

use crate::observation::Observation;
use crate::policy::teleop::{Key, KeySource};
use crate::policy::{OperatorVerdict, Policy, PolicyError};

/// `inner` acting under an operator's keys.
pub struct Supervised<'a> {
    inner: &'a mut dyn Policy,
    keys: &'a mut dyn KeySource,
    verdict: Option<OperatorVerdict>,
}

impl<'a> Supervised<'a> {
    /// `inner`, watched through `keys`.
    pub fn new(inner: &'a mut dyn Policy, keys: &'a mut dyn KeySource) -> Self {
        Supervised {
            inner,
            keys,
            verdict: None,
        }
    }
}

/// What each key does during an episode.
pub const KEYS_HELP: &str = "x abort this episode, q stop, y/n end it as a success/failure";

impl Policy for Supervised<'_> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn reset(&mut self, seed: u64) {
        self.verdict = None;
        self.inner.reset(seed);
    }

    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, PolicyError> {
        for k in self.keys.poll() {
            let v = match k {
                Key::Char('x') => OperatorVerdict::Discard,
                Key::Char('q') | Key::Esc => OperatorVerdict::Quit,
                Key::Char('y') => OperatorVerdict::Success,
                Key::Char('n') => OperatorVerdict::Failure,
                _ => continue,
            };
            // The first decisive key wins; later ones in the same batch are ignored.
            self.verdict.get_or_insert(v);
        }
        self.inner.act(obs)
    }

    fn verdict(&mut self) -> Option<OperatorVerdict> {
        self.verdict.take().or_else(|| self.inner.verdict())
    }
}

/// Waits for the operator between episodes: Enter goes on (`true`), q or Esc stops (`false`),
/// other keys are ignored; a closed key source stops.
pub fn wait_between(keys: &mut dyn KeySource) -> bool {
    loop {
        match keys.wait() {
            Some(Key::Enter) => return true,
            Some(Key::Esc) | Some(Key::Char('q')) | None => return false,
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::teleop::ScriptedKeys;

    struct Constant(usize);

    impl Policy for Constant {
        fn name(&self) -> String {
            "constant".into()
        }
        fn reset(&mut self, _seed: u64) {}
        fn act(&mut self, _obs: &Observation) -> Result<Vec<f32>, PolicyError> {
            self.0 += 1;
            Ok(vec![0.5, -0.5])
        }
    }

    #[test]
    fn keys_become_verdicts_and_the_policy_still_acts() {
        let mut inner = Constant(0);
        let mut keys = ScriptedKeys::new(vec![
            vec![],
            vec![Key::Char('z')],
            vec![Key::Char('x'), Key::Char('y')],
            vec![Key::Char('n')],
        ]);
        let mut s = Supervised::new(&mut inner, &mut keys);
        use fowm_schemas::{Millimetres, Radians};
        let obs = Observation {
            proprio: crate::observation::Proprio {
                ee: [Millimetres(300.0), Millimetres(0.0), Millimetres(250.0)],
                rpy: [Radians(0.0); 3],
                gripper_opening: Millimetres(40.0),
                gripper_command: Millimetres(40.0),
            },
            views: vec![],
            truth: None,
            environment: None,
        };
        assert_eq!(s.name(), "constant");
        assert_eq!(s.act(&obs).unwrap(), [0.5, -0.5]);
        assert_eq!(s.verdict(), None);
        s.act(&obs).unwrap();
        assert_eq!(s.verdict(), None, "other keys do nothing");
        s.act(&obs).unwrap();
        assert_eq!(
            s.verdict(),
            Some(OperatorVerdict::Discard),
            "the first key wins"
        );
        assert_eq!(s.verdict(), None, "a verdict is given once");
        s.reset(0);
        s.act(&obs).unwrap();
        assert_eq!(s.verdict(), Some(OperatorVerdict::Failure));
        assert_eq!(inner.0, 4);
    }

    #[test]
    fn between_episodes_enter_goes_on_and_q_stops() {
        let mut keys =
            ScriptedKeys::new(vec![vec![Key::Char('a')], vec![Key::Enter], vec![Key::Esc]]);
        assert!(wait_between(&mut keys));
        assert!(!wait_between(&mut keys));
        assert!(!wait_between(&mut keys), "no more keys: stop");
    }
}
