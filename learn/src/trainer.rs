//! One learner with its replay: draws each update's batch (all offline while there is no online
//! data; balanced halves, online first, once there is; with `replay.balanced=false`, one
//! prioritized draw over both buffers together), runs the agent's update and writes the
//! new priorities back to the buffer each half came from. Every random choice of update k is
//! seeded from (seed, k), so a run resumed from a checkpoint draws exactly what the uninterrupted
//! run would have.

use rand::rngs::StdRng;
use rand::SeedableRng;
use tch::Device;

use crate::agent::{Agent, UpdateStats};
use crate::config::TrainConfig;
use crate::replay::{concat, draw_union, window_batch, Draw, Prioritized};

/// A learner with its offline and (when finetuning) online replay.
pub struct Trainer {
    /// The agent.
    pub agent: Agent,
    /// The offline data.
    pub offline: Prioritized,
    /// Online data, once finetuning runs.
    pub online: Option<Prioritized>,
    /// The configuration.
    pub cfg: TrainConfig,
    device: Device,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("step", &self.agent.step)
            .field("offline", &self.offline.len())
            .finish_non_exhaustive()
    }
}

/// The seed of update `step` of a run seeded `seed` (splitmix64 of both).
pub fn step_seed(seed: u64, step: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(step)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Trainer {
    /// A trainer of `agent` over `offline`.
    pub fn new(agent: Agent, offline: Prioritized, cfg: TrainConfig) -> Self {
        let device = agent.model.vars.device();
        Trainer {
            agent,
            offline,
            online: None,
            cfg,
            device,
        }
    }

    /// One update.
    pub fn update(&mut self) -> UpdateStats {
        let seed = step_seed(self.cfg.train.seed, self.agent.step);
        let mut rng = StdRng::seed_from_u64(seed);
        tch::manual_seed((seed >> 1) as i64);
        let (b, h) = (self.cfg.optim.batch_size, self.cfg.optim.horizon);
        let augment = self.cfg.replay.augment;
        let online = self.online.as_ref().filter(|o| !o.is_empty());
        // (from the online buffer?, what was drawn), online first as the reference concatenates.
        let draws: Vec<(bool, Draw)> = match online {
            None => vec![(false, self.offline.draw(b, &mut rng))],
            Some(o) if self.offline.is_empty() => vec![(true, o.draw(b, &mut rng))],
            Some(o) if self.cfg.replay.balanced => {
                let on = ((b as f64) * self.cfg.replay.online_ratio).round() as usize;
                let mut d = Vec::new();
                if on > 0 {
                    d.push((true, o.draw(on, &mut rng)));
                }
                if b > on {
                    d.push((false, self.offline.draw(b - on, &mut rng)));
                }
                d
            }
            // Not balanced: one prioritized draw over both, as if they were one buffer.
            Some(o) => {
                let mut d = draw_union(&[o, &self.offline], b, &mut rng).into_iter();
                let (on, off) = (d.next().expect("online"), d.next().expect("offline"));
                [(true, on), (false, off)]
                    .into_iter()
                    .filter(|(_, d)| !d.indices.is_empty())
                    .collect()
            }
        };
        let mut parts = Vec::new();
        for (is_online, d) in &draws {
            let buffer = match (is_online, online) {
                (true, Some(o)) => &o.buffer,
                _ => &self.offline.buffer,
            };
            parts.push(window_batch(buffer, d, h, augment, self.device, &mut rng));
        }
        let mut it = parts.into_iter();
        let first = it.next().expect("one part at least");
        let batch = match it.next() {
            Some(second) => concat(first, second),
            None => first,
        };
        let stats = self.agent.update(&batch);
        let mut at = 0;
        for (is_online, d) in draws {
            let n = d.indices.len();
            let p = &stats.priorities[at..at + n];
            if is_online {
                if let Some(o) = self.online.as_mut() {
                    o.update(&d.indices, p);
                }
            } else {
                self.offline.update(&d.indices, p);
            }
            at += n;
        }
        stats
    }
}
