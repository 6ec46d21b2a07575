//! `fowm record bench`: can this PC record what a real rig produces? Two cameras at 30 fps and
//! robot state at 100 Hz are fed, in real time, to the same episode writer a recording uses, for
//! one episode; the writer runs on its own thread behind a one-second queue, as in a recording.
//! Reported: frames dropped because the writer fell behind (target 0), the writer's CPU as a
//! share of one core (target ≤ 50 %), MB/s written, per-frame write time (median, p99), and the
//! end-of-episode save time (target ≤ 1 s). Run twice: with 224×224 frames as the sim renders
//! them, and with 640×480 captures centre-cropped and resized first, as a RealSense gives them.

use std::sync::mpsc::{sync_channel, TrySendError};
use std::time::{Duration, Instant};

use fowm_schemas::{EpisodeId, EpisodeMeta, EpisodeStatus, Source, Timestamp};

use crate::episode::writer::EpisodeWriter;
use crate::episode::{now_ns, EpisodeError};
use fowm_camera::calibration::Intrinsics;
use fowm_camera::crop::SquareCrop;
use fowm_camera::frame::{Frame, PixelFormat, StreamKind, TimeDomain};
use fowm_sim::render::{render, Camera};
use fowm_sim::task::TaskSpec;
use fowm_xarm::report::RealReport;

/// One configuration's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecordBench {
    /// What was fed: `sim 224x224` or `640x480 cropped to 224x224`.
    pub input: String,
    /// Seconds recorded.
    pub seconds: f64,
    /// Frames offered (both cameras).
    pub frames: u64,
    /// Frames dropped because the writer's queue was full.
    pub dropped: u64,
    /// State messages written.
    pub states: u64,
    /// Writer thread CPU as a share of one core, %.
    pub cpu_percent: f64,
    /// File bytes per second of episode, MB/s.
    pub mb_per_s: f64,
    /// Median time to crop (if any), encode and write one frame, ms.
    pub frame_p50_ms: f64,
    /// 99th percentile of the same, ms.
    pub frame_p99_ms: f64,
    /// Time from the episode's end to a finished, synced file, s.
    pub save_s: f64,
}

enum Item {
    Frame(Box<Frame>),
    State(RealReport, u64),
}

fn thread_cpu() -> Duration {
    // CLOCK_THREAD_CPUTIME_ID through /proc: utime + stime of this thread, in clock ticks.
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: u64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0);
    Duration::from_millis(ticks * 10)
}

fn frames_sim(n: usize) -> Vec<Frame> {
    let spec = TaskSpec::parse("kitchen", "base").expect("valid task");
    let mut scene = spec.start(1);
    let mut out = Vec::new();
    for i in 0..n {
        let cam = if i % 2 == 0 {
            Camera::front(224)
        } else {
            Camera::top(224)
        };
        scene.update([300.0 + i as f32 * 2.0, 0.0, 250.0], 850.0);
        let img = render(&scene, &cam);
        out.push(frame(cam.name, 224, 224, img.rgb, cam.model().intrinsics));
    }
    out
}

fn frames_capture(n: usize) -> Vec<Frame> {
    // A textured 640x480 capture (gradients and a moving block), as detailed as a camera's.
    (0..n)
        .map(|i| {
            let mut rgb = Vec::with_capacity(640 * 480 * 3);
            for y in 0..480usize {
                for x in 0..640usize {
                    let block = (x + i * 7) % 160 < 60 && y % 120 < 50;
                    rgb.extend_from_slice(&[
                        (x / 3) as u8,
                        if block { 220 } else { (y / 2) as u8 },
                        // Sensor-like noise, different in every frame.
                        ((x * y + i * 31) % 251) as u8 ^ (noise(x, y, i) & 7),
                    ]);
                }
            }
            let k = Intrinsics {
                fx: 615.0,
                fy: 615.0,
                ppx: 320.0,
                ppy: 240.0,
                width: 640,
                height: 480,
            };
            frame(if i % 2 == 0 { "front" } else { "top" }, 640, 480, rgb, k)
        })
        .collect()
}

fn noise(x: usize, y: usize, i: usize) -> u8 {
    let mut h = (x as u64) << 32 ^ (y as u64) << 16 ^ i as u64;
    h = h.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    (h >> 56) as u8
}

fn frame(camera: &str, w: usize, h: usize, data: Vec<u8>, k: Intrinsics) -> Frame {
    Frame {
        camera: camera.into(),
        kind: StreamKind::Color,
        format: PixelFormat::Rgb8,
        width: w,
        height: h,
        stride: w * 3,
        data,
        frame_number: 0,
        device_time_ms: 0.0,
        domain: TimeDomain::Simulated,
        host_time_ns: 0,
        intrinsics: k,
        depth_units: 0.001,
    }
}

