//! `fowm sim bench`: rendering frames/s on one core, and what the client achieves against the
//! simulated controller over loopback TCP on this machine — per-call round-trip latency, and the
//! servo streaming rate and its jitter at a 100 Hz schedule. Not a test: people run it to see what
//! their PC does.

use std::time::Instant;

use fowm_schemas::{MillimetresPerSecond, MillimetresPerSecond2};

use crate::arm::START_POSE;
use crate::{ControllerConfig, SimController};
use fowm_xarm::client::{ClientConfig, XArmClient, XarmError};
use fowm_xarm::envelope::{Envelope, EnvelopeConfig};
use fowm_xarm::pacer::Pacer;

/// Latency figures of one call, microseconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Latency {
    /// The call measured.
    pub call: &'static str,
    /// Calls made.
    pub n: usize,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
}

/// Servo streaming figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Streaming {
    /// The schedule, Hz.
    pub target_hz: f64,
    /// Steps sent per second, achieved.
    pub achieved_hz: f64,
    /// Median lateness of a step against its slot, ms.
    pub jitter_p50_ms: f64,
    /// 99th percentile lateness, ms.
    pub jitter_p99_ms: f64,
    /// Steps that missed their slot entirely (started after the next slot began).
    pub overruns: usize,
}

/// Rendering speed at one image size, on the calling thread (one core).
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSpeed {
    /// Image side, pixels.
    pub size: usize,
    /// Frames rendered.
    pub frames: usize,
    /// Frames per second.
    pub fps: f64,
}

/// Renders the front camera of a pick scene with distractors (the busiest scene) `frames` times
/// at `size`, moving the end-effector between frames so nothing is cached.
pub fn render_speed(size: usize, frames: usize) -> RenderSpeed {
    use crate::render::{render, Camera};
    let spec = crate::task::TaskSpec::parse("pick", "distractor").expect("valid task");
    let mut scene = spec.start(0);
    let cam = Camera::front(size);
    let start = Instant::now();
    let mut checksum = 0u64;
    for i in 0..frames.max(1) {
        let ee = scene.ee;
        scene.update([ee[0], ee[1], 250.0 + (i % 20) as f32], 850.0);
        checksum = checksum.wrapping_add(render(&scene, &cam).rgb[0] as u64);
    }
    std::hint::black_box(checksum);
    RenderSpeed {
        size,
        frames: frames.max(1),
        fps: frames.max(1) as f64 / start.elapsed().as_secs_f64(),
    }
}

/// All figures.
#[derive(Debug, Clone, PartialEq)]
pub struct SimBench {
    /// Rendering at 224 and 84 pixels.
    pub render: Vec<RenderSpeed>,
    /// Round trips per call.
    pub latency: Vec<Latency>,
    /// Servo streaming.
    pub streaming: Streaming,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

/// Runs the benchmark: `calls` round trips per call kind, then `seconds` of 100 Hz servo streaming.
pub fn run(calls: usize, seconds: f64) -> Result<SimBench, XarmError> {
    let sim = SimController::start(ControllerConfig {
        rich_port: None,
        real_port: None,
        ..ControllerConfig::loopback_any_port()
    })
    .map_err(|e| XarmError::Io {
        during: "starting the simulated controller",
        source: e,
    })?;
    let cfg = ClientConfig {
        command_port: sim.command_addr().port(),
        report_port: None,
        ..ClientConfig::new("127.0.0.1")
    };
    let envelope = Envelope::new(EnvelopeConfig::default())?;
    let mut c = XArmClient::connect(cfg, envelope)?;
    let mut latency = Vec::new();
    let mut time = |call: &'static str,
                    c: &mut XArmClient,
                    f: &dyn Fn(&mut XArmClient) -> Result<(), XarmError>|
     -> Result<(), XarmError> {
        let mut v = Vec::with_capacity(calls);
        for _ in 0..calls.max(1) {
            let t = Instant::now();
            f(c)?;
            v.push(t.elapsed().as_secs_f64() * 1e6);
        }
        v.sort_by(f64::total_cmp);
        latency.push(Latency {
            call,
            n: v.len(),
            p50_us: percentile(&v, 0.5),
            p99_us: percentile(&v, 0.99),
        });
        Ok(())
    };
    time("get_state", &mut c, &|c| c.state().map(drop))?;
    time("get_position", &mut c, &|c| c.position().map(drop))?;
    time("get_joint_angles", &mut c, &|c| c.joint_angles().map(drop))?;

    c.bring_up(1)?;
    let start = Instant::now();
    let steps = (seconds * 100.0).round().max(1.0) as usize;
    let mut late = Vec::with_capacity(steps);
    let mut overruns = 0;
    let mut pacer = Pacer::new(100.0);
    for i in 0..steps {
        let slot = pacer.wait();
        if slot.overrun {
            overruns += 1;
        }
        late.push(slot.late_ms);
        // A small circle around the start pose, as a teleoperator's stream might be.
        let a = i as f32 * 0.05;
        let target = [
            START_POSE[0] + 10.0 * a.cos(),
            START_POSE[1] + 10.0 * a.sin(),
            START_POSE[2],
            START_POSE[3],
            START_POSE[4],
            START_POSE[5],
        ];
        c.servo_to(
            target,
            MillimetresPerSecond(200.0),
            MillimetresPerSecond2(2000.0),
        )?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let _ = c.emergency_stop();
    late.sort_by(f64::total_cmp);
    Ok(SimBench {
        render: vec![
            render_speed(224, calls.clamp(10, 500)),
            render_speed(84, calls.clamp(10, 2000)),
        ],
        latency,
        streaming: Streaming {
            target_hz: 100.0,
            achieved_hz: steps as f64 / elapsed,
            jitter_p50_ms: percentile(&late, 0.5),
            jitter_p99_ms: percentile(&late, 0.99),
            overruns,
        },
    })
}
