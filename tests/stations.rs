//! Robot stations and a lab catalog on PostgreSQL, each a separate `fowm` process as in a lab:
//! pushes killed at random points converge to what an uninterrupted push makes; stations that
//! record and push at once lose and duplicate nothing; a station whose lab is unreachable keeps
//! recording and its next push succeeds.

use crate::common::{fowm, ok, run};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fowm_catalog::hash::file_hash;
use fowm_testkit::postgres::{server, SUPERUSER};

/// A station home holding `n` generated episodes (placeholder files), some tagged.
fn station(dir: &Path, name: &str, n: usize, seed: u64) -> PathBuf {
    let home = dir.join(name);
    let meta = dir.join(format!("{name}-meta"));
    ok(fowm(&home).args(["catalog", "init"]));
    ok(fowm(&home)
        .args(["catalog", "demo-data", "--episodes", &n.to_string()])
        .args(["--seed", &seed.to_string(), "--out"])
        .arg(&meta));
    let mut add = fowm(&home);
    add.args(["catalog", "add", "--meta"]);
    for e in std::fs::read_dir(&meta).unwrap() {
        add.arg(e.unwrap().path());
    }
    ok(&mut add);
    ok(fowm(&home).args(["catalog", "tag", "--query", "success=true", "--add", "ok"]));
    home
}

/// A fresh lab database's catalog URL, initialised.
fn lab() -> String {
    let s = server();
    let url = s.url(SUPERUSER, &s.create_database());
    let scratch = tempfile::tempdir().unwrap();
    ok(fowm(scratch.path()).args(["--catalog", &url, "catalog", "init"]));
    url
}

fn push(home: &Path, url: &str, files: &Path, station: &str) -> Command {
    let mut c = fowm(home);
    c.args([
        "catalog",
        "push",
        "--to",
        url,
        "--station",
        station,
        "--batch-size",
        "4",
    ])
    .arg("--files")
    .arg(files);
    c
}

/// Everything a lab catalog holds about its episodes, and every file under its storage with its
/// hash (temporary copies included, so leftovers show).
fn state(url: &str, files: &Path) -> (String, BTreeMap<String, String>) {
    let db = url.split('?').next().unwrap().rsplit('/').next().unwrap();
    let rows = server()
        .psql(
            db,
            "SELECT e.id, e.file, e.content_hash, e.station, e.task, e.success, \
             coalesce(string_agg(t.tag, ',' ORDER BY t.tag), '') FROM fowm.episodes e \
             LEFT JOIN fowm.tags t ON t.seq = e.seq GROUP BY e.seq ORDER BY e.id",
        )
        .unwrap();
    let mut found = BTreeMap::new();
    let mut stack = vec![files.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p
                    .strip_prefix(files)
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                found.insert(rel, file_hash(&p).unwrap());
            }
        }
    }
    (rows, found)
}

#[test]
fn pushes_killed_at_random_points_converge_to_an_uninterrupted_push() {
    let dir = tempfile::tempdir().unwrap();
    let home = station(dir.path(), "st1", 200, 7);
    let (reference, ref_files) = (lab(), dir.path().join("ref-storage"));
    let started = Instant::now();
    ok(&mut push(&home, &reference, &ref_files, "st1"));
    let whole = started.elapsed();
    let want = state(&reference, &ref_files);
    assert_eq!(want.0.lines().count(), 200);

    let (url, files) = (lab(), dir.path().join("storage"));
    // A fixed generator: the same kill points on every run of the test. Each cut comes within an
    // eighth of a whole push, so the cuts walk through every phase of it (start-up, copies, each
    // batch's transaction) instead of a first one doing all the work.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let (mut killed, mut partial, mut files_ahead) = (0, 0, 0);
    for _ in 0..24 {
        x = x
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let at = whole.mul_f64((x >> 11) as f64 / (1u64 << 53) as f64 / 8.0);
        let mut child: Child = push(&home, &url, &files, "st1")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(at);
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            killed += 1;
        }
        child.wait().unwrap();
        let (rows, stored) = state(&url, &files);
        let rows = rows.lines().count();
        partial += usize::from(rows > 0 && rows < 200);
        // Files copied whose rows a cut transaction never wrote.
        files_ahead += usize::from(stored.len() > rows);
    }
    assert!(
        killed >= 20,
        "only {killed} pushes were cut; the push took {whole:?}"
    );
    assert!(
        partial >= 5 && files_ahead >= 1,
        "the cuts should leave pushes half done: {partial} partial, {files_ahead} with files ahead"
    );
    ok(&mut push(&home, &url, &files, "st1"));
    assert_eq!(state(&url, &files), want);
    let again = ok(&mut push(&home, &url, &files, "st1"));
    assert!(again.contains("pushed 0 episodes"), "{again}");
}

