//! Scripted exploration (the paper's "diverse" data): smooth random motion, now and then a
//! sustained push towards a random side that runs into the workspace boundary (the safety
//! envelope clamps it), and random gripper opening and closing.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;

use crate::observation::Observation;
use crate::policy::{Policy, PolicyError};
use fowm_sim::task::TaskSpec;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct Explore {
    spec: TaskSpec,
    rng: ChaCha12Rng,
    last: Vec<f32>,
    push: Option<(Vec<f32>, u32)>,
    gripper: f32,
}

impl Explore {
    /// Exploration in `spec`'s action space.
    pub fn new(spec: TaskSpec) -> Self {
        Explore {
            spec,
            rng: ChaCha12Rng::seed_from_u64(0),
            last: vec![0.0; spec.action_dim()],
            push: None,
            gripper: 1.0,
        }
    }
}

impl Policy for Explore {
    fn name(&self) -> String {
        "explore".into()
    }

    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha12Rng::seed_from_u64(seed ^ 0xE8_9107E);
        self.last = vec![0.0; self.spec.action_dim()];
        self.push = None;
        self.gripper = 1.0;
    }

    fn act(&mut self, _obs: &Observation) -> Result<Vec<f32>, PolicyError> {
        let dim = self.spec.action_dim();
        let moves = dim.min(3);
        if self.push.is_none() && self.rng.random_bool(0.08) {
            let dir: Vec<f32> = (0..moves)
                .map(|_| self.rng.random_range(-1.0..1.0))
                .collect();
            let n = dir.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-3);
            self.push = Some((
                dir.iter().map(|v| v / n).collect(),
                self.rng.random_range(6..14),
            ));
        }
        let mut a = vec![0.0; dim];
        match &mut self.push {
            Some((dir, left)) => {
                a[..moves].copy_from_slice(dir);
                *left -= 1;
                if *left == 0 {
                    self.push = None;
                }
            }
            None => {
                for (k, v) in a.iter_mut().enumerate().take(moves) {
                    *v = (0.6 * self.last[k] + 0.6 * self.rng.random_range(-1.0f32..1.0))
                        .clamp(-1.0, 1.0);
                }
            }
        }
        if dim == 4 {
            if self.rng.random_bool(0.1) {
                self.gripper = -self.gripper;
            }
            a[3] = self.gripper;
        }
        self.last = a.clone();
        Ok(a)
    }
}
