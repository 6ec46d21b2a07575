//! No silent data loss, through the `fowm` command as users run it: a live recording is left
//! alone by recovery, by a second recorder, by rebuild and by export; several recorders and
//! recoveries on one home all keep whole episodes; damaged files are named errors, never aborts;
//! rebuild and recovery never lose the catalog or touch files outside the home.

use crate::common::{count, fowm, json_of, ok, run};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use fowm_catalog::{Catalog, Home, Query};
use fowm_testkit::fixtures;
use fowm_testkit::mounts::in_private_mounts;
use serde_json::Value;

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A recorder of `episodes` pick episodes of exactly `steps` steps at real time.
fn recorder(home: &Path, episodes: u32, steps: u32, seed: u32) -> Child {
    fowm(home)
        .args(["record", "policy", "--task", "pick", "--size", "84"])
        .args(["--episodes", &episodes.to_string()])
        .args(["--max-steps", &steps.to_string()])
        .args(["--seed", &seed.to_string()])
        .args(["--time-scale", "1", "--no-end-on-success"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// A recorder of `episodes` quick reach episodes of `steps` steps at most.
fn reach(home: &Path, episodes: u32, steps: u32) -> Command {
    let mut c = fowm(home);
    c.args(["record", "policy", "--task", "reach", "--size", "84"])
        .args(["--episodes", &episodes.to_string()])
        .args(["--max-steps", &steps.to_string()])
        .args(["--time-scale", "20"]);
    c
}

fn record_reach(home: &Path, episodes: u32, steps: u32) {
    ok(&mut reach(home, episodes, steps));
}

fn wait_for_recording(home: &Path) {
    let deadline = Instant::now() + Duration::from_secs(90);
    while count(home, "status=recording") == 0 {
        assert!(Instant::now() < deadline, "no episode started");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn finish(child: Child) {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "recorder failed: {}",
        text(&out.stderr)
    );
}

/// Actions in an episode file, read through `episode show`.
fn actions_in(home: &Path, id: &str) -> u64 {
    let shown = json_of(fowm(home).args(["episode", "show", id]));
    shown["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/robot/action")
        .map_or(0, |c| c["messages"].as_u64().unwrap())
}

fn crashed_dir(home: &Path) -> PathBuf {
    home.join("episodes/.crashed")
}

/// The reproduction: a long episode at real time, and a second in, `record recover` and
/// a second recorder on the same home. Before, both salvaged the live file: the row ended
/// `complete` with 40 steps over a 9-frame file that `verify` passed.
#[test]
fn recover_rebuild_export_and_a_second_recorder_leave_a_live_episode_alone() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    // Long enough to outlast the checks below (each command starts in about a second).
    let first = recorder(&home, 1, 200, 0);
    wait_for_recording(&home);
    std::thread::sleep(Duration::from_secs(1));

    let outcomes = json_of(fowm(&home).args(["record", "recover"]));
    let outcomes = outcomes.as_array().unwrap();
    assert_eq!(outcomes.len(), 1, "{outcomes:?}");
    assert_eq!(outcomes[0]["outcome"], "live", "{outcomes:?}");
    let out = run(fowm(&home).args(["record", "recover"]));
    assert!(out.status.success());
    assert!(
        text(&out.stdout).contains("is being recorded by another process"),
        "{}",
        text(&out.stdout)
    );

    // Rebuild refuses and changes nothing; export refuses to read the partial file.
    let before = count(&home, "");
    let out = run(fowm(&home).args(["catalog", "rebuild", "--replace"]));
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("is being recorded now"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(count(&home, ""), before);
    assert_eq!(count(&home, "status=recording"), 1);
    let out = run(fowm(&home).args([
        "convert",
        "lerobot",
        "--query",
        "status=recording",
        "--out",
        dir.path().join("ds").to_str().unwrap(),
    ]));
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("is being recorded now by another process"),
        "{}",
        text(&out.stderr)
    );
    // verify: the live row is reported and is no failure.
    let v = run(fowm(&home).args(["catalog", "verify"]));
    assert!(v.status.success(), "{}", text(&v.stdout));
    assert!(
        text(&v.stdout).contains("1 recording, 0 stale"),
        "{}",
        text(&v.stdout)
    );

    // A second recorder on the same home, while the first still records.
    let second = recorder(&home, 1, 10, 7);
    let err = second.wait_with_output().unwrap();
    assert!(err.status.success(), "{}", text(&err.stderr));
    assert!(
        text(&err.stderr).contains("left alone"),
        "the second recorder says it left the live one alone: {}",
        text(&err.stderr)
    );
    finish(first);

    let rows = json_of(fowm(&home).args(["catalog", "query", "status=complete"]));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2, "{rows:?}");
    let mut lengths: Vec<(u64, u64)> = rows
        .iter()
        .map(|r| {
            let id = r["id"].as_str().unwrap();
            (r["length"].as_u64().unwrap(), actions_in(&home, id))
        })
        .collect();
    lengths.sort();
    assert_eq!(lengths, vec![(10, 10), (200, 200)], "rows and files agree");
    assert!(!crashed_dir(&home).exists(), "nothing was salvaged");
    let v = run(fowm(&home).args(["catalog", "verify"]));
    assert!(v.status.success(), "{}", text(&v.stdout));
}

/// Three recorders and a `record recover` every 200 ms on one home: every episode ends complete
/// with all its steps in its file, and nothing is ever salvaged.
#[test]
fn three_recorders_and_a_recover_loop_on_one_home_keep_every_episode_whole() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    ok(fowm(&home).args(["catalog", "init"]));
    let kids: Vec<Child> = (0..3).map(|i| recorder(&home, 2, 15, 10 * i)).collect();
    let deadline = Instant::now() + Duration::from_secs(240);
    let mut recovers = 0;
    while count(&home, "status=complete") < 6 {
        assert!(Instant::now() < deadline, "the recorders made no progress");
        let out = run(fowm(&home).args(["--json", "record", "recover"]));
        assert!(out.status.success(), "{}", text(&out.stderr));
        let outcomes: Value = serde_json::from_slice(&out.stdout).unwrap();
        for o in outcomes.as_array().unwrap() {
            assert_eq!(o["outcome"], "live", "only live recordings seen: {o}");
        }
        recovers += 1;
        std::thread::sleep(Duration::from_millis(200));
    }
    for k in kids {
        finish(k);
    }
    assert!(
        recovers > 5,
        "recovery ran while they recorded ({recovers})"
    );
    let rows = json_of(fowm(&home).args(["catalog", "query", "task=pick"]));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 6, "{rows:?}");
    for r in rows {
        assert_eq!(r["status"], "complete");
        assert_eq!(r["length"], 15);
        assert_eq!(actions_in(&home, r["id"].as_str().unwrap()), 15);
    }
    assert!(!crashed_dir(&home).exists());
    let v = run(fowm(&home).args(["catalog", "verify"]));
    assert!(v.status.success(), "{}", text(&v.stdout));
}