/// A recorder of a few quick reach episodes into `home`.
fn recorder(home: &Path) -> Child {
    fowm(home)
        .args([
            "record",
            "policy",
            "--task",
            "reach",
            "--size",
            "84",
            "--episodes",
            "3",
        ])
        .args(["--max-steps", "15", "--time-scale", "20"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn stations_recording_and_pushing_at_once_lose_and_duplicate_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let url = lab();
    let files = dir.path().join("storage");
    let homes: Vec<PathBuf> = (0..4)
        .map(|i| station(dir.path(), &format!("st{i}"), 10, i))
        .collect();
    // Eight processes at once: each station records while it pushes, over and over.
    let mut recorders: Vec<Child> = homes.iter().map(|h| recorder(h)).collect();
    let pushers: Vec<std::thread::JoinHandle<()>> = homes
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let (h, url, files) = (h.clone(), url.clone(), files.clone());
            std::thread::spawn(move || {
                for _ in 0..4 {
                    ok(&mut push(&h, &url, &files, &format!("st{i}")));
                }
            })
        })
        .collect();
    for p in pushers {
        p.join().unwrap();
    }
    for r in &mut recorders {
        let out = r.wait().unwrap();
        assert!(out.success(), "a recorder failed");
    }
    for (i, h) in homes.iter().enumerate() {
        ok(&mut push(h, &url, &files, &format!("st{i}")));
    }
    let db = url.split('?').next().unwrap().rsplit('/').next().unwrap();
    let per_station = server()
        .psql(
            db,
            "SELECT station, count(*), count(DISTINCT id), count(DISTINCT file) \
             FROM fowm.episodes GROUP BY station ORDER BY station",
        )
        .unwrap();
    assert_eq!(
        per_station.trim(),
        "st0|13|13|13\nst1|13|13|13\nst2|13|13|13\nst3|13|13|13",
        "10 generated + 3 recorded per station"
    );
    // Every station episode is in the lab with its bytes.
    for (i, h) in homes.iter().enumerate() {
        let local = crate::common::count(h, "");
        assert_eq!(local, 13);
        let lab_state = state(&url, &files).1;
        let st_files = lab_state
            .keys()
            .filter(|k| k.starts_with(&format!("st{i}/")))
            .count();
        assert_eq!(st_files, 13, "station st{i}'s files");
    }
}

