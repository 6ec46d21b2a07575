//! Prioritised replay over the converter's buffers (docs/learning-algorithm.md §4): H-step
//! windows drawn with P(i) = p_i^α / Σ p^α (α 0.6) and importance weights (N·P(i))^−β normalised
//! by the batch maximum (β 0.4), new transitions at the current maximum priority, balanced
//! offline/online batches (the online half first, each half with its own distribution and
//! weights), draws with replacement until a buffer is full and without once it is, and the
//! random-shift image augmentation of the reference.

use rand::Rng;
use rand_chacha::ChaCha12Rng;
use tch::{Device, Kind, Tensor};

use fowm_convert::ReplayBuffer;

use crate::model::losses::Batch;

/// Priorities over a buffer's transitions.
#[derive(Debug, Clone)]
pub struct Prioritized {
    /// The data.
    pub buffer: ReplayBuffer,
    priorities: Vec<f64>,
    /// Transitions at which the buffer counts as full (`usize::MAX`: never).
    pub capacity: usize,
    /// α.
    pub alpha: f64,
    /// β.
    pub beta: f64,
}

/// Drawn indices with their importance weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// Transition indices (window starts).
    pub indices: Vec<usize>,
    /// (N·P(i))^−β / max over the draw.
    pub weights: Vec<f32>,
}

impl Prioritized {
    /// Every transition at priority 1 (the reference's start for an offline buffer).
    pub fn new(buffer: ReplayBuffer, alpha: f64, beta: f64) -> Self {
        let n = buffer.transitions();
        Prioritized {
            buffer,
            priorities: vec![1.0; n],
            capacity: usize::MAX,
            alpha,
            beta,
        }
    }

    /// An offline dataset as the reference loads one: actions clipped to ±(1 − 1e-5)
    /// ([`clip_dataset_actions`]), every priority 1, full at max(|data|, `max_buffer_size`).
    pub fn offline(mut buffer: ReplayBuffer, cfg: &crate::config::ReplayConfig) -> Self {
        clip_dataset_actions(&mut buffer);
        let n = buffer.transitions();
        Prioritized::new(buffer, cfg.per_alpha, cfg.per_beta)
            .with_capacity(n.max(cfg.max_buffer_size))
    }

    /// An online buffer as the reference's: full at `max_buffer_size` transitions.
    pub fn online(buffer: ReplayBuffer, cfg: &crate::config::ReplayConfig) -> Self {
        Prioritized::new(buffer, cfg.per_alpha, cfg.per_beta).with_capacity(cfg.max_buffer_size)
    }

    /// The same, full once it holds `capacity` transitions (the reference's offline buffer has
    /// max(|dataset|, max_buffer_size), its online one max_buffer_size).
    pub fn with_capacity(mut self, capacity: usize) -> Self {
        self.capacity = capacity;
        self
    }

    /// Whether the buffer is full, so draws are without replacement.
    pub fn is_full(&self) -> bool {
        self.len() >= self.capacity
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.priorities.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.priorities.is_empty()
    }

    /// The priority of transition `i`.
    pub fn priority(&self, i: usize) -> f64 {
        self.priorities[i]
    }

    /// Every priority, by transition (for checkpoints).
    pub fn priorities(&self) -> &[f64] {
        &self.priorities
    }

    /// Restores priorities saved by a checkpoint; their number must match the transitions.
    pub fn set_priorities(&mut self, p: Vec<f64>) -> Result<(), String> {
        if p.len() != self.priorities.len() {
            return Err(format!(
                "{} saved priorities for {} transitions (the data changed?)",
                p.len(),
                self.priorities.len()
            ));
        }
        self.priorities = p;
        Ok(())
    }

    /// The largest stored priority (1 while empty): what new transitions start at.
    pub fn max_priority(&self) -> f64 {
        self.priorities
            .iter()
            .copied()
            .reduce(f64::max)
            .unwrap_or(1.0)
    }

