//! The codecs a video export can write, with the settings LeRobot's own writer uses (AV1 from
//! SVT-AV1 at preset 12, a keyframe every 2 frames, 4:2:0), the `info.json` block that describes
//! them, and where the `ffmpeg` and `ffprobe` programs are found (docs/lerobot-format.md).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::ConvertError;

/// Frames between keyframes, as LeRobot writes (short, so a random frame decodes quickly).
pub const GOP: u32 = 2;
/// SVT-AV1's speed preset, as LeRobot writes.
pub const AV1_PRESET: u32 = 12;
/// The pixel format every stream is written in.
pub const PIX_FMT: &str = "yuv420p";

/// A video codec.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VideoCodec {
    /// AV1 through SVT-AV1 (`libsvtav1`): LeRobot's default.
    Av1,
    /// H.264 through x264 (`libx264`), without B-frames.
    H264,
}

impl VideoCodec {
    /// The stream's codec name, as ffprobe and PyAV report it and `info.json` records it.
    pub fn name(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "av1",
            VideoCodec::H264 => "h264",
        }
    }

    /// The ffmpeg encoder.
    pub fn encoder(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "libsvtav1",
            VideoCodec::H264 => "libx264",
        }
    }

    /// The default quality: LeRobot's CRF 30 for AV1; x264's own default of 23 for H.264.
    pub fn default_crf(self) -> u32 {
        match self {
            VideoCodec::Av1 => 30,
            VideoCodec::H264 => 23,
        }
    }

    /// The shortest side the encoder takes (SVT-AV1 refuses frames under 64 pixels).
    pub fn min_side(self) -> usize {
        match self {
            VideoCodec::Av1 => 64,
            VideoCodec::H264 => 16,
        }
    }

    /// The largest CRF the encoder takes.
    pub fn max_crf(self) -> u32 {
        match self {
            VideoCodec::Av1 => 63,
            VideoCodec::H264 => 51,
        }
    }
}

impl fmt::Display for VideoCodec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for VideoCodec {
    type Err = ConvertError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "av1" => Ok(VideoCodec::Av1),
            "h264" => Ok(VideoCodec::H264),
            other => Err(ConvertError::Options(format!(
                "unknown video codec {other:?}: av1 or h264"
            ))),
        }
    }
}

/// How camera streams are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct VideoOptions {
    /// The codec.
    pub codec: VideoCodec,
    /// Constant rate factor: lower is better quality and larger files.
    pub crf: u32,
}

impl VideoOptions {
    /// `codec` at its default quality.
    pub fn new(codec: VideoCodec) -> Self {
        VideoOptions {
            codec,
            crf: codec.default_crf(),
        }
    }

    /// Refuses a CRF the encoder would not take, and frame sizes 4:2:0 cannot hold.
    pub fn validate(&self, width: usize, height: usize) -> Result<(), ConvertError> {
        if self.crf > self.codec.max_crf() {
            return Err(ConvertError::Options(format!(
                "--crf {} is past {}'s range of 0 to {}",
                self.crf,
                self.codec,
                self.codec.max_crf()
            )));
        }
        if width % 2 == 1 || height % 2 == 1 {
            return Err(ConvertError::Options(format!(
                "video frames must have even sides for {PIX_FMT}, not {width}×{height}; choose \
                 another --image-size"
            )));
        }
        let min = self.codec.min_side();
        if width < min || height < min {
            return Err(ConvertError::Options(format!(
                "{} ({}) takes frames of at least {min}×{min} pixels, not {width}×{height}; \
                 choose a larger --image-size{}",
                self.codec,
                self.codec.encoder(),
                if self.codec == VideoCodec::Av1 {
                    " or --codec h264"
                } else {
                    ""
                }
            )));
        }
        Ok(())
    }

    /// The ffmpeg output options for a stream at `fps`: codec, quality, GOP, pixel format, and a
    /// track time base of `fps × 512` ticks per second, so frame k sits exactly at k/fps.
    pub fn ffmpeg_args(&self, fps: u32) -> Vec<String> {
        let mut a: Vec<String> = vec![
            "-c:v".into(),
            self.codec.encoder().into(),
            "-crf".into(),
            self.crf.to_string(),
            "-g".into(),
            GOP.to_string(),
            "-pix_fmt".into(),
            PIX_FMT.into(),
        ];
        match self.codec {
            VideoCodec::Av1 => a.extend(["-preset".into(), AV1_PRESET.to_string()]),
            // B-frames reorder presentation against decoding, which LeRobot's frame lookup
            // does not expect.
            VideoCodec::H264 => a.extend(["-bf".into(), "0".into()]),
        }
        a.extend(["-video_track_timescale".into(), (fps * 512).to_string()]);
        a
    }

    /// The `info` block of a video feature in `info.json`, with the keys LeRobot writes after
    /// probing its own files.
    pub fn info(&self, width: usize, height: usize, fps: u32) -> serde_json::Value {
        serde_json::json!({
            "video.height": height,
            "video.width": width,
            "video.codec": self.codec.name(),
            "video.pix_fmt": PIX_FMT,
            "video.is_depth_map": false,
            "video.fps": fps,
            "video.channels": 3,
            "video.g": GOP,
            "video.crf": self.crf,
            "video.preset": match self.codec { VideoCodec::Av1 => serde_json::json!(AV1_PRESET), VideoCodec::H264 => serde_json::Value::Null },
            "video.fast_decode": 0,
            "video.extra_options": {},
            "is_depth_map": false,
            "has_audio": false,
        })
    }
}

/// The program `name` (`ffmpeg` or `ffprobe`): `FOWM_FFMPEG` or `FOWM_FFPROBE` when set, else
/// found on `PATH`.
pub fn program(name: &str) -> PathBuf {
    let var = format!("FOWM_{}", name.to_ascii_uppercase());
    std::env::var_os(var).map_or_else(|| PathBuf::from(name), PathBuf::from)
}

/// The error for a program that would not start.
pub fn missing(name: &str, e: &std::io::Error) -> ConvertError {
    ConvertError::Tool {
        tool: program(name).display().to_string(),
        why: format!(
            "{e}; video export and import run ffmpeg (Debian's `ffmpeg` package, which \
             scripts/setup installs), or set FOWM_{} to the program",
            name.to_ascii_uppercase()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codecs_parse_and_refuse_what_the_encoder_would_not_take() {
        assert_eq!("av1".parse::<VideoCodec>().unwrap(), VideoCodec::Av1);
        assert!("vp9".parse::<VideoCodec>().is_err());
        let o = VideoOptions::new(VideoCodec::Av1);
        assert_eq!(o.crf, 30);
        assert!(o.validate(84, 84).is_ok());
        assert!(o.validate(85, 84).is_err(), "odd sides do not fit 4:2:0");
        let small = o.validate(48, 48).unwrap_err().to_string();
        assert!(
            small.contains("at least 64") && small.contains("h264"),
            "{small}"
        );
        assert!(VideoOptions::new(VideoCodec::H264).validate(48, 48).is_ok());
        let bad = VideoOptions {
            codec: VideoCodec::H264,
            crf: 60,
        };
        assert!(bad.validate(84, 84).is_err());
        let args = VideoOptions::new(VideoCodec::H264).ffmpeg_args(30);
        assert!(args.windows(2).any(|w| w == ["-bf", "0"]));
        assert!(args
            .windows(2)
            .any(|w| w == ["-video_track_timescale", "15360"]));
    }
}
