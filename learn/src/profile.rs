//! Where an update's time goes. [`Laps`] is a stopwatch threaded through the update (replay,
//! batch assembly, the losses, both backward passes, the optimisers, the target's EMA): each
//! `lap` gives the time since the previous one to a [`Part`]. Switched off (the default in every
//! loop) a lap is one branch; switched on it reads the clock, after waiting for the GPU where
//! there is one, so each part is charged for its own kernels. [`profile`] runs an update, a plan
//! or the pretraining loop under it, optionally beside busy threads ([`Load`]), and reports the
//! parts with the achieved GFLOP/s against this machine's measured matmul peak; `fowm learn
//! profile` prints that.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use tch::Device;

use fowm_convert::{EpisodeSteps, ReplayBuffer};

use crate::agent::Agent;
use crate::config::TrainConfig;
use crate::error::LearnError;
use crate::flops;
use crate::planner::Planner;
use crate::replay::Prioritized;
use crate::trainer::Trainer;

/// A part of one update, in the order an update runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Part {
    /// The prioritised draw of window starts (CDF over the buffer, IS weights).
    ReplayDraw,
    /// Gathering the drawn windows into tensors (uint8 to float, shifts, stacking).
    BatchAssembly,
    /// Copying the batch to the device.
    HostToDevice,
    /// The target encoder on o_1..o_H (no gradient).
    TargetEncoder,
    /// The online encoder on o_1..o_H for the TD target (no gradient).
    EncoderNoGrad,
    /// The online encoder on o_0 (with gradient).
    EncoderForward,
    /// Dynamics and reward heads through the H-step latent rollout.
    Rollout,
    /// The online Q ensemble on all H latents.
    QEnsemble,
    /// V and the target Qs (TD target, V's target).
    ValueHeads,
    /// The loss arithmetic (masks, ρ weights, sums).
    Losses,
    /// Backward through the heads down to the encoder's output.
    HeadsBackward,
    /// Backward through the encoder.
    EncoderBackward,
    /// The model's gradient-norm clip.
    Clip,
    /// The model's Adam step.
    Adam,
    /// The policy's loss, backward, clip and Adam.
    Policy,
    /// The target's EMA.
    TargetEma,
    /// Results read back to the host (losses, priorities) and written to the buffers.
    HostCopies,
}

impl Part {
    /// Every part, in update order.
    pub const ALL: [Part; 17] = [
        Part::ReplayDraw,
        Part::BatchAssembly,
        Part::HostToDevice,
        Part::TargetEncoder,
        Part::EncoderNoGrad,
        Part::EncoderForward,
        Part::Rollout,
        Part::QEnsemble,
        Part::ValueHeads,
        Part::Losses,
        Part::HeadsBackward,
        Part::EncoderBackward,
        Part::Clip,
        Part::Adam,
        Part::Policy,
        Part::TargetEma,
        Part::HostCopies,
    ];

    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Part::ReplayDraw => "replay draw",
            Part::BatchAssembly => "batch assembly",
            Part::HostToDevice => "host to device",
            Part::TargetEncoder => "target encoder (o1..oH)",
            Part::EncoderNoGrad => "online encoder, no grad (o1..oH)",
            Part::EncoderForward => "online encoder forward (o0)",
            Part::Rollout => "dynamics + reward rollout",
            Part::QEnsemble => "Q ensemble",
            Part::ValueHeads => "V, target Qs",
            Part::Losses => "loss arithmetic",
            Part::HeadsBackward => "backward: heads",
            Part::EncoderBackward => "backward: encoder",
            Part::Clip => "grad-norm clip",
            Part::Adam => "Adam (model)",
            Part::Policy => "policy step (loss, backward, Adam)",
            Part::TargetEma => "target EMA",
            Part::HostCopies => "host copies, priority write-back",
        }
    }
}

/// A stopwatch over the parts of updates; off unless made with [`Laps::on`].
#[derive(Debug)]
pub struct Laps {
    on: Option<Device>,
    last: Instant,
    totals: Vec<(Part, f64, u64)>,
}

impl Default for Laps {
    fn default() -> Self {
        Laps::off()
    }
}

impl Laps {
    /// A stopwatch that records nothing.
    pub fn off() -> Self {
        Laps {
            on: None,
            last: Instant::now(),
            totals: Vec::new(),
        }
    }

    /// A stopwatch timing work on `device` (synchronising a GPU at every lap).
    pub fn on(device: Device) -> Self {
        Laps {
            on: Some(device),
            last: Instant::now(),
            totals: Vec::new(),
        }
    }

    /// Whether it records.
    pub fn is_on(&self) -> bool {
        self.on.is_some()
    }