    /// Appends an episode's transitions at the current maximum of the stored priorities (1 while
    /// empty), as the reference computes it at each `add`: a maximum that later updates lowered
    /// is not remembered.
    pub fn push_episode(
        &mut self,
        ep: &fowm_convert::EpisodeSteps,
    ) -> Result<(), fowm_convert::ConvertError> {
        let p = self.max_priority();
        self.buffer.push_episode(ep)?;
        self.priorities.resize(self.buffer.transitions(), p);
        Ok(())
    }

    /// Writes new priorities back (the caller's |TD| sums plus 1e-6).
    pub fn update(&mut self, indices: &[usize], priorities: &[f64]) {
        for (&i, &p) in indices.iter().zip(priorities) {
            self.priorities[i] = p;
        }
    }

    /// `n` indices drawn by P(i) ∝ p_i^α, with replacement while the buffer is not full and
    /// without once it is, with their normalised IS weights.
    pub fn draw(&self, n: usize, rng: &mut ChaCha12Rng) -> Draw {
        draw_union(&[self], n, self.is_full(), rng)
            .pop()
            .expect("one draw per buffer")
    }
}

/// Clips every action of an offline dataset to ±(1 − 1e-5), as the reference does on loading one
/// (`data_clip_eps`): actions at exactly ±1 would put the AWR target on tanh's asymptote.
pub fn clip_dataset_actions(buffer: &mut ReplayBuffer) {
    const LIMIT: f32 = 1.0 - 1e-5;
    for a in &mut buffer.actions {
        *a = a.clamp(-LIMIT, LIMIT);
    }
}

/// `n` draws from several buffers as if they were one (the unbalanced ablation's offline data
/// plus online data): P(i) = p_i^α over the priorities of all of them, IS weights (N·P(i))^−β
/// with N their total size, max-normalised over all `n` draws; α and β are the first buffer's.
/// One [`Draw`] per buffer, in order, its indices that buffer's own (empty for a buffer not
/// drawn from). With `distinct` (a full buffer) no index is drawn twice: each draw is from the
/// priorities of those not drawn yet, as numpy's `choice(replace=False, p=...)`; the IS weights
/// still use the full distribution P, as the reference's. A draw larger than the data repeats.
pub fn draw_union(
    parts: &[&Prioritized],
    n: usize,
    distinct: bool,
    rng: &mut ChaCha12Rng,
) -> Vec<Draw> {
    let (alpha, beta) = (parts[0].alpha, parts[0].beta);
    let probs: Vec<f64> = parts
        .iter()
        .flat_map(|p| p.priorities.iter().map(|q| q.powf(alpha)))
        .collect();
    let total: f64 = probs.iter().sum();
    let mut cum = Vec::with_capacity(probs.len());
    let mut acc = 0.0;
    for p in &probs {
        acc += p / total;
        cum.push(acc);
    }
    let last = cum.len() - 1;
    let one = |rng: &mut ChaCha12Rng| {
        let u: f64 = rng.random::<f64>() * acc;
        cum.partition_point(|&c| c <= u).min(last)
    };
    let global: Vec<usize> = if distinct && n <= probs.len() {
        // The first occurrences in a stream of independent draws are distributed as draws from
        // the not-yet-drawn items (what numpy does, in rounds). Rare repeats when n ≪ N; when n
        // nears N, repeats get common, so the rest is drawn from a CDF of what is left.
        let mut seen = vec![false; probs.len()];
        let mut out = Vec::with_capacity(n);
        let mut misses = 0;
        while out.len() < n && misses < 4 * n + 64 {
            let i = one(rng);
            if seen[i] {
                misses += 1;
            } else {
                seen[i] = true;
                out.push(i);
            }
        }
        while out.len() < n {
            let left: Vec<usize> = (0..probs.len()).filter(|&i| !seen[i]).collect();
            let mass: f64 = left.iter().map(|&i| probs[i]).sum();
            let mut u = rng.random::<f64>() * mass;
            let mut pick = *left.last().expect("n <= N leaves one");
            for &i in &left {
                if u < probs[i] {
                    pick = i;
                    break;
                }
                u -= probs[i];
            }
            seen[pick] = true;
            out.push(pick);
        }
        out
    } else {
        (0..n).map(|_| one(rng)).collect()
    };
    let count = probs.len() as f64;
    let raw: Vec<f64> = global
        .iter()
        .map(|&i| (count * probs[i] / total).powf(-beta))
        .collect();
    let max = raw.iter().copied().fold(f64::MIN, f64::max);
    let mut out: Vec<Draw> = parts
        .iter()
        .map(|_| Draw {
            indices: Vec::new(),
            weights: Vec::new(),
        })
        .collect();
    for (&i, w) in global.iter().zip(&raw) {
        let (mut part, mut local) = (0, i);
        while local >= parts[part].len() {
            local -= parts[part].len();
            part += 1;
        }
        out[part].indices.push(local);
        out[part].weights.push((w / max) as f32);
    }
    out
}

