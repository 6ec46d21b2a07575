//! Camera streams as video (docs/lerobot-format.md): the codecs and the settings LeRobot writes
//! them with, an encoder that feeds raw frames to `ffmpeg` beside the rest of an export, a
//! probe that reads a file's stream and frame times with `ffprobe`, and a decoder that finds
//! frames at given times within LeRobot's tolerance. ffmpeg comes from Debian's
//! package (SVT-AV1, x264, dav1d), so nothing here links a codec.

pub mod codec;
pub mod decoder;
pub mod encoder;
pub mod probe;

pub use codec::{VideoCodec, VideoOptions};
pub use decoder::{frames_at, TOLERANCE_S};
pub use encoder::VideoEncoder;
pub use probe::{frame_times, probe, StreamInfo};

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` frames of `w`×`h` whose pixels say their frame number.
    fn frames(n: usize, w: usize, h: usize) -> Vec<Vec<u8>> {
        (0..n)
            .map(|k| {
                (0..w * h * 3)
                    .map(|i| ((i / 3 % w) * 2 + k * 20) as u8)
                    .collect()
            })
            .collect()
    }

    #[test]
    fn an_encoded_stream_holds_every_frame_at_k_over_fps() {
        let dir = tempfile::tempdir().unwrap();
        for codec in [VideoCodec::Av1, VideoCodec::H264] {
            let path = dir.path().join(format!("v/{codec}.mp4"));
            let mut e = VideoEncoder::create(&path, 96, 64, 5, &VideoOptions::new(codec)).unwrap();
            for f in frames(12, 96, 64) {
                e.push(f).unwrap();
            }
            assert_eq!(e.frames(), 12);
            let partial = e.partial_path().to_path_buf();
            assert_eq!(e.finish().unwrap(), path);
            assert!(!partial.exists());
            let info = probe(&path).unwrap();
            assert_eq!(
                (info.codec.as_str(), info.width, info.height, info.frames),
                (codec.name(), 96, 64, 12)
            );
            assert_eq!(info.pix_fmt, "yuv420p");
            assert_eq!(info.fps.0 as f64 / info.fps.1 as f64, 5.0);
            let times = frame_times(&path).unwrap();
            for (k, t) in times.iter().enumerate() {
                assert!(
                    (t - k as f64 / 5.0).abs() < 1e-6,
                    "{codec} frame {k} at {t}"
                );
            }
        }
    }

    #[test]
    fn a_wrong_frame_size_and_a_broken_file_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mp4");
        let mut e =
            VideoEncoder::create(&path, 64, 64, 5, &VideoOptions::new(VideoCodec::Av1)).unwrap();
        let err = e.push(vec![0; 10]).unwrap_err().to_string();
        assert!(err.contains("a.mp4") && err.contains("10 bytes"), "{err}");
        let partial = e.partial_path().to_path_buf();
        drop(e);
        assert!(!partial.exists(), "an unfinished encoder leaves no file");

        let junk = dir.path().join("junk.mp4");
        std::fs::write(&junk, b"not a video at all").unwrap();
        let err = probe(&junk).unwrap_err().to_string();
        assert!(err.contains("junk.mp4"), "{err}");
    }

    fn mse(a: &[u8], b: &[u8]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
            .sum::<f64>()
            / a.len() as f64
    }

    #[test]
    fn frames_come_back_at_their_times_and_a_time_past_the_end_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.mp4");
        let src = frames(12, 96, 64);
        let mut e =
            VideoEncoder::create(&path, 96, 64, 5, &VideoOptions::new(VideoCodec::H264)).unwrap();
        for f in &src {
            e.push(f.clone()).unwrap();
        }
        e.finish().unwrap();
        let times = frame_times(&path).unwrap();
        let got = frames_at(&path, &times, &[0.8, 1.0, 1.2, 2.2], 96, 64).unwrap();
        for (g, k) in got.iter().zip([4, 5, 6, 11]) {
            let own = mse(g, &src[k]);
            // Each decoded frame is its own source frame, not a neighbour.
            assert!(own < mse(g, &src[k - 1]) && own < 30.0, "frame {k}: {own}");
        }
        let err = frames_at(&path, &times, &[2.4], 96, 64)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("d.mp4") && err.contains("t = 2.400000"),
            "{err}"
        );
    }
}
