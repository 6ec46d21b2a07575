//! One learner with its replay: draws each update's batch (all offline while there is no online
//! data; balanced halves, online first, once there is; with `replay.balanced=false`, one
//! prioritized draw over both buffers together), runs the agent's update and writes the
//! new priorities back to the buffer each half came from. Every random choice of update k is
//! seeded from (seed, k), so a run resumed from a checkpoint draws exactly what the uninterrupted
//! run would have.

use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use tch::Device;

use crate::config::TrainConfig;
use crate::data::replay::{concat, draw_union, window_batch, Draw, Prioritized};
use crate::model::agent::{Agent, UpdateStats};
use crate::model::laps::{Laps, Part};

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

/// The schedule steps of the `updates` updates after an episode of `steps` agent steps that
/// began at schedule step `base`: base + ⌊i/utd⌋ (the reference's `step + i // utd`), never past
/// the episode's last step.
pub fn episode_schedule(base: u64, steps: u64, updates: u64, utd: f64) -> Vec<u64> {
    (0..updates)
        .map(|i| base + ((i as f64 / utd).floor() as u64).min(steps.saturating_sub(1)))
        .collect()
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

    /// One offline update: its target EMA follows the schedule step, which advances by one.
    pub fn update(&mut self) -> UpdateStats {
        let counter = self.agent.schedule;
        let stats = self.update_counted(counter, &mut Laps::off());
        self.agent.schedule += 1;
        stats
    }

    /// The `updates` updates that follow an online episode of `steps` agent steps, as the
    /// reference schedules them: the i-th at schedule step base + ⌊i/utd⌋, then the schedule
    /// moves on by `steps`. Returns the mean total loss.
    pub fn update_after_episode(&mut self, steps: u64, updates: u64) -> f64 {
        let base = self.agent.schedule;
        let mut total = 0.0;
        for counter in episode_schedule(base, steps, updates, self.cfg.train.utd) {
            total += self.update_counted(counter, &mut Laps::off()).total;
        }
        self.agent.schedule = base + steps;
        total / updates.max(1) as f64
    }

    /// One update whose target EMA follows the reference's schedule step `counter` (see
    /// [`Agent::update_counted`]), each part timed by `laps`.
    pub fn update_counted(&mut self, counter: u64, laps: &mut Laps) -> UpdateStats {
        laps.restart();
        let seed = step_seed(self.cfg.train.seed, self.agent.step);
        let mut rng = ChaCha12Rng::seed_from_u64(seed);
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
                // One buffer in the reference: the offline one, online episodes added to it.
                let full = o.len() + self.offline.len() >= self.offline.capacity;
                let mut d = draw_union(&[o, &self.offline], b, full, &mut rng).into_iter();
                let (on, off) = (d.next().expect("online"), d.next().expect("offline"));
                [(true, on), (false, off)]
                    .into_iter()
                    .filter(|(_, d)| !d.indices.is_empty())
                    .collect()
            }
        };
        laps.lap(Part::ReplayDraw);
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
        laps.lap(Part::BatchAssembly);
        let stats = self.agent.update_counted(&batch, counter, laps);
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
        laps.lap(Part::HostCopies);
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn online_updates_follow_the_references_schedule_step() {
        // utd 2 after a 3-step episode begun at step 10: two updates per agent step, so the EMA
        // (even steps) runs on the 1st, 2nd, 5th and 6th, not on every other update.
        assert_eq!(
            episode_schedule(10, 3, 6, 2.0),
            vec![10, 10, 11, 11, 12, 12]
        );
        assert_eq!(episode_schedule(7, 4, 4, 1.0), vec![7, 8, 9, 10]);
        // A fractional utd never schedules past the episode.
        assert_eq!(episode_schedule(0, 3, 2, 0.5), vec![0, 2]);
    }
}
