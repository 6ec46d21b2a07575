//! `fowm convert` as a user runs it: record on the sim rig, freeze a subset, export it to LeRobot,
//! check it (and a broken copy), read it with pyarrow, import it elsewhere, load buffers (the
//! second from the cache), and run the converter bench.

use crate::common::{fowm, ok};

use fowm_testkit::python::test_python;
use std::process::Command;

#[test]
fn export_check_import_and_buffers_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    // Long jobs show done/total, rate and time left; off a terminal as plain lines, no `\r`.
    let progress_of = |cmd: &mut Command| {
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{cmd:?} failed: {err}");
        assert!(!err.contains('\r'), "a carriage return in a log: {err:?}");
        (String::from_utf8(out.stdout).unwrap(), err)
    };
    let (_, err) = progress_of(fowm(&home).args([
        "record",
        "policy",
        "--task",
        "reach",
        "--episodes",
        "3",
        "--max-steps",
        "6",
        "--time-scale",
        "20",
    ]));
    assert!(
        err.contains("episode 3/3") && err.contains("record [") && err.contains("3/3 episodes"),
        "{err}"
    );
    assert!(err.contains(" ETA "), "{err}");
    ok(fowm(&home).args([
        "catalog",
        "subset",
        "create",
        "base",
        "--query",
        "task=reach",
    ]));
    let ds = dir.path().join("ds");
    let (out, err) = progress_of(
        fowm(&home)
            .args(["convert", "lerobot", "--subset", "base", "--out"])
            .arg(&ds),
    );
    assert!(
        out.contains("new dataset") && out.contains("worst alignment over these episodes"),
        "{out}"
    );
    assert!(
        err.contains("export [") && err.contains("3/3 episodes"),
        "{err}"
    );
    let out = ok(fowm(&home).args(["convert", "check"]).arg(&ds));
    assert!(
        out.contains("a valid LeRobot v3.0 dataset (3 episodes"),
        "{out}"
    );

    // pyarrow (which we did not write) reads the same rows the check counted.
    let script = "import sys, pyarrow.parquet as pq, json\n\
        t = pq.read_table(sys.argv[1] + '/data')\n\
        info = json.load(open(sys.argv[1] + '/meta/info.json'))\n\
        assert t.num_rows == info['total_frames'], (t.num_rows, info['total_frames'])\n\
        assert str(t.schema.field('observation.state').type) == 'fixed_size_list<element: float>[8]'\n\
        assert t.column('index').to_pylist() == list(range(t.num_rows))\n\
        print(t.num_rows)";
    let o = Command::new(test_python())
        .arg("-c")
        .arg(script)
        .arg(&ds)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let again = ok(fowm(&home)
        .args(["convert", "lerobot", "--subset", "base", "--out"])
        .arg(&ds));
    assert!(again.contains("nothing to do"), "{again}");
    let bad = fowm(&home)
        .args([
            "convert", "lerobot", "--subset", "base", "--fps", "30", "--out",
        ])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("control rate of 5 Hz"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );

    // A broken copy fails the check with a message naming the file.
    let broken = dir.path().join("broken");
    std::fs::create_dir_all(broken.join("meta")).unwrap();
    for sub in ["data/chunk-000", "meta/episodes/chunk-000"] {
        std::fs::create_dir_all(broken.join(sub)).unwrap();
        for f in std::fs::read_dir(ds.join(sub)).unwrap() {
            let f = f.unwrap();
            std::fs::copy(f.path(), broken.join(sub).join(f.file_name())).unwrap();
        }
    }
    for f in ["info.json", "stats.json"] {
        std::fs::copy(ds.join("meta").join(f), broken.join("meta").join(f)).unwrap();
    }
    let o = fowm(&home)
        .args(["convert", "check"])
        .arg(&broken)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("[1] meta/tasks.parquet: missing"), "{text}");

    // Import into another home, then buffers there: built once, then from the cache.
    let other = dir.path().join("other");
    let (out, err) = progress_of(
        fowm(&other)
            .args(["convert", "import-lerobot"])
            .arg(&ds)
            .args(["--source", "bc", "--task", "reach"]),
    );
    assert!(out.contains("imported 3 episodes"), "{out}");
    assert!(
        err.contains("import [") && err.contains("3/3 episodes"),
        "{err}"
    );
    let (first, err) =
        progress_of(fowm(&other).args(["convert", "buffer", "--query", "task=reach"]));
    assert!(
        err.contains("buffer [") && err.contains("3/3 episodes"),
        "{err}"
    );
    assert!(
        first.contains("3 episodes") && first.contains("built and cached"),
        "{first}"
    );
    let second = ok(fowm(&other).args(["convert", "buffer", "--query", "task=reach"]));
    assert!(second.contains("loaded from cache"), "{second}");
    let lr = ok(fowm(&other)
        .args(["convert", "buffer", "--no-cache", "--lerobot"])
        .arg(&ds));
    assert!(lr.contains("3 episodes") && lr.contains("no cache"), "{lr}");
}