/// Records one `seconds`-long synthetic episode into `dir`; `capture` feeds 640×480 frames
/// that are cropped and resized first.
pub fn run(
    dir: &std::path::Path,
    seconds: f64,
    capture: bool,
) -> Result<RecordBench, EpisodeError> {
    // Enough distinct frames that compression cannot lean on repeats; each is stamped with its
    // frame number too, so no two frames written are the same.
    let pool = if capture {
        frames_capture(30)
    } else {
        frames_sim(30)
    };
    let crop = SquareCrop::new(640, 480, 224);
    let path = dir.join(format!(
        "bench-{}.mcap",
        if capture { "capture" } else { "sim" }
    ));
    let _ = std::fs::remove_file(&path);
    let cameras: Vec<fowm_schemas::CameraSpec> = ["front", "top"]
        .iter()
        .map(|n| fowm_schemas::CameraSpec {
            name: n.to_string(),
            width: Some(224),
            height: Some(224),
            device: Some("bench".into()),
        })
        .collect();
    let meta = EpisodeMeta {
        id: Some(EpisodeId::generate()),
        robot: Some("bench".into()),
        cameras: cameras.clone(),
        notes: Some("fowm record bench".into()),
        software_version: None,
        ..EpisodeMeta::new(
            "kitchen",
            Source::Scripted,
            "base",
            30.0,
            path.to_string_lossy(),
        )
    };
    let mut w = EpisodeWriter::create(&path, &meta, &cameras, &serde_json::json!({"bench": true}))?;
    let (tx, rx) = sync_channel::<Item>(2 * 30 + 100);
    let writer = std::thread::spawn(
        move || -> Result<(EpisodeWriter, Vec<f64>, u64, Duration), EpisodeError> {
            let cpu0 = thread_cpu();
            let mut times = Vec::new();
            let mut states = 0;
            while let Ok(item) = rx.recv() {
                match item {
                    Item::Frame(f) => {
                        let t = Instant::now();
                        let f = if capture {
                            crop.apply(&f).expect("the bench's frames fit the crop")
                        } else {
                            *f
                        };
                        w.image(&f, now_ns())?;
                        times.push(t.elapsed().as_secs_f64() * 1e3);
                    }
                    Item::State(r, at) => {
                        w.state(&r, at)?;
                        states += 1;
                    }
                }
            }
            Ok((w, times, states, thread_cpu().saturating_sub(cpu0)))
        },
    );
    let start = Instant::now();
    let (mut frames, mut dropped, mut tick) = (0u64, 0u64, 0u64);
    // 300 Hz ticks: frames every 10th (two cameras at 30 fps), state every 3rd (100 Hz).
    while start.elapsed().as_secs_f64() < seconds {
        let slot = start + Duration::from_secs_f64(tick as f64 / 300.0);
        if let Some(wait) = slot.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if tick % 10 == 0 {
            for c in 0..2 {
                let mut f = pool[(tick as usize / 10 * 2 + c) % pool.len()].clone();
                f.camera = if c == 0 { "front".into() } else { "top".into() };
                f.frame_number = tick / 10;
                for (b, v) in f.data.iter_mut().zip(f.frame_number.to_le_bytes()) {
                    *b = v;
                }
                frames += 1;
                if let Err(TrySendError::Full(_)) = tx.try_send(Item::Frame(Box::new(f))) {
                    dropped += 1;
                }
            }
        }
        if tick % 3 == 0 {
            let _ = tx.try_send(Item::State(RealReport::default(), now_ns()));
        }
        tick += 1;
    }
    drop(tx);
    let elapsed = start.elapsed().as_secs_f64();
    let (w, mut times, states, cpu) = writer.join().expect("the writer thread does not panic")?;
    let save = Instant::now();
    let mut done = meta.clone();
    done.status = EpisodeStatus::Complete;
    done.success = Some(false);
    done.ended_at = Some(Timestamp::now());
    let path = w.finish(&done)?;
    let save_s = save.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let _ = std::fs::remove_file(&path);
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        times
            .get(((times.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    Ok(RecordBench {
        input: if capture {
            "640x480 cropped to 224x224".into()
        } else {
            "sim 224x224".into()
        },
        seconds: elapsed,
        frames,
        dropped,
        states,
        cpu_percent: 100.0 * cpu.as_secs_f64() / elapsed,
        mb_per_s: bytes as f64 / 1e6 / elapsed,
        frame_p50_ms: pct(0.5),
        frame_p99_ms: pct(0.99),
        save_s,
    })
}
