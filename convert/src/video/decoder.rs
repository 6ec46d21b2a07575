//! Frames out of an MP4 at given times, as LeRobot's loader finds them: for each wanted time, the
//! frame whose presentation time is within [`TOLERANCE_S`] of it, or an error naming the file and
//! the time. `ffmpeg` seeks near the first wanted frame, decodes forward, keeps the frames between
//! the first and last wanted ones (their original timestamps kept), and hands them over as RGB.

use std::path::Path;
use std::process::{Command, Stdio};

use crate::video::codec;
use crate::ConvertError;

/// How far a frame's presentation time may be from the time asked for: LeRobot's `tolerance_s`.
pub const TOLERANCE_S: f64 = 1e-4;

/// Seconds before the first wanted frame that ffmpeg seeks to (it then decodes forward from the
/// keyframe before that point, so any GOP length works).
const SEEK_MARGIN_S: f64 = 1.0;

/// The index in `times` (sorted) of the frame within [`TOLERANCE_S`] of `t`.
pub fn frame_near(times: &[f64], t: f64) -> Option<usize> {
    let i = times.partition_point(|&x| x < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter(|&j| j < times.len())
        .min_by(|&a, &b| (times[a] - t).abs().total_cmp(&(times[b] - t).abs()))
        .filter(|&j| (times[j] - t).abs() < TOLERANCE_S)
}

/// The `width`×`height` RGB frames of the video at `path` shown at each of `wanted` (seconds,
/// increasing), where `times` are every frame's presentation times in the file
/// ([`frame_times`](crate::video::frame_times)). A wanted time with no frame within
/// [`TOLERANCE_S`] is refused, naming it.
pub fn frames_at(
    path: &Path,
    times: &[f64],
    wanted: &[f64],
    width: usize,
    height: usize,
) -> Result<Vec<Vec<u8>>, ConvertError> {
    if wanted.is_empty() {
        return Ok(Vec::new());
    }
    let mut picks = Vec::with_capacity(wanted.len());
    for &t in wanted {
        let j = frame_near(times, t).ok_or_else(|| {
            let end = times.last().copied().unwrap_or(0.0);
            ConvertError::video(
                path,
                format!(
                    "no frame within {TOLERANCE_S} s of t = {t:.6} s (its {} frames run from {:.6} to {end:.6} s)",
                    times.len(),
                    times.first().copied().unwrap_or(0.0)
                ),
            )
        })?;
        picks.push(j);
    }
    let (first, last) = (picks[0], *picks.iter().max().expect("not empty"));
    let (lo, hi) = (times[first] - TOLERANCE_S, times[last] + TOLERANCE_S);
    let filter = format!("select=between(t\\,{lo:.6}\\,{hi:.6})");
    let out = Command::new(codec::program("ffmpeg"))
        .args(["-hide_banner", "-nostdin", "-loglevel", "error"])
        .args(["-ss", &format!("{:.6}", (lo - SEEK_MARGIN_S).max(0.0))])
        .arg("-copyts")
        .arg("-i")
        .arg(path)
        .args(["-map", "0:v:0", "-vf", &filter, "-fps_mode", "passthrough"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:1"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| codec::missing("ffmpeg", &e))?;
    if !out.status.success() {
        return Err(ConvertError::video(
            path,
            format!(
                "ffmpeg could not decode it ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        ));
    }
    let frame = width * height * 3;
    let decoded = out.stdout.len() / frame.max(1);
    let expected = last - first + 1;
    if out.stdout.len() % frame.max(1) != 0 || decoded != expected {
        return Err(ConvertError::video(
            path,
            format!(
                "decoding {lo:.6}..{hi:.6} s gave {} bytes, not the {expected} frames of {width}×{height} the file's times promise",
                out.stdout.len()
            ),
        ));
    }
    Ok(picks
        .iter()
        .map(|&j| out.stdout[(j - first) * frame..(j - first + 1) * frame].to_vec())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_is_found_only_within_the_tolerance() {
        let times = [0.0, 0.1, 0.2, 0.3];
        assert_eq!(frame_near(&times, 0.2), Some(2));
        assert_eq!(frame_near(&times, 0.20005), Some(2));
        assert_eq!(frame_near(&times, 0.19995), Some(2));
        assert_eq!(frame_near(&times, 0.2002), None);
        assert_eq!(frame_near(&times, 0.4), None);
        assert_eq!(frame_near(&[], 0.0), None);
    }
}