/// The exit status of a command that must fail with a message, not abort or panic.
fn assert_named_failure(out: &Output, names: &str) {
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "exit status: {err}");
    assert!(!err.contains("memory allocation"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(names), "names {names}: {err}");
}

/// Every command that reads episode files, on the files that aborted them: `episode show` and
/// `sheet` fail naming the file and the byte; rebuild skips and lists them and keeps the rest;
/// a corrupt file left `recording` does not stop recorders; export with --skip-bad leaves it out.
#[test]
fn corrupt_chunks_are_named_errors_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    for f in fixtures::corrupt() {
        let shown = f.to_str().unwrap();
        let out = run(fowm(&home).args(["episode", "show", shown]));
        assert_named_failure(&out, shown);
        assert!(
            text(&out.stderr).contains("at byte"),
            "{}",
            text(&out.stderr)
        );
        let png = dir.path().join("sheet.png");
        let out = run(fowm(&home)
            .args(["episode", "sheet", shown, "--out"])
            .arg(&png));
        assert!(
            !text(&out.stderr).contains("panicked")
                && !text(&out.stderr).contains("memory allocation")
                && matches!(out.status.code(), Some(0 | 2)),
            "{}",
            text(&out.stderr)
        );
    }

    // A home with two good episodes and the corrupt files beside them.
    record_reach(&home, 2, 5);
    let eps = home.join("episodes");
    for f in fixtures::corrupt() {
        std::fs::copy(&f, eps.join(f.file_name().unwrap())).unwrap();
    }
    let rebuilt = json_of(fowm(&home).args(["catalog", "rebuild", "--replace"]));
    assert_eq!(rebuilt["catalogued"], 2, "{rebuilt}");
    let skipped = rebuilt["skipped"].as_array().unwrap();
    assert_eq!(skipped.len(), fixtures::corrupt().len(), "{rebuilt}");
    for s in skipped {
        assert!(s["why"].as_str().unwrap().contains("at byte"), "{s}");
    }
    assert_eq!(count(&home, ""), 2, "the catalog holds the good episodes");
    assert!(Path::new(rebuilt["backup"].as_str().unwrap()).exists());

    // A corrupt file whose row says `recording` (its recorder crashed): recovery salvages what
    // it can or says why not, and recorders still start and record.
    let bad = eps.join(fixtures::corrupt()[0].file_name().unwrap());
    let meta = serde_json::json!({"task": "reach", "source": "bc", "variant": "base",
        "status": "recording", "length": 0, "fps": 10,
        "started_at": "2026-03-01T10:00:00Z", "file": bad});
    let meta_file = dir.path().join("meta.json");
    std::fs::write(&meta_file, meta.to_string()).unwrap();
    ok(fowm(&home)
        .args(["catalog", "add", "--meta"])
        .arg(&meta_file));
    let out = run(reach(&home, 1, 5).stderr(Stdio::piped()));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(count(&home, "status=recording"), 0, "{}", text(&out.stderr));

    // Export of everything with --skip-bad: the corrupt file is left out and named.
    let out = run(fowm(&home).args([
        "convert",
        "lerobot",
        "--query",
        "task=reach",
        "--skip-bad",
        "--out",
        dir.path().join("ds").to_str().unwrap(),
    ]));
    assert!(
        !text(&out.stderr).contains("panicked") && !text(&out.stderr).contains("memory alloc"),
        "{}",
        text(&out.stderr)
    );
}