/// Pixels of random shift for `image_size`-pixel images: the reference's int(size / 21), 4 at
/// 84 px, 3 at 64, 10 at 224.
pub fn shift_pad(image_size: i64) -> i64 {
    image_size / 21
}

/// Pads `images` [N, 3, S, S] by `pad` replicated pixels and crops each at its own random integer
/// offset in 0..=2·pad: the reference's shift augmentation (its `grid_sample` at whole-pixel
/// shifts samples pixel centres exactly, so the crop gives the same values).
pub fn random_shift(images: &Tensor, pad: i64, rng: &mut ChaCha12Rng) -> Tensor {
    let s = images.size();
    let (n, h, w) = (s[0], s[2], s[3]);
    let padded = images.pad([pad, pad, pad, pad], "replicate", None);
    let crops: Vec<Tensor> = (0..n)
        .map(|i| {
            let (dx, dy) = (rng.random_range(0..=2 * pad), rng.random_range(0..=2 * pad));
            padded.get(i).narrow(1, dy, h).narrow(2, dx, w)
        })
        .collect();
    Tensor::stack(&crops, 0)
}

/// Camera `cam`'s images of observations `obs` of `buf`: [len, 3, S, S] floats in 0..255, on
/// the CPU.
pub fn obs_images(buf: &ReplayBuffer, cam: usize, obs: &[usize]) -> Tensor {
    let size = buf.image_size as i64;
    let mut bytes = Vec::with_capacity(obs.len() * buf.image_bytes());
    for &o in obs {
        bytes.extend_from_slice(buf.image(cam, o));
    }
    Tensor::from_slice(&bytes)
        .reshape([obs.len() as i64, 3, size, size])
        .to_kind(Kind::Float)
}

/// The states of observations `obs` of `buf`: [len, D], on the CPU.
pub fn obs_states(buf: &ReplayBuffer, obs: &[usize]) -> Tensor {
    let mut v = Vec::with_capacity(obs.len() * buf.state_dim);
    for &o in obs {
        v.extend_from_slice(buf.state(o));
    }
    Tensor::from_slice(&v).reshape([obs.len() as i64, buf.state_dim as i64])
}

