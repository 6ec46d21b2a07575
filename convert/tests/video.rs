//! Video export: LeRobot 0.6 itself loads our MP4 video features offline, with both of its video
//! backends, and gets the PNG export's values exactly and its frames within the codec's loss
//! (PSNR ≥ 35 dB at the default quality); delta windows and episode filtering work over video;
//! a grown selection appends new video files; and our validator names a broken or missing MP4.

use std::path::Path;

use fowm_catalog::{Catalog, Home};
use fowm_convert::lerobot::check;
use fowm_convert::lerobot::export::{export, ExportMode, ExportOptions};
use fowm_convert::video::{VideoCodec, VideoOptions};
use fowm_convert::Selection;
use fowm_testkit::python::run_lerobot_python;

const FRONT: &str = "observation.images.front";

/// LeRobot's view of `video` against `png`: the script's JSON line, after asserting it passed.
fn lerobot_compare(video: &Path, png: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_lerobot_video.py");
    let o = run_lerobot_python(&[script.as_os_str(), video.as_os_str(), png.as_os_str()]);
    assert!(
        o.status.success(),
        "LeRobot on {}:\n{}\n{}",
        video.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let last = o
        .stdout
        .split(|&b| b == b'\n')
        .rfind(|l| !l.is_empty())
        .unwrap()
        .to_vec();
    serde_json::from_slice(&last).unwrap()
}

fn video_export(catalog: &Catalog, sel: &Selection, out: &Path, codec: VideoCodec) -> ExportMode {
    let mut o = ExportOptions::new(out);
    o.video = Some(VideoOptions::new(codec));
    export(catalog, sel, &o, &mut |_, _| {}).unwrap().mode
}

#[test]
fn video_exports_load_in_lerobot_within_the_psnr_bound_and_append() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "kitchen", "base", 3, 10, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let sel = Selection::Query("task=kitchen".into());
    let png = tmp.path().join("png");
    export(&catalog, &sel, &ExportOptions::new(&png), &mut |_, _| {}).unwrap();

    for codec in [VideoCodec::Av1, VideoCodec::H264] {
        let out = tmp.path().join(codec.name());
        assert_eq!(video_export(&catalog, &sel, &out, codec), ExportMode::New);
        let mp4 = out.join(format!("videos/{FRONT}/chunk-000/file-000.mp4"));
        assert!(mp4.is_file(), "{}", mp4.display());
        let info: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
        let features = info["features"].as_object().unwrap();
        assert!(
            features.values().all(|f| f["dtype"] != "image"),
            "no camera is left as an image feature"
        );
        let f = &info["features"][FRONT];
        assert_eq!(f["dtype"], "video");
        assert_eq!(f["shape"], serde_json::json!([84, 84, 3]));
        assert_eq!(f["info"]["video.codec"], codec.name());
        assert_eq!(f["info"]["video.pix_fmt"], "yuv420p");
        assert_eq!(
            info["video_path"],
            "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
        );
        let r = check(&out).unwrap();
        assert!(r.ok(), "{:#?}", r.violations);
        assert!(
            r.notes
                .iter()
                .any(|n| n.contains("rows matched to a frame")),
            "{:?}",
            r.notes
        );

        let v = lerobot_compare(&out, &png);
        assert_eq!(v["lerobot"], "0.6.1");
        for (cam, p) in v["psnr"].as_object().unwrap() {
            let (all, worst) = (
                p["dataset"].as_f64().unwrap(),
                p["worst_frame"].as_f64().unwrap(),
            );
            eprintln!(
                "{codec} {cam}: PSNR {all:.2} dB over the dataset, worst frame {worst:.2} dB"
            );
            assert!(
                all >= 35.0,
                "{codec} {cam}: {all:.2} dB at the default quality"
            );
        }
    }

    // One more episode: the video export appends a new file per camera and keeps the old ones.
    crate::common::record(&home, "kitchen", "base", 1, 10, 7, false);
    let av1 = tmp.path().join("av1");
    let before = std::fs::read(av1.join(format!("videos/{FRONT}/chunk-000/file-000.mp4"))).unwrap();
    assert_eq!(
        video_export(&catalog, &sel, &av1, VideoCodec::Av1),
        ExportMode::Appended { kept: 3 }
    );
    export(&catalog, &sel, &ExportOptions::new(&png), &mut |_, _| {}).unwrap();
    assert_eq!(
        std::fs::read(av1.join(format!("videos/{FRONT}/chunk-000/file-000.mp4"))).unwrap(),
        before,
        "the earlier episodes' video is not re-encoded"
    );
    assert!(av1
        .join(format!("videos/{FRONT}/chunk-000/file-001.mp4"))
        .is_file());
    let r = check(&av1).unwrap();
    assert!(r.ok(), "{:#?}", r.violations);
    assert_eq!(lerobot_compare(&av1, &png)["rows"], r.frames);

    // Another codec cannot be appended: the export says so and writes the dataset again.
    match video_export(&catalog, &sel, &av1, VideoCodec::H264) {
        ExportMode::Rewritten { reason } => assert!(reason.contains("av1"), "{reason}"),
        m => panic!("{m:?}"),
    }
}

#[test]
fn the_validator_names_a_truncated_or_missing_video_file() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "reach", "base", 2, 6, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let out = tmp.path().join("v");
    video_export(
        &catalog,
        &Selection::Query("task=reach".into()),
        &out,
        VideoCodec::Av1,
    );
    assert!(check(&out).unwrap().ok());
    let mp4 = out.join(format!("videos/{FRONT}/chunk-000/file-000.mp4"));
    let bytes = std::fs::read(&mp4).unwrap();
    std::fs::write(&mp4, &bytes[..bytes.len() / 3]).unwrap();
    let r = check(&out).unwrap();
    assert!(
        r.has(10, "unreadable as video") || r.has(10, "no frame within"),
        "{:#?}",
        r.violations
    );
    assert!(r
        .violations
        .iter()
        .all(|v| v.file.ends_with("file-000.mp4") || v.rule != 10));
    std::fs::remove_file(&mp4).unwrap();
    let r = check(&out).unwrap();
    assert!(r.has(10, "is missing"), "{:#?}", r.violations);
}
