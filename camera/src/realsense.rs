//! Intel RealSense through librealsense (≥ 2.56, found by pkg-config at build time), behind the
//! off-by-default `realsense` feature.
//!
//! The camera streams 640×480 RGB8 (and, if asked, Z16 depth) at 30 fps — sizes it really offers.
//! A capture thread owns the librealsense pipeline and copies each frame out of the driver's pool
//! at once (so the pool never starves and a slow consumer never makes the device drop frames);
//! [`FrameSource::next`] then centre-crops and resizes to the configured square with the
//! intrinsics rescaled ([`SquareCrop`]). Up to [`BUFFERED_SETS`] sets wait for the consumer; past
//! that, new sets are discarded and counted as drops. Capture
//! time is the frame's own timestamp when its domain is GlobalTime (the camera clock mapped onto
//! the host's, which is what lines frames up with robot state; turned on for every sensor that
//! supports it) and the host's arrival time otherwise. Frame-number gaps are counted as drops;
//! a frame the syncer hands over again is skipped, never stored twice.
//!
//! A recorded `.bag` plays through the same code ([`RealSenseConfig::bag`]), which is how the test
//! suite exercises this adapter without a camera.

use std::ffi::CString;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, DepthFrame, FrameEx};
use realsense_rust::kind::{Rs2Format, Rs2Option, Rs2StreamKind, Rs2TimestampDomain};
use realsense_rust::pipeline::{ActivePipeline, InactivePipeline};

use crate::calibration::Intrinsics;
use crate::crop::SquareCrop;
use crate::drops::{Arrival, FrameCounter};
use crate::frame::{Frame, FrameSet, PixelFormat, StreamKind, TimeDomain};
use crate::source::{CameraError, FrameSource};

/// How to open a RealSense camera.
#[derive(Debug, Clone, PartialEq)]
pub struct RealSenseConfig {
    /// The camera's name in the rig (`front`).
    pub name: String,
    /// The device's serial number; `None` takes the first one found.
    pub serial: Option<String>,
    /// Play this recorded `.bag` instead of a live device.
    pub bag: Option<PathBuf>,
    /// Capture width (a mode the device lists; 640 for D400 colour).
    pub width: usize,
    /// Capture height.
    pub height: usize,
    /// Frames per second.
    pub fps: usize,
    /// Also stream depth (Z16, same size).
    pub depth: bool,
    /// Side of the square images handed on (224 or 84).
    pub size: usize,
}

impl RealSenseConfig {
    /// 640×480 RGB8 at 30 fps, no depth, cropped to `size`, from the first device.
    pub fn new(name: &str, size: usize) -> Self {
        RealSenseConfig {
            name: name.to_string(),
            serial: None,
            bag: None,
            width: 640,
            height: 480,
            fps: 30,
            depth: false,
            size,
        }
    }
}

/// Frame sets buffered between the capture thread and the consumer (two seconds at 30 fps).
pub const BUFFERED_SETS: usize = 60;
/// How long opening a device may take (USB enumeration and the first configuration).
const OPEN_TIMEOUT: Duration = Duration::from_secs(15);

/// What the capture thread hands over: raw (uncropped) owned frames, or why it stopped.
type Captured = Result<Vec<Frame>, CameraError>;

