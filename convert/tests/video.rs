//! Video export: LeRobot 0.6 itself loads our MP4 video features offline, with both of its video
//! backends, and gets the PNG export's values exactly and its frames within the codec's loss
//! (PSNR ≥ 35 dB at the default quality); delta windows and episode filtering work over video;
//! a grown selection appends new video files; our validator names a broken or missing MP4; a
//! video dataset LeRobot wrote imports and exports again with equal values; and a broken one
//! (truncated, missing, too short, unknown codec) is refused by file with nothing catalogued.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float64Array, RecordBatch};

use fowm_catalog::{Catalog, Home, Query};
use fowm_convert::lerobot::check;
use fowm_convert::lerobot::export::{export, ExportMode, ExportOptions};
use fowm_convert::lerobot::import::{import, ImportOptions};
use fowm_convert::lerobot::parquet_io::{read_file, write_file};
use fowm_convert::video::{VideoCodec, VideoOptions};
use fowm_convert::Selection;
use fowm_schemas::Source;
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

/// A video dataset written by LeRobot's own writer (PyAV, SVT-AV1) at `dir`, which our
/// validator passes.
fn lerobot_video_dataset(dir: &Path) {
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/make_lerobot_video_dataset.py");
    let o = run_lerobot_python(&[script.as_os_str(), dir.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = check(dir).unwrap();
    assert!(r.ok(), "{:#?}", r.violations);
}

fn import_opts() -> ImportOptions {
    ImportOptions {
        source: Source::Teleop,
        task: "cube".into(),
        variant: "base".into(),
        operator: None,
    }
}

const WRIST: &str = "observation.images.wrist";

#[test]
fn a_video_dataset_lerobot_wrote_is_imported_and_exported_again() {
    let tmp = tempfile::tempdir().unwrap();
    let theirs = tmp.path().join("theirs");
    lerobot_video_dataset(&theirs);
    let home = Home::new(tmp.path().join("home"));
    let mut catalog = Catalog::create(&home).unwrap();
    let rep = import(&mut catalog, &theirs, &import_opts()).unwrap();
    assert_eq!(
        rep.episodes.iter().map(|e| e.frames).collect::<Vec<_>>(),
        vec![6, 9, 4]
    );
    assert!(
        rep.ignored_features.is_empty(),
        "{:?}",
        rep.ignored_features
    );
    let rows = catalog
        .query(&Query::parse("task=cube").unwrap(), None)
        .unwrap();
    let rec = catalog.get(&rows[0].id).unwrap();
    assert_eq!(rec.meta.cameras[0].name, "wrist");
    assert_eq!(
        (rec.meta.cameras[0].width, rec.meta.cameras[0].height),
        (Some(96), Some(96))
    );

    // Exported again as video at the same size: LeRobot finds the same state, action, reward,
    // timestamps, indices and tasks, and frames within the codec's loss of its own.
    let ours = tmp.path().join("ours");
    let mut o = ExportOptions::new(&ours);
    o.image_size = 96;
    o.video = Some(VideoOptions::new(VideoCodec::Av1));
    export(
        &catalog,
        &Selection::Query("task=cube".into()),
        &o,
        &mut |_, _| {},
    )
    .unwrap();
    let v = lerobot_compare(&ours, &theirs);
    assert_eq!(v["rows"], 19);
    let p = &v["psnr"][WRIST];
    eprintln!(
        "LeRobot's AV1 -> import (JPEG) -> our AV1: PSNR {:.2} dB over the dataset, worst frame {:.2} dB",
        p["dataset"].as_f64().unwrap(),
        p["worst_frame"].as_f64().unwrap()
    );
    assert!(p["dataset"].as_f64().unwrap() >= 35.0, "{p}");
}

#[test]
fn broken_video_datasets_are_refused_by_file_and_nothing_is_catalogued() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    lerobot_video_dataset(&good);
    let mp4 = format!("videos/{WRIST}/chunk-000/file-000.mp4");
    let copy = |name: &str, f: &dyn Fn(&Path)| {
        let d = tmp.path().join(name);
        crate::common::copy_dir(&good, &d);
        f(&d);
        d
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        (
            copy("truncated", &|d| {
                let p = d.join(&mp4);
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() / 2]).unwrap();
            }),
            "file-000.mp4",
        ),
        (
            copy("missing", &|d| std::fs::remove_file(d.join(&mp4)).unwrap()),
            "file-000.mp4 is missing",
        ),
        (
            copy("beyond-the-end", &|d| {
                // The last episode placed 10 s later than the file runs.
                let eps = d.join("meta/episodes/chunk-000/file-000.parquet");
                let p = read_file(&eps).unwrap();
                let b = arrow_select::concat::concat_batches(&p.schema, &p.batches).unwrap();
                let mut cols: Vec<ArrayRef> = b.columns().to_vec();
                for name in ["from_timestamp", "to_timestamp"] {
                    let i = b
                        .schema()
                        .index_of(&format!("videos/{WRIST}/{name}"))
                        .unwrap();
                    let old = cols[i].as_any().downcast_ref::<Float64Array>().unwrap();
                    let n = old.len();
                    let new: Vec<f64> = (0..n)
                        .map(|k| old.value(k) + if k + 1 == n { 10.0 } else { 0.0 })
                        .collect();
                    cols[i] = Arc::new(Float64Array::from(new));
                }
                write_file(&eps, &RecordBatch::try_new(b.schema(), cols).unwrap()).unwrap();
            }),
            "no frame within 0.0001 s of 11.",
        ),
        (
            copy("unknown-codec", &|d| {
                // The sample entry renamed from av01 to a codec no decoder knows.
                let p = d.join(&mp4);
                let mut b = std::fs::read(&p).unwrap();
                let at = b
                    .windows(4)
                    .enumerate()
                    .skip(32)
                    .find(|(_, w)| w == b"av01")
                    .map(|(i, _)| i)
                    .expect("an av01 sample entry");
                b[at..at + 4].copy_from_slice(b"zzzz");
                std::fs::write(&p, b).unwrap();
            }),
            "\"zzzz\"",
        ),
    ];
    for (dir, needle) in cases {
        let home = Home::new(dir.with_extension("home"));
        let mut catalog = Catalog::create(&home).unwrap();
        let e = import(&mut catalog, &dir, &import_opts())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(needle) && e.contains("nothing was imported"),
            "{}: {e}",
            dir.display()
        );
        assert_eq!(catalog.count(&Query::all()).unwrap(), 0);
        let left = std::fs::read_dir(catalog.episodes_dir())
            .map(|d| d.count())
            .unwrap_or(0);
        assert_eq!(left, 0, "{}: no episode file is left behind", dir.display());
    }
}
