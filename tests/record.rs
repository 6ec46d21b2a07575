//! Recording through the `fowm` command as a user runs it: episodes on the sim rig, a recorder
//! killed with SIGKILL mid-episode and recovered, the catalog rebuilt from the files.

use crate::common::{count, fowm, json_of, ok};

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fowm_testkit::mounts::in_private_mounts;
use fowm_testkit::python::check_episodes;
use serde_json::Value;

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

#[test]
fn a_recorder_killed_mid_episode_is_recovered_and_the_rest_is_intact() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    let mut child = fowm(&home)
        .args([
            "record",
            "policy",
            "--task",
            "pick",
            "--episodes",
            "50",
            "--time-scale",
            "2",
            "--size",
            "84",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Let two episodes finish and a third run for a while, then pull the plug.
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut recording_since = None;
    loop {
        assert!(Instant::now() < deadline, "the recorder made no progress");
        std::thread::sleep(Duration::from_millis(100));
        let done = count(&home, "status=complete");
        let live = count(&home, "status=recording");
        if done >= 2 && live == 1 {
            let since = *recording_since.get_or_insert_with(Instant::now);
            if since.elapsed() >= Duration::from_millis(2500) {
                break;
            }
        } else {
            recording_since = None;
        }
    }
    child.kill().unwrap(); // SIGKILL: no destructor, no flush, no finish
    let killed_at = now_ns();
    child.wait().unwrap();
    let complete = count(&home, "status=complete");

    let reports = json_of(fowm(&home).args(["record", "recover"]));
    let reports = reports.as_array().unwrap();
    assert_eq!(reports.len(), 1, "{reports:?}");
    assert_eq!(reports[0]["outcome"], "recovered", "{reports:?}");
    let r = &reports[0]["report"];
    assert!(r["messages"].as_u64().unwrap() > 0);
    let last = r["last_log_time"].as_u64().unwrap();
    let lost_s = killed_at.saturating_sub(last) as f64 / 1e9;
    // Chunks close every second; allow for the kill landing just before a close, plus polling.
    assert!(lost_s < 1.6, "lost the last {lost_s:.2} s");
    assert_eq!(count(&home, "status=recovered"), 1);
    assert_eq!(
        count(&home, "status=complete"),
        complete,
        "finished episodes untouched"
    );
    assert!(
        Path::new(r["original"].as_str().unwrap()).exists(),
        "the original bytes are kept"
    );
    // Every file matches its catalogued hash; the kept original is not an orphan.
    let verify = fowm(&home).args(["catalog", "verify"]).output().unwrap();
    assert!(
        verify.status.success(),
        "{}",
        String::from_utf8_lossy(&verify.stdout)
    );
    // Nothing left to recover.
    assert_eq!(
        json_of(fowm(&home).args(["record", "recover"])),
        serde_json::json!([])
    );

    // The independent reader streams the recovered file (no summary to lean on).
    let recovered = r["path"].as_str().unwrap();
    let found = check_episodes("stream", &[Path::new(recovered)]);
    let found = &found[0];
    assert_eq!(found["problems"], serde_json::json!([]));
    assert!(found["topics"]["/front/image"].as_u64().unwrap() > 0);
    let last_meta = found["metadata"].as_array().unwrap().last().unwrap();
    assert_eq!(last_meta["meta"]["status"], "recovered");

    // The row counts the steps the salvage holds (it used to keep length 0), and an export of
    // the recovered episode has exactly that many frames.
    let row = &json_of(fowm(&home).args(["catalog", "query", "status=recovered"]))[0];
    let length = row["length"].as_u64().unwrap();
    assert!(length > 0, "{row}");
    let ds = dir.path().join("recovered-ds");
    ok(fowm(&home)
        .args(["convert", "lerobot", "--query", "status=recovered", "--out"])
        .arg(&ds));
    let info: Value =
        serde_json::from_slice(&std::fs::read(ds.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["total_frames"].as_u64().unwrap(), length, "{info}");

    // `episode show` reads it; the catalog rebuilt from the files has every episode.
    let show = ok(fowm(&home).args(["episode", "show", recovered]));
    assert!(show.contains("status recovered"), "{show}");
    let total = count(&home, "");
    let rebuilt = json_of(fowm(&home).args(["catalog", "rebuild", "--replace"]));
    assert_eq!(rebuilt["catalogued"].as_u64().unwrap(), total, "{rebuilt}");
    assert_eq!(count(&home, "status=recovered"), 1);
    assert_eq!(count(&home, "status=complete"), complete);
}

#[test]
fn record_show_sheet_and_bench_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    let rows = json_of(fowm(&home).args([
        "record",
        "policy",
        "--task",
        "kitchen",
        "--episodes",
        "2",
        "--time-scale",
        "20",
        "--size",
        "84",
        "--max-steps",
        "8",
    ]));
    assert_eq!(rows.as_array().unwrap().len(), 2);
    let id = rows[0]["id"].as_str().unwrap().to_string();
    let explored = json_of(fowm(&home).args([
        "record",
        "explore",
        "--task",
        "reach",
        "--episodes",
        "1",
        "--time-scale",
        "20",
        "--size",
        "84",
        "--max-steps",
        "5",
    ]));
    assert_eq!(explored[0]["meta"]["source"], "scripted");
    assert_eq!(explored[0]["meta"]["policy"], "explore");

    let shown = json_of(fowm(&home).args(["episode", "show", &id]));
    assert_eq!(shown["complete"], true);
    let topics: Vec<&str> = shown["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    assert!(
        topics.contains(&"/front/image") && topics.contains(&"/top/image"),
        "{topics:?}"
    );
    assert_eq!(
        shown["detections"].as_array().unwrap().len() as u64,
        shown["meta"]["length"].as_u64().unwrap() + 1
    );

    let png = dir.path().join("sheet.png");
    let out = ok(fowm(&home)
        .args(["episode", "sheet", &id, "--frames", "4", "--out"])
        .arg(&png));
    assert!(out.contains("4 moments"), "{out}");
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"));

    // Bad input is named.
    let bad = fowm(&home)
        .args(["episode", "show", "01NOSUCHEPISODE"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let bad = fowm(&home)
        .args([
            "record",
            "policy",
            "--task",
            "pick",
            "--policy",
            "scripted:noise=7",
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&bad.stderr).contains("noise must be a number from 0 to 1"));

    // The bench runs both inputs (figures are for people; here only that it reports them).
    let b = json_of(fowm(&home).args(["record", "bench", "--seconds", "1"]));
    let b = b.as_array().unwrap();
    assert_eq!(b.len(), 2);
    for r in b {
        assert!(r["frames"].as_u64().unwrap() > 0 && r["save_s"].as_f64().unwrap() >= 0.0);
    }
}

#[test]
fn a_full_disk_is_named_and_what_was_written_is_recovered_once_there_is_room() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    ok(fowm(&home).args(["catalog", "init"]));
    let episodes = home.join("episodes");
    std::fs::create_dir_all(&episodes).unwrap();
    let bin = env!("CARGO_BIN_EXE_fowm");
    // A 600 kB disk with 450 kB already taken: the first episode runs out of room mid-way (it
    // runs all 50 steps: ended early on success it could fit, and the next episode would then
    // meet the full disk while its file is being created, before any row exists).
    let script = format!(
        "set -e; mount -t tmpfs -o size=600k tmpfs {ep}; \
         head -c 450000 /dev/zero > {ep}/.filler; \
         if FOWM_HOME={home} {bin} record policy --task kitchen --episodes 3 --time-scale 20 \
              --max-steps 50 --no-end-on-success 2> {home}/err.txt; then echo recorded-anyway; exit 1; fi; \
         cat {home}/err.txt; \
         rm {ep}/.filler; \
         FOWM_HOME={home} {bin} --json record recover > {home}/recovered.json; \
         FOWM_HOME={home} {bin} catalog verify > {home}/verify.txt; \
         FOWM_HOME={home} {bin} --json catalog query status=recovered > {home}/rows.json; \
         FOWM_HOME={home} {bin} --json catalog query status=aborted > {home}/aborted.json; \
         FOWM_HOME={home} {bin} --json catalog query status=recording > {home}/recording.json",
        ep = episodes.display(),
        home = home.display(),
    );
    let Some(out) = in_private_mounts(&script) else {
        return;
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("No space left on device") && stdout.contains(".mcap"),
        "the error names the cause and the file: {stdout}"
    );
    assert!(
        stdout.contains("is readable up to its last closed chunk")
            && stdout.contains("fowm record recover"),
        "the file was kept, and the error says how to recover it: {stdout}"
    );
    // Once there is room, nothing is left half-done: the episode cut off by the full disk comes
    // back as recovered (its flushed chunks) or, if nothing readable had been written yet, as
    // aborted with the reason and its bytes kept.
    let recovered: Value =
        serde_json::from_str(&std::fs::read_to_string(home.join("recovered.json")).unwrap())
            .unwrap();
    let rows: Value =
        serde_json::from_str(&std::fs::read_to_string(home.join("rows.json")).unwrap()).unwrap();
    let aborted: Value =
        serde_json::from_str(&std::fs::read_to_string(home.join("aborted.json")).unwrap()).unwrap();
    let (recovered, rows, aborted) = (
        recovered.as_array().unwrap(),
        rows.as_array().unwrap(),
        aborted.as_array().unwrap(),
    );
    let salvaged = recovered
        .iter()
        .filter(|r| r["outcome"] == "recovered")
        .count();
    assert_eq!(salvaged, rows.len(), "{recovered:?}");
    assert_eq!(rows.len() + aborted.len(), 1, "{rows:?} {aborted:?}");
    let left: Value =
        serde_json::from_str(&std::fs::read_to_string(home.join("recording.json")).unwrap())
            .unwrap();
    assert_eq!(left, serde_json::json!([]), "no row is left recording");
    let verify = std::fs::read_to_string(home.join("verify.txt")).unwrap();
    assert!(verify.contains("0 missing, 0 changed"), "{verify}");
}

#[test]
fn ctrl_c_finishes_the_episode_in_progress_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    let child = fowm(&home)
        .args([
            "record",
            "policy",
            "--task",
            "pick",
            "--episodes",
            "50",
            "--time-scale",
            "2",
            "--size",
            "84",
            "--no-end-on-success",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while count(&home, "status=recording") == 0 {
        assert!(Instant::now() < deadline, "no episode started");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(800));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        count(&home, "status=recording"),
        0,
        "nothing left for recovery"
    );
    let rows = json_of(fowm(&home).args(["catalog", "query", "status=aborted"]));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 1, "the interrupted episode, and no further one");
    let id = rows[0]["id"].as_str().unwrap();
    let shown = json_of(fowm(&home).args(["episode", "show", id]));
    assert_eq!(shown["complete"], true, "a finished file");
    assert_eq!(
        shown["meta"]["extra"]["abort_reason"],
        "interrupted by the operator"
    );
    let verify = fowm(&home).args(["catalog", "verify"]).output().unwrap();
    assert!(verify.status.success());
}

#[test]
fn lockstep_recordings_are_the_same_episodes_in_every_home_and_teleop_refuses_it() {
    let dir = tempfile::tempdir().unwrap();
    let record = |home: &str| -> Vec<(u64, bool, f64, u64)> {
        let out = json_of(fowm(&dir.path().join(home)).args([
            "record",
            "policy",
            "--task",
            "pick",
            "--episodes",
            "4",
            "--seed",
            "10000",
            "--lockstep",
            "--size",
            "64",
        ]));
        out.as_array()
            .unwrap()
            .iter()
            .map(|e| {
                let m = &e["meta"];
                (
                    m["length"].as_u64().unwrap(),
                    m["success"].as_bool().unwrap(),
                    m["return"].as_f64().unwrap(),
                    m["extra"]["control_overruns"].as_u64().unwrap(),
                )
            })
            .collect()
    };
    let a = record("a");
    // The second home records while another process keeps both cores busy.
    let mut busy: Vec<_> = (0..2)
        .map(|_| {
            Command::new("sh")
                .args(["-c", "while :; do :; done"])
                .spawn()
                .unwrap()
        })
        .collect();
    let b = record("b");
    for p in &mut busy {
        p.kill().unwrap();
        let _ = p.wait();
    }
    assert_eq!(a, b, "same seeds, same episodes");
    assert!(a.iter().all(|e| e.3 == 0), "no overruns in lockstep: {a:?}");
    assert!(a.iter().any(|e| e.1), "the expert succeeds on some: {a:?}");
    let out = fowm(&dir.path().join("c"))
        .args(["record", "teleop", "--task", "reach", "--lockstep"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--lockstep is for policies"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