    fn sync(&self) {
        if let Some(Device::Cuda(i)) = self.on {
            tch::Cuda::synchronize(i as i64);
        }
    }

    /// Starts timing from now (time since the last lap is given to nobody).
    pub fn restart(&mut self) {
        if self.on.is_some() {
            self.sync();
            self.last = Instant::now();
        }
    }

    /// Gives the time since the previous lap to `part`.
    pub fn lap(&mut self, part: Part) {
        if self.on.is_none() {
            return;
        }
        self.sync();
        let now = Instant::now();
        let ms = (now - self.last).as_secs_f64() * 1e3;
        self.last = now;
        match self.totals.iter_mut().find(|(p, _, _)| *p == part) {
            Some((_, t, n)) => {
                *t += ms;
                *n += 1;
            }
            None => self.totals.push((part, ms, 1)),
        }
    }

    /// Total milliseconds per part, in update order (parts never lapped are left out).
    pub fn totals(&self) -> Vec<(Part, f64)> {
        let mut v: Vec<(Part, f64)> = self.totals.iter().map(|(p, t, _)| (*p, *t)).collect();
        v.sort_by_key(|(p, _)| *p);
        v
    }

    /// Forgets every total.
    pub fn clear(&mut self) {
        self.totals.clear();
        self.restart();
    }
}

/// What `fowm learn profile` times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum What {
    /// One update on one cached batch (compute only).
    Update,
    /// Planning calls.
    Plan,
    /// The pretraining loop: replay draw, batch assembly and update, on a buffer of synthetic
    /// episodes the size of the demo's reach data (50 episodes of 13 steps).
    PretrainLoop,
}

/// Busy threads that compete for the cores while something is measured (`--load N`), as the
/// sim, the cameras and the recorder do during a trial. They stop when dropped.
#[derive(Debug)]
pub struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Load {
    /// `n` threads spinning on arithmetic (no allocation, no I/O).
    pub fn spawn(n: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..n)
            .map(|i| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1.0f64 + i as f64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = (x * 1.000_000_1).sqrt() + 0.5;
                        }
                        std::hint::black_box(x);
                    }
                })
            })
            .collect();
        Load { stop, threads }
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// One profile's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Profile {
    /// The configuration.
    pub config: String,
    /// What was timed.
    pub what: What,
    /// Calls timed.
    pub calls: usize,
    /// Median milliseconds per call.
    pub median_ms: f64,
    /// Mean milliseconds per call per part (update and loop; empty for plan).
    pub parts: Vec<(String, f64)>,
    /// FLOP of one call, from the architecture.
    pub flop: f64,
    /// This machine's float32 matmul rate in the same run, GFLOP/s.
    pub matmul_peak_gflops: f64,
    /// libtorch's intra-op threads for the encoders.
    pub threads: i32,
    /// libtorch's intra-op threads for everything else (equal to `threads` without a split).
    pub head_threads: i32,
    /// Busy threads running beside the measurement.
    pub load: usize,
}

impl Profile {
    /// GFLOP/s achieved at the median time.
    pub fn achieved_gflops(&self) -> f64 {
        self.flop / (self.median_ms / 1e3) / 1e9
    }
}