#[test]
fn the_bench_prints_both_conversions_against_the_pyarrow_writer() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    let out = ok(fowm(&home)
        .args([
            "convert",
            "bench",
            "--episodes",
            "2",
            "--repeats",
            "1",
            "--python",
        ])
        .arg(test_python())
        .current_dir(env!("CARGO_MANIFEST_DIR")));
    for want in [
        "pick (1 camera)",
        "kitchen (2 cameras)",
        "LeRobot",
        "buffer",
        "pyarrow frames/s",
    ] {
        assert!(out.contains(want), "{want} missing:\n{out}");
    }
    let ratios = out
        .lines()
        .filter(|l| l.contains("LeRobot") && l.trim_end().ends_with('x'))
        .count();
    assert_eq!(
        ratios, 2,
        "a ratio against the baseline on each LeRobot line:\n{out}"
    );
}

#[test]
fn video_export_from_the_command_line_and_its_bench() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    ok(fowm(&home).args([
        "record",
        "policy",
        "--task",
        "reach",
        "--episodes",
        "2",
        "--max-steps",
        "6",
        "--time-scale",
        "20",
    ]));
    let ds = dir.path().join("video");
    let out = ok(fowm(&home)
        .args([
            "convert",
            "lerobot",
            "--query",
            "task=reach",
            "--video",
            "--codec",
            "h264",
            "--out",
        ])
        .arg(&ds));
    assert!(out.contains("new dataset"), "{out}");
    let mp4 = ds.join("videos/observation.images.front/chunk-000/file-000.mp4");
    assert!(mp4.is_file());
    let checked = ok(fowm(&home).args(["convert", "check"]).arg(&ds));
    assert!(
        checked.contains("a valid LeRobot v3.0 dataset"),
        "{checked}"
    );

    // Options the encoder would refuse are refused before anything is written, by name.
    let refused = |args: &[&str], needle: &str| {
        let o = fowm(&home)
            .args(["convert", "lerobot", "--query", "task=reach", "--out"])
            .arg(dir.path().join("never"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
        assert!(!dir.path().join("never").exists());
    };
    refused(&["--video", "--crf", "70"], "--crf 70");
    refused(&["--video", "--image-size", "48"], "at least 64");
    refused(&["--video", "--codec", "vp9"], "vp9");
    refused(&["--crf", "20"], "--video");

    // The bench: every figure against LeRobot's own writer, and the size at equal PSNR.
    let out = ok(fowm(&home)
        .args([
            "convert",
            "bench",
            "--video",
            "--episodes",
            "2",
            "--repeats",
            "1",
            "--python",
        ])
        .arg(fowm_testkit::python::lerobot_python())
        .current_dir(env!("CARGO_MANIFEST_DIR")));
    for want in [
        "pick (1 camera)",
        "kitchen (2 cameras)",
        "LeRobot writer frames/s",
        "encoder alone",
        "fowm bytes at LeRobot's PSNR",
    ] {
        assert!(out.contains(want), "{want} missing:\n{out}");
    }
    let speed_lines = out
        .lines()
        .filter(|l| l.starts_with("pick") || l.starts_with("kitchen"))
        .filter(|l| {
            l.split_whitespace()
                .any(|w| w.ends_with('x') && w[..w.len() - 1].parse::<f64>().is_ok())
        })
        .count();
    assert_eq!(
        speed_lines, 4,
        "a ratio on every speed and size line:\n{out}"
    );
}