#[test]
fn a_station_whose_lab_is_unreachable_keeps_recording_and_pushes_later() {
    let dir = tempfile::tempdir().unwrap();
    let home = station(dir.path(), "st1", 5, 3);
    let files = dir.path().join("storage");
    let gone = format!(
        "postgres://{SUPERUSER}@/fowm?host={}&sslmode=disable",
        dir.path()
            .join("no-server")
            .display()
            .to_string()
            .replace('/', "%2F")
    );
    let started = Instant::now();
    let out = run(&mut push(&home, &gone, &files, "st1"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("cannot connect"), "{err}");
    assert!(started.elapsed() < Duration::from_secs(15));
    assert!(
        !files.join("st1").exists(),
        "nothing copied without the lab"
    );
    // Recording goes on locally.
    let r = recorder(&home).wait_with_output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let url = lab();
    let out = ok(&mut push(&home, &url, &files, "st1"));
    assert!(out.contains("pushed 8 episodes"), "{out}");
}

/// The training machine's side: a subset of the lab catalog pulled to local copies, and a
/// pretraining run that reads those copies and records its run and checkpoints in the lab.
#[test]
fn a_training_machine_pretrains_through_pulled_copies_and_finetunes_into_the_lab() {
    let dir = tempfile::tempdir().unwrap();
    let station_home = dir.path().join("st1");
    ok(fowm(&station_home).args([
        "record",
        "policy",
        "--task",
        "reach",
        "--policy",
        "scripted",
        "--size",
        "64",
        "--time-scale",
        "50",
        "--episodes",
        "6",
        "--seed",
        "0",
    ]));
    let url = lab();
    let storage = dir.path().join("storage");
    ok(&mut push(&station_home, &url, &storage, "st1"));
    let trainer = dir.path().join("trainer");
    let at = |files: &Path| {
        let mut c = fowm(&trainer);
        c.arg("--catalog")
            .arg(&url)
            .arg("--episodes-dir")
            .arg(files);
        c
    };
    ok(at(&storage).args([
        "catalog",
        "subset",
        "create",
        "reach",
        "--query",
        "task=reach",
    ]));
    let pulled = dir.path().join("pulled");
    let out = ok(at(&storage)
        .args(["catalog", "pull", "--subset", "reach", "--files"])
        .arg(&pulled));
    assert!(out.contains("6 episodes, 6 files copied"), "{out}");
    // The storage goes away: the run can only read the pulled copies.
    std::fs::rename(&storage, dir.path().join("storage-unmounted")).unwrap();
    ok(at(&pulled)
        .args(["learn", "pretrain", "--subset", "reach", "--task", "reach"])
        .args(["--config", "cpu-state", "--device", "cpu", "--out"])
        .arg(trainer.join("runs/p"))
        .args([
            "--set",
            "train.offline_steps=20",
            "--set",
            "optim.batch_size=16",
        ]));
    let db = url.split('?').next().unwrap().rsplit('/').next().unwrap();
    let runs = server()
        .psql(
            db,
            "SELECT r.name, r.offline_subset, count(c.id) > 0 FROM fowm.runs r \
             LEFT JOIN fowm.checkpoints c ON c.run = r.name GROUP BY r.name, r.offline_subset",
        )
        .unwrap();
    assert_eq!(
        runs.trim(),
        "p|reach|t",
        "the run and its checkpoints are in the lab"
    );
    // Finetuning at a robot with the storage mounted: the trials' files go to the storage,
    // their rows to the lab, each linked to the run and checkpoint that acted.
    std::fs::rename(dir.path().join("storage-unmounted"), &storage).unwrap();
    ok(at(&storage)
        .args([
            "learn", "finetune", "--from", "p", "--device", "cpu", "--size", "64",
        ])
        .args(["--trials", "2", "--eval-episodes", "1"])
        .args(["--set", "optim.batch_size=16", "--out"])
        .arg(trainer.join("runs/f")));
    let trials = server()
        .psql(
            db,
            "SELECT e.source, e.trial, e.checkpoint IN (SELECT id FROM fowm.checkpoints \
             WHERE run = e.run) FROM fowm.episodes e WHERE e.run = 'f' AND e.trial IS NOT NULL \
             ORDER BY e.trial",
        )
        .unwrap();
    assert_eq!(trials.trim(), "online|0|t\nonline|1|t", "{trials}");
    let verify = ok(at(&storage).args(["catalog", "verify"]));
    // 6 pushed, 2 trials and 1 evaluation episode, every file in the storage.
    assert!(verify.contains("9 ok, 0 missing, 0 changed"), "{verify}");
    let lineage = ok(at(&storage).args(["catalog", "lineage", "f"]));
    assert!(lineage.contains("subset reach"), "{lineage}");
}