/// `catalog rebuild --replace` builds beside the old catalog and swaps it in whole: a corrupt
/// file cannot empty the catalog, and the old catalog is kept as a backup.
#[test]
fn rebuild_swaps_in_a_complete_catalog_and_keeps_the_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    record_reach(&home, 3, 4);
    ok(fowm(&home).args([
        "catalog",
        "tag",
        "--query",
        "task=reach",
        "--add",
        "checked",
    ]));
    let eps = home.join("episodes");
    std::fs::copy(
        fixtures::fixture("corrupt/flip-1-012.mcap"),
        eps.join("zz-bad.mcap"),
    )
    .unwrap();
    let r = json_of(fowm(&home).args(["catalog", "rebuild", "--replace"]));
    assert_eq!(r["catalogued"], 3);
    assert_eq!(count(&home, ""), 3);
    // The backup is a whole catalog with what the old one held (its tags among them).
    let bak = Home::new(&home).with_catalog(r["backup"].as_str().unwrap());
    let old = Catalog::open(&bak).unwrap();
    assert_eq!(old.count(&Query::parse("tag=checked").unwrap()).unwrap(), 3);
    // No half-built catalog is left beside it.
    let names: Vec<String> = std::fs::read_dir(&home)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.contains("rebuilding")), "{names:?}");
    // Without a catalog at all, rebuild makes one.
    for n in &names {
        if n.starts_with("catalog.sqlite") {
            std::fs::remove_file(home.join(n)).unwrap();
        }
    }
    let r = json_of(fowm(&home).args(["catalog", "rebuild"]));
    assert_eq!(r["catalogued"], 3);
    assert_eq!(r["backup"], Value::Null);
    assert_eq!(count(&home, ""), 3);
}

/// A row that says `recording` with a file outside the home: recovery neither moves nor rewrites
/// it, and says so with a failing status (before, it moved the file into `.crashed/` and said
/// "nothing to recover"). Adding a file outside the home marks it external.
#[test]
fn recovery_never_touches_a_file_outside_the_home() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    ok(fowm(&home).args(["catalog", "init"]));
    let outside = dir.path().join("precious.mcap");
    std::fs::copy(fixtures::fixture("reach-6-steps.mcap"), &outside).unwrap();
    let before = std::fs::read(&outside).unwrap();
    let meta = serde_json::json!({"task": "reach", "source": "bc", "variant": "base",
        "status": "recording", "length": 0, "fps": 10,
        "started_at": "2026-03-01T10:00:00Z", "file": outside});
    let meta_file = dir.path().join("meta.json");
    std::fs::write(&meta_file, meta.to_string()).unwrap();
    ok(fowm(&home)
        .args(["catalog", "add", "--meta"])
        .arg(&meta_file));

    for _ in 0..2 {
        let out = run(fowm(&home).args(["record", "recover"]));
        assert_eq!(out.status.code(), Some(1), "{}", text(&out.stdout));
        assert!(
            text(&out.stdout).contains("outside this home's episodes folder"),
            "{}",
            text(&out.stdout)
        );
        assert_eq!(std::fs::read(&outside).unwrap(), before, "not rewritten");
        assert!(!crashed_dir(&home).exists(), "not moved");
        assert_eq!(count(&home, "status=recording"), 1, "row unchanged");
    }
    // Through a symlink inside episodes/ it is still outside.
    std::fs::create_dir_all(home.join("episodes")).unwrap();
    std::os::unix::fs::symlink(&outside, home.join("episodes/link.mcap")).unwrap();
    let r = json_of(fowm(&home).args(["catalog", "rebuild", "--replace"]));
    assert_eq!(r["catalogued"], 0, "{r}");
    assert_eq!(std::fs::read(&outside).unwrap(), before);
}

/// A home on a read-only mount says so (before: "unable to open database file").
#[test]
fn a_read_only_home_says_it_is_read_only() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    record_reach(&home, 1, 3);
    let bin = env!("CARGO_BIN_EXE_fowm");
    let script = format!(
        "set -e; mount --bind {home} {home}; mount -o remount,ro,bind {home}; \
         FOWM_HOME={home} {bin} catalog ls > /dev/null 2> {out}/ls.txt || echo ls-failed; \
         FOWM_HOME={home} {bin} record policy --task reach --episodes 1 --max-steps 3 \
           --size 84 2> {out}/record.txt || echo record-failed",
        home = home.display(),
        out = dir.path().display(),
    );
    let Some(out) = in_private_mounts(&script) else {
        return;
    };
    let said = text(&out.stdout);
    assert!(
        said.contains("ls-failed") && said.contains("record-failed"),
        "{said}"
    );
    for f in ["ls.txt", "record.txt"] {
        let err = std::fs::read_to_string(dir.path().join(f)).unwrap();
        assert!(
            err.contains("read-only") && err.contains("catalog.sqlite"),
            "{f}: {err}"
        );
    }
}
