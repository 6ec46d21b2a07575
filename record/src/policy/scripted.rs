//! A noisy expert for the sim tasks, planning from the sim's ground truth: reach moves the held
//! object over the target; pick goes above the object, down, closes and lifts; kitchen grasps the
//! pot's handle, carries it over the sink and lets go. Noise replaces a share of its actions with
//! random ones and jitters the rest, which (with the episode's time limit) sets its success rate:
//! the default gives about half, like the paper's behaviour-cloning data.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;

use crate::observation::Observation;
use crate::policy::{Policy, PolicyError};
use crate::rig::action::STEP_MM;
use fowm_sim::task::{TaskKind, TaskSpec};

/// The noise that gives about half successes within the task's time limit, as the paper's
/// behaviour-cloning data has. Measured on the sim rig in lockstep (`fowm record policy --task T
/// --episodes 200 --seed 0 --lockstep --size 64`): reach 48/100 of the reproduction's base data
/// at 1.0; pick 110/200 at 0.55 (177/200 at 0.4, 74/200 at 0.6); kitchen 109/200 at 0.3.
pub fn default_noise(kind: TaskKind) -> f32 {
    match kind {
        TaskKind::Reach => 1.0,
        TaskKind::Pick => 0.55,
        TaskKind::Kitchen => 0.3,
    }
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct NoisyExpert {
    spec: TaskSpec,
    noise: f32,
    rng: ChaCha12Rng,
}

impl NoisyExpert {
    /// An expert for `spec` with `noise` (0 = perfect, 1 = mostly random).
    pub fn new(spec: TaskSpec, noise: f32) -> Self {
        NoisyExpert {
            spec,
            noise,
            rng: ChaCha12Rng::seed_from_u64(0),
        }
    }

    fn expert(&self, obs: &Observation) -> Result<Vec<f32>, PolicyError> {
        let s = obs
            .truth
            .as_ref()
            .ok_or_else(|| PolicyError::NeedsTruth(self.name()))?;
        let ee = obs.proprio.ee_mm();
        let toward =
            |goal: [f32; 3]| [0, 1, 2].map(|k| ((goal[k] - ee[k]) / STEP_MM).clamp(-1.0, 1.0));
        let (open, close) = (1.0, -1.0);
        Ok(match self.spec.kind {
            TaskKind::Reach => {
                let c = s.target.map_or([ee[0], ee[1]], |t| t.centre);
                let g = s.objects[0].grip_offset;
                let a = toward([c[0] + g[0], c[1] + g[1], ee[2]]);
                vec![a[0], a[1]]
            }
            TaskKind::Pick | TaskKind::Kitchen => {
                let o = &s.objects[0];
                let held = s.held == Some(0);
                if !held {
                    let g = o.grip_point();
                    let grasp_z = if self.spec.kind == TaskKind::Pick {
                        o.position[2] + 30.0
                    } else {
                        g[2]
                    };
                    let off = (g[0] - ee[0]).hypot(g[1] - ee[1]);
                    let wide = obs.proprio.gripper_opening.get() > o.grip_width + 10.0;
                    if off > 4.0 || (!wide && ee[2] > grasp_z + 3.0) {
                        // Above the grasp point with the fingers open.
                        let a = toward([g[0], g[1], grasp_z + 60.0]);
                        vec![a[0], a[1], a[2], open]
                    } else if ee[2] > grasp_z + 3.0 {
                        let a = toward([g[0], g[1], grasp_z]);
                        vec![a[0], a[1], a[2], open]
                    } else {
                        vec![0.0, 0.0, 0.0, close]
                    }
                } else if self.spec.kind == TaskKind::Pick {
                    vec![0.0, 0.0, 1.0, close]
                } else {
                    let k = s.sink.map_or([ee[0], ee[1]], |k| k.centre);
                    let g = o.grip_offset;
                    let goal = [k[0] + g[0], k[1] + g[1], 220.0];
                    let a = toward(goal);
                    let there = (goal[0] - ee[0]).hypot(goal[1] - ee[1]) < 5.0;
                    vec![a[0], a[1], a[2], if there { open } else { close }]
                }
            }
        })
    }
}

impl Policy for NoisyExpert {
    fn name(&self) -> String {
        format!("scripted:noise={}", self.noise)
    }

    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha12Rng::seed_from_u64(seed ^ 0xE4_9E47);
    }

    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, PolicyError> {
        let mut a = self.expert(obs)?;
        if self.rng.random::<f32>() < self.noise * 0.6 {
            for v in &mut a {
                *v = self.rng.random_range(-1.0..1.0);
            }
        } else {
            for v in &mut a {
                let n: f32 = self.rng.random_range(-1.0..1.0) + self.rng.random_range(-1.0..1.0);
                *v = (*v + self.noise * 0.3 * n).clamp(-1.0, 1.0);
            }
        }
        Ok(a)
    }
}