/// A buffer of `episodes` random episodes of `steps` steps each in the layout of `cfg` (one
/// camera when it uses images, a 4-value state, 4 actions), for timing replay and assembly.
pub fn synthetic_buffer(cfg: &TrainConfig, episodes: usize, steps: usize) -> ReplayBuffer {
    let cams = if cfg.model.use_images { 1 } else { 0 };
    let size = cfg.model.image_size as usize;
    let mut rng = ChaCha12Rng::seed_from_u64(3);
    let names: Vec<String> = (0..cams).map(|i| format!("cam{i}")).collect();
    let mut buf = ReplayBuffer::empty(names.clone(), size, 4, 4, 5.0);
    for e in 0..episodes {
        let obs = steps + 1;
        let ep = EpisodeSteps {
            id: format!("synthetic-{e}"),
            path: "synthetic".into(),
            fps: 5.0,
            cameras: names.clone(),
            image_size: size,
            state_dim: 4,
            action_dim: 4,
            observations: obs,
            images: (0..cams)
                .map(|_| {
                    (0..obs * size * size * 3)
                        .map(|_| rng.random::<u8>())
                        .collect()
                })
                .collect(),
            states: (0..obs * 4).map(|_| rng.random::<f32>()).collect(),
            actions: (0..steps * 4)
                .map(|_| rng.random::<f32>() * 2.0 - 1.0)
                .collect(),
            rewards: (0..steps).map(|_| rng.random::<f32>()).collect(),
            successes: vec![false; steps],
            action_times_ns: vec![],
            worst_alignment_ns: 0,
        };
        buf.push_episode(&ep)
            .expect("a consistent synthetic episode");
    }
    buf
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Profiles `what` for `config` on `device`: `iters` timed calls after a warm-up, with `load`
/// busy threads beside them.
pub fn profile(
    config: &str,
    what: What,
    device: Device,
    iters: usize,
    load: usize,
) -> Result<Profile, LearnError> {
    let cfg = TrainConfig::resolve(config, &[])?;
    let cams = usize::from(cfg.model.use_images);
    let mc = cfg.model_config(cams, Some(4), 4);
    let peak = flops::matmul_peak(device);
    tch::manual_seed(0);
    let agent = Agent::new(mc.clone(), cfg.agent_config(), device)?;
    // The size of the demo's reach data: 50 episodes, 631 transitions.
    let buffer = synthetic_buffer(&cfg, 50, 13);
    let mut trainer = Trainer::new(
        agent,
        Prioritized::offline(buffer, &cfg.replay),
        cfg.clone(),
    );
    let (b, h) = (cfg.optim.batch_size as i64, cfg.optim.horizon);
    let _load = Load::spawn(load);
    let iters = iters.max(1);
    let mut laps = Laps::on(device);
    let mut times = Vec::with_capacity(iters);
    let flop;
    match what {
        What::Update | What::PretrainLoop => {
            flop = flops::update_flops(&mc, b, h);
            // Update: one cached batch, drawn once; the loop draws and assembles every time.
            let cached = (what == What::Update).then(|| {
                let mut rng = ChaCha12Rng::seed_from_u64(1);
                let d = trainer.offline.draw(cfg.optim.batch_size, &mut rng);
                crate::replay::window_batch(
                    &trainer.offline.buffer,
                    &d,
                    h,
                    cfg.replay.augment,
                    device,
                    &mut rng,
                )
            });
            for i in 0..iters + 3 {
                if i == 3 {
                    laps.clear();
                }
                let t = Instant::now();
                match &cached {
                    Some(batch) => {
                        laps.restart();
                        let counter = trainer.agent.step;
                        trainer.agent.update_counted(batch, counter, &mut laps);
                    }
                    None => {
                        let counter = trainer.agent.step;
                        trainer.update_counted(counter, &mut laps);
                    }
                }
                if let Device::Cuda(d) = device {
                    tch::Cuda::synchronize(d as i64);
                }
                if i >= 3 {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
        What::Plan => {
            let pc = cfg.planner_config();
            flop = flops::plan_flops(&mc, &pc);
            let mut rng = ChaCha12Rng::seed_from_u64(1);
            let d = trainer.offline.draw(1, &mut rng);
            let one = crate::replay::window_batch(
                &trainer.offline.buffer,
                &d,
                1,
                false,
                device,
                &mut rng,
            );
            let model = &trainer.agent.model;
            let z = tch::no_grad(|| model.encode(&one.images, one.state.as_ref()));
            let mut planner = Planner::new(pc);
            for i in 0..iters + 3 {
                let t = Instant::now();
                let p = planner.plan(model, &z, i == 0, true);
                let _ = p.action.to_device(Device::Cpu);
                if i >= 3 {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
    }
    let n = times.len() as f64;
    Ok(Profile {
        config: config.to_string(),
        what,
        calls: times.len(),
        median_ms: median(times),
        parts: laps
            .totals()
            .into_iter()
            .map(|(p, t)| (p.name().to_string(), t / n))
            .collect(),
        flop,
        matmul_peak_gflops: peak,
        threads: crate::runtime::ThreadSplit::current()
            .map_or(tch::get_num_threads(), |s| s.encoder),
        head_threads: tch::get_num_threads(),
        load,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_charge_each_part_its_own_time_and_off_records_nothing() {
        let mut laps = Laps::on(Device::Cpu);
        std::thread::sleep(std::time::Duration::from_millis(20));
        laps.lap(Part::Adam);
        std::thread::sleep(std::time::Duration::from_millis(5));
        laps.lap(Part::ReplayDraw);
        laps.lap(Part::Adam);
        let t = laps.totals();
        assert_eq!(t[0].0, Part::ReplayDraw, "update order, not lap order");
        assert!(t[0].1 >= 5.0 && t[0].1 < 20.0, "{t:?}");
        assert!(t[1].1 >= 20.0, "{t:?}");
        let mut off = Laps::off();
        off.lap(Part::Adam);
        assert!(off.totals().is_empty() && !off.is_on());
    }
}
