//! One owned camera frame, as every source emits it: the pixels copied out of the driver's pool,
//! their format and size, and the timing a recorder needs (frame number, device time and its
//! domain, host arrival time).

/// The largest frame side any reader decodes, pixels. Cameras deliver at most 1920 a side; the cap
/// only stops a damaged image header from making a decoder allocate gigabytes.
pub const MAX_SIDE: usize = 8192;

use crate::calibration::Intrinsics;

/// Which stream a frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StreamKind {
    /// Colour.
    Color,
    /// Depth, aligned or not, in [`PixelFormat::Z16`].
    Depth,
}

/// How the bytes of a frame are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// 3 bytes per pixel, R G B.
    Rgb8,
    /// 3 bytes per pixel, B G R.
    Bgr8,
    /// 2 bytes per pixel, little-endian depth in units of the frame's `depth_units` metres.
    Z16,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
            PixelFormat::Z16 => 2,
        }
    }

    /// The encoding name Foxglove's `RawImage` uses.
    pub fn encoding(self) -> &'static str {
        match self {
            PixelFormat::Rgb8 => "rgb8",
            PixelFormat::Bgr8 => "bgr8",
            PixelFormat::Z16 => "16UC1",
        }
    }
}

/// The clock a device timestamp is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TimeDomain {
    /// The camera's own clock: not comparable with the host clock.
    HardwareClock,
    /// The host clock when the frame arrived (used when no hardware metadata is available).
    SystemTime,
    /// The hardware clock mapped onto the host clock: the one to sync with robot state.
    GlobalTime,
    /// The sim's clock, already the host's.
    Simulated,
}

impl TimeDomain {
    /// A stable name for files and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            TimeDomain::HardwareClock => "hardware_clock",
            TimeDomain::SystemTime => "system_time",
            TimeDomain::GlobalTime => "global_time",
            TimeDomain::Simulated => "simulated",
        }
    }
}

/// One frame, owning its pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The camera's name in the rig (`front`, `top`).
    pub camera: String,
    /// Colour or depth.
    pub kind: StreamKind,
    /// Pixel layout.
    pub format: PixelFormat,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Bytes per row (at least `width * bytes_per_pixel`).
    pub stride: usize,
    /// The pixels, `stride * height` bytes.
    pub data: Vec<u8>,
    /// The device's frame counter.
    pub frame_number: u64,
    /// Capture time on `domain`'s clock, milliseconds.
    pub device_time_ms: f64,
    /// The clock of `device_time_ms`.
    pub domain: TimeDomain,
    /// Host time when the frame was taken from the driver, nanoseconds since the Unix epoch.
    pub host_time_ns: u64,
    /// Intrinsics of this image (after any crop and resize).
    pub intrinsics: Intrinsics,
    /// Metres per depth unit (depth frames; RealSense's default is 0.001).
    pub depth_units: f32,
}

impl Frame {
    /// The RGB value at (x, y) of a colour frame (BGR is swapped into RGB).
    ///
    /// # Panics
    /// On a depth frame or coordinates outside the image.
    pub fn rgb(&self, x: usize, y: usize) -> [u8; 3] {
        assert!(x < self.width && y < self.height, "pixel outside the frame");
        let i = y * self.stride + x * 3;
        let p = &self.data[i..i + 3];
        match self.format {
            PixelFormat::Rgb8 => [p[0], p[1], p[2]],
            PixelFormat::Bgr8 => [p[2], p[1], p[0]],
            PixelFormat::Z16 => panic!("rgb() on a depth frame"),
        }
    }

    /// The raw depth value at (x, y) of a depth frame; 0 means no reading.
    ///
    /// # Panics
    /// On a colour frame or coordinates outside the image.
    pub fn depth_raw(&self, x: usize, y: usize) -> u16 {
        assert!(x < self.width && y < self.height, "pixel outside the frame");
        assert_eq!(
            self.format,
            PixelFormat::Z16,
            "depth_raw() on a colour frame"
        );
        let i = y * self.stride + x * 2;
        u16::from_le_bytes([self.data[i], self.data[i + 1]])
    }

    /// Depth at (x, y) in millimetres, `None` where the camera has no reading.
    pub fn depth_mm(&self, x: usize, y: usize) -> Option<f32> {
        match self.depth_raw(x, y) {
            0 => None,
            d => Some(d as f32 * self.depth_units * 1000.0),
        }
    }

    /// The pixels packed without row padding (`width * bytes_per_pixel` per row).
    pub fn packed(&self) -> Vec<u8> {
        let row = self.width * self.format.bytes_per_pixel();
        if row == self.stride {
            return self.data.clone();
        }
        let mut out = Vec::with_capacity(row * self.height);
        for y in 0..self.height {
            out.extend_from_slice(&self.data[y * self.stride..y * self.stride + row]);
        }
        out
    }
}

/// The frames of one capture instant: a colour frame per camera, plus depth where the camera has it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameSet {
    /// The frames, colour before depth for each camera.
    pub frames: Vec<Frame>,
}

impl FrameSet {
    /// The frame of `camera` and `kind`, if this set has one.
    pub fn get(&self, camera: &str, kind: StreamKind) -> Option<&Frame> {
        self.frames
            .iter()
            .find(|f| f.camera == camera && f.kind == kind)
    }
}
