//! What an MP4 holds, read by `ffprobe` without decoding: the video stream's codec, size, pixel
//! format and frame rate, and every frame's presentation time (from the packets, in presentation
//! order). The export checks its own files with it, and `convert check` checks any dataset's.

use std::path::Path;
use std::process::Command;

use crate::video::codec;
use crate::ConvertError;

/// The first video stream of a file.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamInfo {
    /// Codec name (`av1`, `h264`); empty when ffmpeg knows no such codec.
    pub codec: String,
    /// The container's tag for the codec (`av01`, `avc1`).
    pub codec_tag: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel format (`yuv420p`).
    pub pix_fmt: String,
    /// Average frame rate as a fraction.
    pub fps: (u64, u64),
    /// Frames (packets) counted in the stream.
    pub frames: u64,
}

fn run(path: &Path, args: &[&str]) -> Result<String, ConvertError> {
    let out = Command::new(codec::program("ffprobe"))
        .args(["-hide_banner", "-loglevel", "error"])
        .args(args)
        .arg(path)
        .output()
        .map_err(|e| codec::missing("ffprobe", &e))?;
    if !out.status.success() {
        let msg = String::from_utf8_lossy(&out.stderr).trim().to_string();
        return Err(ConvertError::video(
            path,
            if msg.is_empty() {
                format!("ffprobe failed ({})", out.status)
            } else {
                msg
            },
        ));
    }
    String::from_utf8(out.stdout)
        .map_err(|_| ConvertError::video(path, "ffprobe printed something that is not UTF-8"))
}

/// The first video stream of the file at `path`; an error names a file with none, or one
/// ffprobe cannot read (missing, truncated, not a video).
pub fn probe(path: &Path) -> Result<StreamInfo, ConvertError> {
    let text = run(
        path,
        &[
            "-select_streams",
            "v:0",
            "-count_packets",
            "-show_entries",
            "stream=codec_name,codec_tag_string,width,height,pix_fmt,avg_frame_rate,nb_read_packets",
            "-of",
            "json",
        ],
    )?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ConvertError::video(path, format!("ffprobe's answer is not JSON: {e}")))?;
    let s = v["streams"]
        .get(0)
        .ok_or_else(|| ConvertError::video(path, "the file has no video stream"))?;
    let text_of = |k: &str| s[k].as_str().unwrap_or_default().to_string();
    let int_of = |k: &str| -> u64 {
        s[k].as_u64()
            .or_else(|| s[k].as_str().and_then(|x| x.parse().ok()))
            .unwrap_or(0)
    };
    let rate = text_of("avg_frame_rate");
    let fps = rate
        .split_once('/')
        .and_then(|(n, d)| Some((n.parse().ok()?, d.parse().ok()?)))
        .unwrap_or((0, 1));
    Ok(StreamInfo {
        codec: text_of("codec_name"),
        codec_tag: text_of("codec_tag_string"),
        width: int_of("width") as u32,
        height: int_of("height") as u32,
        pix_fmt: text_of("pix_fmt"),
        fps,
        frames: int_of("nb_read_packets"),
    })
}

/// Every frame's presentation time in seconds, in presentation order.
pub fn frame_times(path: &Path) -> Result<Vec<f64>, ConvertError> {
    let text = run(
        path,
        &[
            "-select_streams",
            "v:0",
            "-show_entries",
            "packet=pts_time",
            "-of",
            "csv=p=0",
        ],
    )?;
    let mut times = Vec::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let t: f64 = line.trim_end_matches(',').parse().map_err(|_| {
            ConvertError::video(
                path,
                format!("a packet without a presentation time ({line:?})"),
            )
        })?;
        times.push(t);
    }
    times.sort_by(f64::total_cmp);
    Ok(times)
}
