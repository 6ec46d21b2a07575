//! The RealSense adapter against librealsense itself, playing a synthetic `.bag` (written by
//! scripts/make-realsense-bag.py through librealsense's software device). Built only with the
//! `realsense` feature; `scripts/test` sets up the library and the recording and runs it.
#![cfg(feature = "realsense")]

use std::path::PathBuf;
use std::time::Duration;

use fowm_camera::realsense::{RealSenseCamera, RealSenseConfig};
use fowm_camera::{CameraError, FrameSource, PixelFormat, StreamKind, TimeDomain};

fn bag() -> PathBuf {
    let p = std::env::var_os("FOWM_TEST_REALSENSE_BAG")
        .expect("FOWM_TEST_REALSENSE_BAG names the synthetic recording; run through scripts/test");
    PathBuf::from(p)
}

fn config(size: usize) -> RealSenseConfig {
    RealSenseConfig {
        bag: Some(bag()),
        depth: true,
        fps: 6,
        ..RealSenseConfig::new("front", size)
    }
}

#[test]
fn plays_the_recording_cropped_resized_and_timed() {
    let mut cam = RealSenseCamera::open(config(224)).expect("open the recording");
    let mut sets = Vec::new();
    loop {
        match cam.next(Duration::from_secs(2)) {
            Ok(s) => sets.push(s),
            // The end of a recording: no more frames come.
            Err(CameraError::Timeout { .. }) => break,
            Err(e) => panic!("{e}"),
        }
        assert!(sets.len() < 100, "playback does not end");
    }
    // librealsense plays a .bag in real time and, on a starved machine, drops frames before the
    // adapter sees them (realsense-rust exposes no handle to turn real-time playback off). Those
    // drops are gaps like any other, so the checks below hold whichever frames arrive; they need
    // only a few of the 11.
    assert!(sets.len() >= 4, "only {} frame sets", sets.len());
    let numbers: Vec<u64> = sets
        .iter()
        .map(|s| s.get("front", StreamKind::Color).unwrap().frame_number)
        .collect();
    assert!(
        numbers.windows(2).all(|w| w[0] < w[1]),
        "each frame once, in order: {numbers:?}"
    );
    assert!(!numbers.contains(&6), "frame 6 is not in the recording");
    let gaps: u64 = numbers.windows(2).map(|w| w[1] - w[0] - 1).sum();
    assert_eq!(cam.dropped(), gaps, "every frame-number gap counted");
    // Frame 6 was never recorded, so there is always at least one gap to count.
    let spans_six =
        numbers.first().is_some_and(|&f| f < 6) && numbers.last().is_some_and(|&l| l > 6);
    assert!(!spans_six || gaps >= 1, "{numbers:?}");

    let side = 480.0f64;
    let scale = 224.0 / side;
    for s in &sets {
        let c = s.get("front", StreamKind::Color).unwrap();
        let n = c.frame_number;
        assert_eq!(
            (c.width, c.height, c.stride, c.format),
            (224, 224, 672, PixelFormat::Rgb8)
        );
        assert_eq!(c.domain, TimeDomain::GlobalTime);
        let want_ms = 1000.0 + n as f64 * 1000.0 / 6.0;
        assert!(
            (c.device_time_ms - want_ms).abs() < 1e-3,
            "{} vs {want_ms}",
            c.device_time_ms
        );
        assert_eq!(
            c.host_time_ns,
            (c.device_time_ms * 1e6) as u64,
            "GlobalTime is host time"
        );
        // Intrinsics follow the 480x480+80+0 crop and the resize to 224.
        let k = c.intrinsics;
        assert!((k.fx as f64 - 600.0 * scale).abs() < 1e-3 && (k.ppx as f64 - 112.0).abs() < 1e-3);
        assert!((k.ppy as f64 - 112.0).abs() < 1e-3 && k.width == 224);
        for ox in [0usize, 1, 57, 111, 223] {
            let p = c.rgb(ox, 100);
            assert_eq!(p[0], ((20 * n) & 255) as u8, "red carries the frame number");
            // Green is floor(0.4·column): the area filter averages the covered columns.
            let (a, b) = (80.0 + ox as f64 / scale, 80.0 + (ox + 1) as f64 / scale);
            let want = (a.floor() as usize..b.ceil() as usize)
                .map(|x| {
                    let w = (b.min(x as f64 + 1.0) - a.max(x as f64)).max(0.0);
                    (0.4 * x as f64).floor() * w
                })
                .sum::<f64>()
                / (b - a);
            assert!(
                (p[1] as f64 - want).abs() <= 1.0,
                "column {ox}: {} vs {want}",
                p[1]
            );
        }
        let d = s.get("front", StreamKind::Depth).expect("depth streamed");
        assert_eq!((d.width, d.format), (224, PixelFormat::Z16));
        for ox in 0..224 {
            // Nearest neighbour: exactly the source column's value, never a blend.
            let src = 80 + ((ox as f64 + 0.5) / scale) as u16;
            assert_eq!(d.depth_raw(ox, 50), 400 + src, "column {ox}");
        }
        let first = 480.0 + (0.5 / scale).floor() as f32;
        assert!(
            (d.depth_mm(0, 0).unwrap() - first).abs() < 1e-3,
            "depth units 0.001 m"
        );
    }
}

#[test]
fn bad_recordings_and_modes_are_named() {
    let missing = RealSenseCamera::open(RealSenseConfig {
        bag: Some(PathBuf::from("/nonexistent/episode.bag")),
        ..RealSenseConfig::new("front", 224)
    });
    match missing {
        Err(CameraError::Configuration { what, .. }) => {
            assert!(what.contains("/nonexistent/episode.bag"), "{what}")
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("opened a file that does not exist"),
    }
    let wrong_mode = RealSenseCamera::open(RealSenseConfig {
        width: 1280,
        height: 720,
        ..config(224)
    });
    match wrong_mode {
        Err(CameraError::Configuration { what, .. }) => {
            assert!(what.contains("1280x720"), "{what}")
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("the recording has no 1280x720 stream"),
    }
}