/// An open RealSense camera (or a `.bag` playing).
pub struct RealSenseCamera {
    name: String,
    crop: SquareCrop,
    rx: Receiver<Captured>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    repeated: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl RealSenseCamera {
    /// Opens the device (or the bag) and starts streaming; configuration errors (no device, a
    /// mode it does not offer, a recording that is not there) come back here.
    pub fn open(cfg: RealSenseConfig) -> Result<Self, CameraError> {
        if let Some(bag) = &cfg.bag {
            if !bag.is_file() {
                return Err(CameraError::Configuration {
                    camera: cfg.name.clone(),
                    what: format!("playback of {}", bag.display()),
                    reason: "no such file".into(),
                });
            }
        }
        let (tx, rx) = mpsc::sync_channel(BUFFERED_SETS);
        let (ready_tx, ready_rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicU64::new(0));
        let repeated = Arc::new(AtomicU64::new(0));
        let thread_name = format!("realsense-{}", cfg.name);
        let thread = {
            let (thread_cfg, stop, dropped, repeated) =
                (cfg.clone(), stop.clone(), dropped.clone(), repeated.clone());
            std::thread::Builder::new()
                .name(thread_name)
                .spawn(move || {
                    // librealsense's context is not Send: it lives and dies on this thread.
                    let cfg = thread_cfg;
                    let (_context, pipeline) = match start(&cfg) {
                        Ok(p) => {
                            let _ = ready_tx.send(Ok(()));
                            p
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    capture(&cfg, pipeline, &tx, &stop, &dropped, &repeated);
                })
                .map_err(|e| CameraError::Configuration {
                    camera: cfg.name.clone(),
                    what: "a capture thread".into(),
                    reason: e.to_string(),
                })?
        };
        match ready_rx.recv_timeout(OPEN_TIMEOUT) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                stop.store(true, Ordering::Relaxed);
                return Err(CameraError::Configuration {
                    camera: cfg.name.clone(),
                    what: "streaming".into(),
                    reason: format!("the device did not start within {OPEN_TIMEOUT:?}"),
                });
            }
        }
        Ok(RealSenseCamera {
            name: cfg.name.clone(),
            crop: SquareCrop::new(cfg.width, cfg.height, cfg.size),
            rx,
            stop,
            dropped,
            repeated,
            thread: Some(thread),
        })
    }

    /// Frames the syncer handed over again (skipped, never delivered twice).
    pub fn repeated(&self) -> u64 {
        self.repeated.load(Ordering::Relaxed)
    }

    /// The crop recipe, for channel metadata.
    pub fn crop(&self) -> SquareCrop {
        self.crop
    }
}

impl Drop for RealSenseCamera {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Creates the context and pipeline for `cfg` and starts streaming.
fn start(cfg: &RealSenseConfig) -> Result<(Context, ActivePipeline), CameraError> {
    let conf_err = |what: &str, e: &dyn std::fmt::Display| CameraError::Configuration {
        camera: cfg.name.clone(),
        what: what.to_string(),
        reason: e.to_string(),
    };
    let context = Context::new().map_err(|e| conf_err("a librealsense context", &e))?;
    let pipeline = InactivePipeline::try_from(&context).map_err(|e| conf_err("a pipeline", &e))?;
    let mut rs = Config::new();
    if let Some(bag) = &cfg.bag {
        rs.enable_device_from_file(bag, false)
            .map_err(|e| conf_err(&format!("playback of {}", bag.display()), &e))?;
    } else if let Some(serial) = &cfg.serial {
        let c = CString::new(serial.as_str())
            .map_err(|e| conf_err(&format!("device {serial:?}"), &e))?;
        rs.enable_device_from_serial(&c)
            .map_err(|e| conf_err(&format!("device {serial}"), &e))?;
    }
    rs.disable_all_streams()
        .map_err(|e| conf_err("the stream list", &e))?;
    let mode = format!("{}x{} at {} fps", cfg.width, cfg.height, cfg.fps);
    rs.enable_stream(
        Rs2StreamKind::Color,
        None,
        cfg.width,
        cfg.height,
        Rs2Format::Rgb8,
        cfg.fps,
    )
    .map_err(|e| conf_err(&format!("colour RGB8 {mode}"), &e))?;
    if cfg.depth {
        rs.enable_stream(
            Rs2StreamKind::Depth,
            None,
            cfg.width,
            cfg.height,
            Rs2Format::Z16,
            cfg.fps,
        )
        .map_err(|e| conf_err(&format!("depth Z16 {mode}"), &e))?;
    }
    let wanted = format!("colour{} {mode}", if cfg.depth { " + depth" } else { "" });
    if !pipeline.can_resolve(&rs) {
        return Err(conf_err(
            &wanted,
            &"the device does not offer this mode (see rs-enumerate-devices)",
        ));
    }
    let pipeline = pipeline
        .start(Some(rs))
        .map_err(|e| conf_err(&wanted, &e))?;
    if cfg.bag.is_none() {
        // GlobalTime lines camera time up with the host clock; D400s default to it, but make
        // sure. A sensor that refuses keeps its own clock and frames are timed on arrival.
        for mut s in pipeline.profile().device().sensors() {
            if s.supports_option(Rs2Option::GlobalTimeEnabled) {
                if let Err(e) = s.set_option(Rs2Option::GlobalTimeEnabled, 1.0) {
                    log::warn!("camera {}: cannot enable global time: {e}", cfg.name);
                }
            }
        }
    }
    Ok((context, pipeline))
}

/// The capture loop: copies each new frame set out of librealsense and hands it over.
fn capture(
    cfg: &RealSenseConfig,
    mut pipeline: ActivePipeline,
    tx: &SyncSender<Captured>,
    stop: &AtomicBool,
    dropped: &AtomicU64,
    repeated: &AtomicU64,
) {
    let mut color = FrameCounter::default();
    while !stop.load(Ordering::Relaxed) {
        let composite = match pipeline.wait(Some(Duration::from_millis(100))) {
            Ok(c) => c,
            Err(realsense_rust::pipeline::FrameWaitError::DidTimeoutBeforeFrameArrival) => continue,
            Err(e) => {
                let _ = tx.send(Err(CameraError::Disconnected {
                    camera: cfg.name.clone(),
                    reason: e.to_string(),
                }));
                return;
            }
        };
        let colors = composite.frames_of_type::<ColorFrame>();
        let Some(c) = colors.first() else {
            continue;
        };
        match color.arrive(c.frame_number()) {
            Arrival::Repeat => {
                repeated.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Arrival::New { dropped: d } => {
                dropped.fetch_add(d, Ordering::Relaxed);
            }
        }
        let set = owned_set(cfg, c, composite.frames_of_type::<DepthFrame>().first());
        let failed = set.is_err();
        match tx.try_send(set) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => return,
        }
        if failed {
            return;
        }
    }
}

/// Copies a colour frame (and its depth) into owned, uncropped frames.
fn owned_set(
    cfg: &RealSenseConfig,
    c: &ColorFrame,
    d: Option<&DepthFrame>,
) -> Result<Vec<Frame>, CameraError> {
    if c.bits_per_pixel() != 24 {
        return Err(CameraError::BadFrame {
            camera: cfg.name.clone(),
            reason: format!(
                "colour frame has {} bits per pixel, not 24",
                c.bits_per_pixel()
            ),
        });
    }
    // SAFETY: see `bytes_of`.
    let bytes = bytes_of(unsafe { c.get_data() }, c.get_data_size());
    let mut frames = vec![owned(
        cfg,
        c,
        StreamKind::Color,
        PixelFormat::Rgb8,
        (c.width(), c.height(), c.stride()),
        bytes,
        0.001,
    )?];
    if let (true, Some(d)) = (cfg.depth, d) {
        let units = d.depth_units().unwrap_or(0.001);
        // SAFETY: see `bytes_of`.
        let bytes = bytes_of(unsafe { d.get_data() }, d.get_data_size());
        frames.push(owned(
            cfg,
            d,
            StreamKind::Depth,
            PixelFormat::Z16,
            (d.width(), d.height(), d.stride()),
            bytes,
            units,
        )?);
    }
    Ok(frames)
}

fn owned<F: FrameEx>(
    cfg: &RealSenseConfig,
    f: &F,
    kind: StreamKind,
    format: PixelFormat,
    (width, height, stride): (usize, usize, usize),
    data: Vec<u8>,
    depth_units: f32,
) -> Result<Frame, CameraError> {
    let host_now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let (domain, host_time_ns) = match f.timestamp_domain() {
        Rs2TimestampDomain::GlobalTime => (
            TimeDomain::GlobalTime,
            (f.timestamp() * 1e6).max(0.0) as u64,
        ),
        Rs2TimestampDomain::SystemTime => (TimeDomain::SystemTime, host_now),
        _ => (TimeDomain::HardwareClock, host_now),
    };
    let k = f
        .stream_profile()
        .intrinsics()
        .map_err(|e| CameraError::BadFrame {
            camera: cfg.name.clone(),
            reason: format!("no intrinsics: {e}"),
        })?;
    Ok(Frame {
        camera: cfg.name.clone(),
        kind,
        format,
        width,
        height,
        stride,
        data,
        frame_number: f.frame_number(),
        device_time_ms: f.timestamp(),
        domain,
        host_time_ns,
        intrinsics: Intrinsics {
            fx: k.fx(),
            fy: k.fy(),
            ppx: k.ppx(),
            ppy: k.ppy(),
            width: k.width(),
            height: k.height(),
        },
        depth_units,
    })
}

/// The bytes of an image frame, copied.
fn bytes_of(data: &std::os::raw::c_void, len: usize) -> Vec<u8> {
    // SAFETY: librealsense guarantees `get_data_size` bytes behind the frame's data pointer
    // while the frame is alive, and the frame outlives this copy.
    unsafe { std::slice::from_raw_parts(data as *const _ as *const u8, len) }.to_vec()
}

impl FrameSource for RealSenseCamera {
    fn cameras(&self) -> Vec<String> {
        vec![self.name.clone()]
    }

    fn next(&mut self, timeout: Duration) -> Result<FrameSet, CameraError> {
        let raw = match self.rx.recv_timeout(timeout) {
            Ok(r) => r?,
            Err(RecvTimeoutError::Timeout) => {
                return Err(CameraError::Timeout {
                    camera: self.name.clone(),
                    timeout,
                })
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(CameraError::Disconnected {
                    camera: self.name.clone(),
                    reason: "the capture thread stopped".into(),
                })
            }
        };
        let frames = raw
            .iter()
            .map(|f| self.crop.apply(f))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FrameSet { frames })
    }

    fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}