/// The H-step windows starting at `draw`'s indices, as a batch on `device`: o_0, o_1..o_H, a, r,
/// mask, done and the IS weights. Steps past the end of the buffer repeat its last transition;
/// the done flag at every episode's end masks them (and any step past a boundary) out of the
/// losses. Images are shifted when `augment` (each sample and time slice on its own).
pub fn window_batch(
    buf: &ReplayBuffer,
    draw: &Draw,
    horizon: i64,
    augment: bool,
    device: Device,
    rng: &mut ChaCha12Rng,
) -> Batch {
    let n_tr = buf.transitions();
    let b = draw.indices.len() as i64;
    let h = horizon as usize;
    let step = |i: usize, t: usize| (i + t).min(n_tr - 1);
    let size = buf.image_size as i64;
    let img = |cam: usize, obs: &[usize]| obs_images(buf, cam, obs);
    let first: Vec<usize> = draw.indices.iter().map(|&i| buf.obs_of(i)).collect();
    let next: Vec<Vec<usize>> = (0..h)
        .map(|t| {
            draw.indices
                .iter()
                .map(|&i| buf.obs_of(step(i, t)) + 1)
                .collect()
        })
        .collect();
    let mut images = Vec::new();
    let mut next_images = Vec::new();
    for cam in 0..buf.cameras.len() {
        let mut o0 = img(cam, &first);
        if augment {
            o0 = random_shift(&o0, shift_pad(size), rng);
        }
        images.push(o0.to_device(device));
        let slices: Vec<Tensor> = next
            .iter()
            .map(|obs| {
                let x = img(cam, obs);
                if augment {
                    random_shift(&x, shift_pad(size), rng)
                } else {
                    x
                }
            })
            .collect();
        next_images.push(Tensor::stack(&slices, 0).to_device(device));
    }
    let states = |obs: &[usize]| obs_states(buf, obs);
    let (state, next_state) = if buf.state_dim > 0 {
        let ns: Vec<Tensor> = next.iter().map(|o| states(o)).collect();
        (
            Some(states(&first).to_device(device)),
            Some(Tensor::stack(&ns, 0).to_device(device)),
        )
    } else {
        (None, None)
    };
    let per_step = |f: &dyn Fn(usize) -> Vec<f32>, width: i64| -> Tensor {
        let mut v = Vec::new();
        for t in 0..h {
            for &i in &draw.indices {
                v.extend(f(step(i, t)));
            }
        }
        Tensor::from_slice(&v)
            .reshape([horizon, b, width])
            .to_device(device)
    };
    let a_dim = buf.action_dim as i64;
    Batch {
        images,
        state,
        next_images,
        next_state,
        action: per_step(&|j| buf.action(j).to_vec(), a_dim),
        reward: per_step(&|j| vec![buf.rewards[j]], 1),
        mask: per_step(&|j| vec![buf.masks[j]], 1),
        done: per_step(
            &|j| vec![f32::from(u8::from(buf.dones[j] || j + 1 == n_tr))],
            1,
        ),
        weights: Tensor::from_slice(&draw.weights).to_device(device),
        // Unshifted, the same observation is the same frame and state wherever it appears.
        next_ids: (!augment).then(|| next.iter().flatten().map(|&o| o as i64).collect()),
    }
}

