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

use crate::config::TrainConfig;
use crate::data::replay::Prioritized;
use crate::data::trainer::Trainer;
use crate::error::LearnError;
use crate::flops;
use crate::model::agent::Agent;
use crate::model::laps::Laps;
use crate::model::planner::Planner;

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
            env_names: Vec::new(),
            env_states: Vec::new(),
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
                crate::data::replay::window_batch(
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
            let pc = cfg.planner;
            flop = flops::plan_flops(&mc, &pc);
            let mut rng = ChaCha12Rng::seed_from_u64(1);
            let d = trainer.offline.draw(1, &mut rng);
            let one = crate::data::replay::window_batch(
                &trainer.offline.buffer,
                &d,
                1,
                false,
                device,
                &mut rng,
            );
            let model = &trainer.agent.model;
            let z = tch::no_grad(|| model.encode(&one.images, one.state.as_ref()));
            let mut planner = Planner::new(pc, cfg.loss.discount);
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