/// Concatenates two batches along the batch dimension (online first, then offline).
pub fn concat(a: Batch, b: Batch) -> Batch {
    let cat = |x: &Tensor, y: &Tensor, dim: i64| Tensor::cat(&[x, y], dim);
    Batch {
        images: a
            .images
            .iter()
            .zip(&b.images)
            .map(|(x, y)| cat(x, y, 0))
            .collect(),
        state: a
            .state
            .as_ref()
            .zip(b.state.as_ref())
            .map(|(x, y)| cat(x, y, 0)),
        next_images: a
            .next_images
            .iter()
            .zip(&b.next_images)
            .map(|(x, y)| cat(x, y, 1))
            .collect(),
        next_state: a
            .next_state
            .as_ref()
            .zip(b.next_state.as_ref())
            .map(|(x, y)| cat(x, y, 1)),
        action: cat(&a.action, &b.action, 1),
        reward: cat(&a.reward, &b.reward, 1),
        mask: cat(&a.mask, &b.mask, 1),
        done: cat(&a.done, &b.done, 1),
        weights: cat(&a.weights, &b.weights, 0),
        // t-major, each step's ids A's then B's; B's are another buffer's, so set apart.
        next_ids: match (&a.next_ids, &b.next_ids) {
            (Some(x), Some(y)) => {
                let h = a.action.size()[0] as usize;
                let (na, nb) = (x.len() / h, y.len() / h);
                Some(
                    (0..h)
                        .flat_map(|t| {
                            x[t * na..(t + 1) * na]
                                .iter()
                                .copied()
                                .chain(y[t * nb..(t + 1) * nb].iter().map(|v| v + (1 << 40)))
                        })
                        .collect(),
                )
            }
            _ => None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fowm_convert::EpisodeSteps;
    use rand::SeedableRng;

    /// An episode of `len` steps whose pixel values and states carry the observation number
    /// (from `obs`) and whose actions and rewards carry the transition number (from `tr`).
    fn episode(len: usize, obs: usize, tr: usize) -> EpisodeSteps {
        EpisodeSteps {
            env_names: Vec::new(),
            env_states: Vec::new(),
            id: format!("e{obs}"),
            path: "x".into(),
            fps: 5.0,
            cameras: vec!["front".into()],
            image_size: 8,
            state_dim: 2,
            action_dim: 1,
            observations: len + 1,
            images: vec![(0..=len)
                .flat_map(|k| vec![(obs + k) as u8; 8 * 8 * 3])
                .collect()],
            states: (0..=len).flat_map(|k| [(obs + k) as f32, 0.0]).collect(),
            actions: (0..len).map(|k| (tr + k) as f32).collect(),
            rewards: (0..len).map(|k| (tr + k) as f32).collect(),
            successes: vec![false; len],
            action_times_ns: vec![],
            worst_alignment_ns: 0,
        }
    }

    /// A buffer of `eps` such episodes of `len` steps each.
    fn buffer(eps: usize, len: usize) -> ReplayBuffer {
        let mut b = ReplayBuffer::empty(vec!["front".into()], 8, 2, 1, 5.0);
        for e in 0..eps {
            b.push_episode(&episode(len, e * (len + 1), e * len))
                .unwrap();
        }
        b
    }

    #[test]
    fn draws_follow_the_priorities() {
        let mut p = Prioritized::new(buffer(1, 4), 0.6, 0.4);
        p.update(&[0, 1, 2, 3], &[1.0, 2.0, 4.0, 8.0]);
        let mut rng = ChaCha12Rng::seed_from_u64(1);
        let n = 200_000;
        let d = p.draw(n, &mut rng);
        let mut counts = [0f64; 4];
        for &i in &d.indices {
            counts[i] += 1.0;
        }
        let probs: Vec<f64> = [1.0f64, 2.0, 4.0, 8.0]
            .iter()
            .map(|x| x.powf(0.6))
            .collect();
        let total: f64 = probs.iter().sum();
        // Pearson's χ² with 3 degrees of freedom: below 16.27 with 99.9 % probability.
        let chi2: f64 = (0..4)
            .map(|i| {
                let e = n as f64 * probs[i] / total;
                (counts[i] - e).powi(2) / e
            })
            .sum();
        assert!(chi2 < 16.27, "χ² = {chi2}, counts {counts:?}");
        // Weights: (N·P)^−β over the max; the rarest index has weight 1.
        let w0 = d.weights[d.indices.iter().position(|&i| i == 0).unwrap()];
        let w3 = d.weights[d.indices.iter().position(|&i| i == 3).unwrap()];
        assert!((w0 - 1.0).abs() < 1e-6);
        assert!((w3 as f64 - (probs[3] / probs[0]).powf(-0.4)).abs() < 1e-5);
    }

    #[test]
    fn a_union_draw_treats_two_buffers_as_one() {
        // Offline: 4 transitions at priority 1; online: 2 at priority 8.
        let off = Prioritized::new(buffer(1, 4), 0.6, 0.4);
        let mut on = Prioritized::new(buffer(1, 2), 0.6, 0.4);
        on.update(&[0, 1], &[8.0, 8.0]);
        let mut rng = ChaCha12Rng::seed_from_u64(4);
        let n = 100_000;
        let d = draw_union(&[&on, &off], n, false, &mut rng);
        assert_eq!(d.len(), 2);
        assert_eq!(d[0].indices.len() + d[1].indices.len(), n);
        assert!(d[0].indices.iter().all(|&i| i < 2) && d[1].indices.iter().all(|&i| i < 4));
        // P(online) = 2·8^0.6 / (2·8^0.6 + 4) ≈ 0.635, not the 1/3 of a size-proportional draw
        // nor the 1/2 of a balanced one.
        let p_on = 2.0 * 8f64.powf(0.6) / (2.0 * 8f64.powf(0.6) + 4.0);
        let got = d[0].indices.len() as f64 / n as f64;
        let sd = (p_on * (1.0 - p_on) / n as f64).sqrt();
        assert!(
            (got - p_on).abs() < 5.0 * sd,
            "online share {got}, expected {p_on}"
        );
        // IS weights normalised over the whole batch: the offline (rarer) ones are 1, the online
        // ones (N·P)^−β relative to them.
        assert!(d[1].weights.iter().all(|w| (w - 1.0).abs() < 1e-6));
        let want = 8f64.powf(-0.6 * 0.4) as f32;
        assert!(d[0].weights.iter().all(|w| (w - want).abs() < 1e-5));
    }

    #[test]
    fn windows_cross_episode_ends_masked_by_done() {
        let buf = buffer(2, 3);
        let mut rng = ChaCha12Rng::seed_from_u64(2);
        let draw = Draw {
            indices: vec![1, 4],
            weights: vec![1.0, 0.5],
        };
        let b = window_batch(&buf, &draw, 3, false, Device::Cpu, &mut rng);
        assert_eq!(b.action.size(), [3, 2, 1]);
        let a: Vec<f32> = Vec::try_from(b.action.flatten(0, -1)).unwrap();
        // Window from transition 1: transitions 1, 2, 3 (3 is in the next episode); from 4: 4, 5, 5.
        assert_eq!(a, vec![1.0, 4.0, 2.0, 5.0, 3.0, 5.0]);
        let done: Vec<f32> = Vec::try_from(b.done.flatten(0, -1)).unwrap();
        assert_eq!(done, vec![0.0, 0.0, 1.0, 1.0, 0.0, 1.0]);
        let m: Vec<f32> =
            Vec::try_from(crate::model::losses::loss_mask(&b.done).flatten(0, -1)).unwrap();
        // Step 2 of the first window is in the next episode, of the second past the buffer's end.
        assert_eq!(
            m,
            vec![1.0, 1.0, 1.0, 1.0, 0.0, 0.0],
            "steps after an episode's end are masked"
        );
        // o_0 of transition 1 is observation 1; its next observations 2, 3 (episode 0's last).
        let first: Vec<f32> =
            Vec::try_from(b.images[0].select(1, 0).select(1, 0).select(1, 0)).unwrap();
        assert_eq!(first, vec![1.0, 5.0]);
        let next: Vec<f32> = Vec::try_from(
            b.next_images[0]
                .select(2, 0)
                .select(2, 0)
                .select(2, 0)
                .flatten(0, -1),
        )
        .unwrap();
        assert_eq!(next, vec![2.0, 6.0, 3.0, 7.0, 5.0, 7.0]);
        let s: Vec<f32> = Vec::try_from(b.state.unwrap().select(1, 0)).unwrap();
        assert_eq!(s, vec![1.0, 5.0]);
    }

    #[test]
    fn shifts_move_whole_images_by_at_most_the_pad() {
        let img = Tensor::arange(2 * 3 * 8 * 8, (Kind::Float, Device::Cpu)).reshape([2, 3, 8, 8]);
        let mut rng = ChaCha12Rng::seed_from_u64(3);
        let out = random_shift(&img, 4, &mut rng);
        assert_eq!(out.size(), [2, 3, 8, 8]);
        // Every output pixel is some input pixel of the same image and channel (replicate pad).
        for i in 0..2 {
            let src: Vec<f32> = Vec::try_from(img.get(i).get(1).flatten(0, -1)).unwrap();
            let dst: Vec<f32> = Vec::try_from(out.get(i).get(1).flatten(0, -1)).unwrap();
            assert!(dst.iter().all(|v| src.contains(v)));
        }
    }

    #[test]
    fn new_episodes_start_at_the_maximum_priority() {
        let mut p = Prioritized::new(buffer(1, 3), 0.6, 0.4);
        p.update(&[1], &[7.5]);
        let extra = episode(2, 0, 0);
        p.push_episode(&extra).unwrap();
        assert_eq!(p.len(), 5);
        assert_eq!((p.priority(3), p.priority(4)), (7.5, 7.5));
    }

    #[test]
    fn new_episodes_start_at_the_current_maximum_not_a_past_one() {
        let mut p = Prioritized::new(buffer(1, 3), 0.6, 0.4);
        p.update(&[0], &[9.0]);
        // The 9 is written over: the reference's max is taken over what is stored now.
        p.update(&[0], &[0.5]);
        p.push_episode(&episode(2, 0, 0)).unwrap();
        assert_eq!((p.priority(3), p.priority(4)), (1.0, 1.0));
        assert_eq!(Prioritized::new(buffer(0, 0), 0.6, 0.4).max_priority(), 1.0);
    }

    #[test]
    fn a_full_buffer_is_drawn_without_replacement() {
        let mut rng = ChaCha12Rng::seed_from_u64(8);
        let not_full = Prioritized::new(buffer(2, 5), 0.6, 0.4);
        assert!(!not_full.is_full());
        let d = not_full.draw(10, &mut rng);
        let distinct = |d: &Draw| {
            let mut v = d.indices.clone();
            v.sort();
            v.dedup();
            v.len()
        };
        assert!(distinct(&d) < 10, "with replacement while not full");
        let full = Prioritized::new(buffer(2, 5), 0.6, 0.4).with_capacity(10);
        assert!(full.is_full());
        for _ in 0..50 {
            assert_eq!(distinct(&full.draw(10, &mut rng)), 10);
        }
        // Two of three by priority without replacement: P({i, j}) = p_i p_j/(1 − p_i) +
        // p_j p_i/(1 − p_j), with p the α-powered priorities normalised.
        let mut three = Prioritized::new(buffer(1, 3), 1.0, 0.4).with_capacity(3);
        three.update(&[0, 1, 2], &[1.0, 2.0, 5.0]);
        let p = [0.125, 0.25, 0.625];
        let n = 40_000;
        let mut pairs = 0usize;
        for _ in 0..n {
            let d = three.draw(2, &mut rng);
            assert_ne!(d.indices[0], d.indices[1]);
            if !d.indices.contains(&2) {
                pairs += 1;
            }
        }
        let want = p[0] * p[1] / (1.0 - p[0]) + p[1] * p[0] / (1.0 - p[1]);
        let got = pairs as f64 / n as f64;
        let sd = (want * (1.0 - want) / n as f64).sqrt();
        assert!(
            (got - want).abs() < 5.0 * sd,
            "P({{0, 1}}) {got}, expected {want}"
        );
    }

    #[test]
    fn the_shift_pad_is_the_references_share_of_the_image() {
        assert_eq!(
            (shift_pad(84), shift_pad(64), shift_pad(224), shift_pad(8)),
            (4, 3, 10, 0)
        );
        // 8-pixel images get no shift at all (a fixed 4-pixel pad would move them).
        let buf = buffer(2, 3);
        let draw = Draw {
            indices: vec![0, 2, 4],
            weights: vec![1.0; 3],
        };
        let mut rng = ChaCha12Rng::seed_from_u64(5);
        let plain = window_batch(&buf, &draw, 2, false, Device::Cpu, &mut rng);
        let shifted = window_batch(&buf, &draw, 2, true, Device::Cpu, &mut rng);
        assert!(plain.images[0].equal(&shifted.images[0]));
        assert!(plain.next_images[0].equal(&shifted.next_images[0]));
    }

    #[test]
    fn offline_actions_are_clipped_as_the_reference_loads_them() {
        let mut b = ReplayBuffer::empty(vec!["front".into()], 8, 2, 1, 5.0);
        let mut ep = episode(3, 0, 0);
        ep.actions = vec![1.0, -1.0, 0.25];
        b.push_episode(&ep).unwrap();
        let cfg = crate::config::TrainConfig::resolve("cpu", &[])
            .unwrap()
            .replay;
        let p = Prioritized::offline(b, &cfg);
        assert_eq!(p.buffer.actions, vec![1.0 - 1e-5, -(1.0 - 1e-5), 0.25]);
        assert_eq!(p.capacity, 10_000, "max(|data|, max_buffer_size)");
    }
}
