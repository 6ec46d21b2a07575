//! `fowm learn` as a user runs it: pretraining from a catalog query on the sim rig with
//! evaluation, resuming a killed run to the weights an uninterrupted run reaches,
//! evaluation episodes recorded and linked in the catalog, behaviour cloning driving the
//! recorder, and the errors a user meets.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{fowm, json_of, ok};
use fowm_testkit::python::test_python;
use fowm_testkit::sqlite::sqlite3;

/// Records `n` scripted episodes of `task` at 64 px (the cpu configs' size) into `home`.
fn record(home: &Path, task: &str, policy: &str, n: u64, seed: u64, eval: bool) {
    let mut c = fowm(home);
    c.args([
        "record", "policy", "--task", task, "--policy", policy, "--size", "64",
    ])
    .args([
        "--time-scale",
        "50",
        "--episodes",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
    ]);
    if eval {
        c.arg("--eval");
    }
    ok(&mut c);
}

fn tensors(sidecar: &Path) -> Vec<(String, tch::Tensor)> {
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(sidecar).unwrap()).unwrap();
    let file = sidecar
        .parent()
        .unwrap()
        .join(meta["tensors"].as_str().unwrap());
    let mut t = tch::Tensor::read_safetensors(file).unwrap();
    t.sort_by(|a, b| a.0.cmp(&b.0));
    t
}

fn pretrain(home: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = fowm(home);
    c.args([
        "learn",
        "pretrain",
        "--query",
        "task=reach source=bc",
        "--task",
        "reach",
    ])
    .args(["--config", "cpu-state", "--device", "cpu", "--out"])
    .arg(out)
    .args(extra);
    c
}

#[test]
fn a_killed_run_resumes_to_the_weights_of_an_uninterrupted_one_and_not_another_seeds() {
    let home = tempfile::tempdir().unwrap();
    record(home.path(), "reach", "scripted", 8, 0, false);
    let steps = [
        "--set",
        "train.offline_steps=60",
        "--set",
        "optim.batch_size=16",
    ];
    let every = ["--set", "train.eval_every=10"];

    // Uninterrupted.
    let a = home.path().join("runs/a");
    let r = json_of(&mut pretrain(
        home.path(),
        &a,
        &[&steps[..], &every[..]].concat(),
    ));
    assert_eq!(r["steps"], 60);
    assert!(r["subset_hash"].as_str().unwrap().starts_with("sha256:"));

    // Killed (SIGKILL) once it has written a checkpoint, then resumed.
    let b = home.path().join("runs/b");
    let mut child = pretrain(home.path(), &b, &[&steps[..], &every[..]].concat())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !b.join("checkpoints/step-00000020.json").exists() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no checkpoint"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    // The kill may land between a checkpoint's sidecar and its catalog row; make sure it did
    // for the latest one: the resume must record the checkpoint it starts from.
    let latest = std::fs::read_dir(b.join("checkpoints"))
        .unwrap()
        .filter_map(|e| {
            let name = e.unwrap().file_name().into_string().unwrap();
            let step = name.strip_prefix("step-")?.strip_suffix(".json")?;
            step.parse::<u64>().ok()
        })
        .max()
        .unwrap();
    sqlite3(
        &home.path().join("catalog.sqlite"),
        &format!("DELETE FROM checkpoints WHERE run = 'b' AND step = {latest}"),
    );
    // Without --resume the directory is refused, not overwritten.
    let out = pretrain(home.path(), &b, &steps).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
    let r = json_of(&mut pretrain(
        home.path(),
        &b,
        &[&steps[..], &every[..], &["--resume"]].concat(),
    ));
    assert_eq!(r["steps"], 60);
    assert!(r["steps_now"].as_u64().unwrap() < 60);

    // The same weights, moments and target as the uninterrupted run, up to float rounding: the
    // same draws were made, but MKL's matrix products may differ in the last bits between
    // processes (they depend on buffer alignment). A run with another seed is far from both.
    let c = home.path().join("runs/c");
    json_of(&mut pretrain(
        home.path(),
        &c,
        &[&steps[..], &["--set", "train.seed=2"]].concat(),
    ));
    let ta = tensors(&a.join("checkpoints/step-00000060.json"));
    let tb = tensors(&b.join("checkpoints/step-00000060.json"));
    let tc = tensors(&c.join("checkpoints/step-00000060.json"));
    assert_eq!(ta.len(), tb.len());
    let rel = |x: &tch::Tensor, y: &tch::Tensor| {
        let x = x.to_kind(tch::Kind::Double);
        let y = y.to_kind(tch::Kind::Double);
        let scale = x.abs().max().double_value(&[]).max(1e-12);
        (&x - &y).abs().max().double_value(&[]) / scale
    };
    let (mut worst, mut other_seed) = (0f64, 0f64);
    for (((na, xa), (nb, xb)), (_, xc)) in ta.iter().zip(&tb).zip(&tc) {
        assert_eq!(na, nb);
        let d = rel(xa, xb);
        assert!(d < 1e-3, "{na} differs after the resume by {d} (relative)");
        worst = worst.max(d);
        if na.starts_with("model.") {
            other_seed = other_seed.max(rel(xa, xc));
        }
    }
    eprintln!("resumed vs uninterrupted: {worst:e} relative at most; another seed: {other_seed:e}");
    assert!(
        other_seed > 1e-2,
        "another seed changes the weights by only {other_seed}"
    );
    // Each step logged once, in order, through to the end.
    let csv = std::fs::read_to_string(b.join("train.csv")).unwrap();
    let logged: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(logged, (1..=60).collect::<Vec<_>>());
    for f in [
        "plots/losses.png",
        "plots/losses.svg",
        "config.toml",
        "metrics.jsonl",
    ] {
        assert!(b.join(f).exists(), "{f}");
    }

    // The run and its checkpoints are in the catalog, with the data's hash.
    let text = sqlite3(
        &home.path().join("catalog.sqlite"),
        "SELECT name, kind, subset_hash IS NOT NULL FROM runs ORDER BY name; \
          SELECT count(*) FROM checkpoints WHERE run = 'b';",
    )
    .join("\n");
    assert!(
        text.contains("a|pretrain|1") && text.contains("b|pretrain|1"),
        "{text}"
    );
    assert!(text.trim_end().ends_with("\n6"), "{text}");

    // Evaluation on the sim rig: episodes recorded as rl, tagged eval, linked to the checkpoint.
    let e = json_of(fowm(home.path()).args([
        "learn",
        "eval",
        "--run",
        "a",
        "--episodes",
        "3",
        "--device",
        "cpu",
        "--size",
        "64",
        "--lambda",
        "3",
    ]));
    assert_eq!(e["episodes"], 3);
    // With its model report: the planner replayed on these 3 episodes at the λ they were run at.
    assert_eq!(e["report"]["checkpoint"], "a@60");
    assert_eq!(e["report"]["planning"]["episodes"], 3);
    assert_eq!(e["report"]["planning"]["lambda"], 3.0);
    assert!(a.join("reports/60/report.md").is_file());
    let q = json_of(fowm(home.path()).args(["catalog", "query", "run=a tag=eval source=rl"]));
    let eps = q.as_array().unwrap();
    assert_eq!(eps.len(), 3, "{q}");
    let id = eps[0]["id"].as_str().unwrap();
    let shown = json_of(fowm(home.path()).args(["catalog", "show", id]));
    let meta = &shown["meta"];
    assert_eq!(meta["checkpoint"], "a@60");
    assert_eq!(meta["extra"]["lambda"], 3.0);
    assert_eq!(meta["extra"]["eval"], true);
    assert!(
        meta["policy"].as_str().unwrap().contains("lambda=3"),
        "{meta}"
    );
}

#[test]
fn mistakes_are_refused_with_the_thing_at_fault_named() {
    let home = tempfile::tempdir().unwrap();
    record(home.path(), "reach", "scripted", 2, 0, false);
    record(home.path(), "pick", "scripted", 1, 0, false);
    let run = |args: &[&str]| {
        let out = fowm(home.path()).args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&[
        "learn",
        "pretrain",
        "--query",
        "status=complete",
        "--task",
        "reach",
        "--config",
        "cpu-state",
        "--out",
        "/tmp/x",
    ]);
    assert!(e.contains("other tasks") && e.contains("(pick)"), "{e}");
    let e = run(&[
        "learn",
        "pretrain",
        "--query",
        "task=reach",
        "--task",
        "reach",
        "--config",
        "cpu-state",
        "--set",
        "planner.lamda=2",
        "--out",
        "/tmp/x",
    ]);
    assert!(e.contains("planner.lamda"), "{e}");
    let e = run(&["learn", "eval", "--run", "nope"]);
    assert!(e.contains("nope"), "{e}");
    let e = run(&[
        "learn", "pretrain", "--subset", "missing", "--task", "reach", "--out", "/tmp/x",
    ]);
    assert!(e.contains("missing"), "{e}");
}

#[test]
fn the_bench_times_rust_against_the_pytorch_eager_implementation() {
    let home = tempfile::tempdir().unwrap();
    let rows = json_of(fowm(home.path()).args([
        "learn",
        "bench",
        "--config",
        "cpu-state",
        "--config",
        "cpu",
        "--iters",
        "2",
        "--device",
        "cpu",
    ]));
    let out = rows;
    let rows = out["rows"].as_array().unwrap();
    // Each config twice: the faithful ensemble and the fused one.
    assert_eq!(rows.len(), 4);
    let variants: Vec<&str> = rows
        .iter()
        .map(|r| r["variant"].as_str().unwrap())
        .collect();
    assert_eq!(variants, ["faithful", "fused", "faithful", "fused"]);
    for r in rows {
        for k in ["update_ms", "torch_update_ms", "plan_ms", "torch_plan_ms"] {
            let v = r[k].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite() && v > 0.0, "{k} = {v} in {r}");
        }
        // The PyTorch side ran on the libtorch the Rust side links.
        let v = r["torch_version"].as_str().unwrap();
        assert!(v.starts_with("2.13.0"), "{v}");
        // Achieved GFLOP/s from the architecture's count, beside the times.
        for k in ["update_gflops", "plan_gflops"] {
            assert!(r[k].as_f64().is_some_and(|g| g > 0.0), "{k} in {r}");
        }
    }
    // A pretraining-loop row per config, and the machine's matmul peak from the same run.
    let loops = out["pretrain_loop"].as_array().unwrap();
    assert_eq!(loops.len(), 2);
    for l in loops {
        assert_eq!(l["what"], "pretrain-loop", "{l}");
        let parts: Vec<&str> = l["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[0].as_str().unwrap())
            .collect();
        assert!(
            parts.contains(&"replay draw") && parts.contains(&"backward: encoder"),
            "{parts:?}"
        );
        assert!(l["median_ms"].as_f64().unwrap() > 0.0);
    }
    assert!(out["matmul_peak_gflops"].as_f64().unwrap() > 1.0, "{out}");
}

#[test]
fn the_profile_breaks_an_update_into_its_parts() {
    let home = tempfile::tempdir().unwrap();
    let p = json_of(fowm(home.path()).args([
        "learn", "profile", "--config", "cpu", "--what", "update", "--iters", "2", "--device",
        "cpu",
    ]));
    let parts: Vec<(String, f64)> = p["parts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| (x[0].as_str().unwrap().to_string(), x[1].as_f64().unwrap()))
        .collect();
    // Every part of an update on a cached batch, in order, each with some time; no replay.
    let names: Vec<&str> = parts.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names.first(), Some(&"target encoder (o1..oH)"), "{names:?}");
    assert_eq!(
        names.last(),
        Some(&"host copies, priority write-back"),
        "{names:?}"
    );
    assert!(!names.contains(&"replay draw"));
    assert!(parts.iter().all(|(_, ms)| *ms >= 0.0));
    // The parts add up to the update (the laps cover it end to end).
    let sum: f64 = parts.iter().map(|(_, ms)| ms).sum();
    let median = p["median_ms"].as_f64().unwrap();
    assert!(
        sum > 0.5 * median && sum < 2.0 * median,
        "{sum} against {median}"
    );
    assert!(
        (p["flop"].as_f64().unwrap() / 1e9 - 5.70).abs() < 0.05,
        "{p}"
    );
    // Anything else is refused by name.
    let out = fowm(home.path())
        .args(["learn", "profile", "--what", "everything"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("everything"));
}

#[test]
fn the_bench_refuses_a_python_with_another_torch() {
    // Ratios between two libtorch versions would not measure the Rust side; this one says 2.11.
    let home = tempfile::tempdir().unwrap();
    let python = home.path().join("python");
    std::fs::write(&python, "#!/bin/sh\necho 2.11.0+cu130\n").unwrap();
    let mut perms = std::fs::metadata(&python).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o755);
    std::fs::set_permissions(&python, perms).unwrap();
    let out = fowm(home.path())
        .args(["learn", "bench", "--config", "cpu-state", "--device", "cpu"])
        .arg("--python")
        .arg(&python)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("torch 2.11.0+cu130") && e.contains("libtorch 2.13.0"),
        "{e}"
    );
}

#[test]
fn a_cloned_policy_drives_the_recorder() {
    let home = tempfile::tempdir().unwrap();
    record(home.path(), "reach", "scripted", 3, 0, false);
    let out = home.path().join("runs/bc");
    let r = json_of(
        fowm(home.path())
            .args(["learn", "bc", "--query", "task=reach", "--task", "reach"])
            .args([
                "--config", "cpu", "--device", "cpu", "--steps", "20", "--out",
            ])
            .arg(&out),
    );
    assert_eq!(r["steps"], 20);
    assert!(r["mse"].as_f64().unwrap().is_finite());
    let policy = format!("checkpoint:{}", out.display());
    let rec = json_of(fowm(home.path()).args([
        "record",
        "policy",
        "--task",
        "reach",
        "--policy",
        &policy,
        "--size",
        "64",
        "--time-scale",
        "20",
        "--episodes",
        "1",
        "--source",
        "bc",
    ]));
    let meta = &rec[0]["meta"];
    assert_eq!(meta["policy"], "checkpoint:bc@20:pi", "{meta}");
    assert_eq!(meta["status"], "complete");
    assert!(meta["length"].as_u64().unwrap() > 0);
}

/// A pretrained state-only run `p` on 6 scripted reach episodes (small and quick).
fn pretrained(home: &Path) {
    record(home, "reach", "scripted", 6, 0, false);
    json_of(&mut pretrain(
        home,
        &home.join("runs/p"),
        &[
            "--set",
            "train.offline_steps=20",
            "--set",
            "optim.batch_size=16",
        ],
    ));
}

fn finetune(home: &Path, out: &str, trials: u32, extra: &[&str]) -> Command {
    let mut c = fowm(home);
    c.args([
        "learn", "finetune", "--from", "p", "--device", "cpu", "--size", "64",
    ])
    .args(["--trials", &trials.to_string()])
    .args(["--set", "optim.batch_size=16", "--out"])
    .arg(home.join(out))
    .args(extra);
    // One evaluation episode unless the test asks for more.
    if !extra.contains(&"--eval-episodes") {
        c.args(["--eval-episodes", "1"]);
    }
    c
}

/// Online priorities in the run's latest checkpoint: one per transition of the online buffer.
fn online_transitions(run_dir: &Path) -> usize {
    let mut sidecars: Vec<_> = std::fs::read_dir(run_dir.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    sidecars.sort();
    let t = tensors(sidecars.last().unwrap());
    let p = t
        .iter()
        .find(|(n, _)| n == "replay.online.priorities")
        .expect("online priorities");
    p.1.numel()
}

#[test]
fn finetuning_records_every_trial_linked_to_its_run_and_checkpoint() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    pretrained(h);
    let r = json_of(&mut finetune(
        h,
        "runs/f",
        3,
        &["--eval-every", "2", "--time-scale", "50"],
    ));
    assert_eq!(
        (r["trials"].as_u64(), r["trials_now"].as_u64()),
        (Some(3), Some(3))
    );
    let evals: Vec<u64> = r["evaluations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_u64().unwrap())
        .collect();
    assert_eq!(evals, [0, 2], "evaluated before trial 0 and after trial 2");

    // The trials, as sqlite3 reads the catalog: source online, indices 0..3, each acted by a
    // checkpoint of this run that the catalog holds.
    let trials = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT e.trial, e.checkpoint, e.variant, c.run, e.length FROM episodes e \
         LEFT JOIN checkpoints c ON c.id = e.checkpoint \
         WHERE e.run = 'f' AND e.source = 'online' ORDER BY e.trial",
    );
    assert_eq!(trials.len(), 3, "{trials:?}");
    let mut steps = 0;
    for (i, row) in trials.iter().enumerate() {
        let c: Vec<&str> = row.split('|').collect();
        assert_eq!(c[0], i.to_string(), "{row}");
        assert!(c[1].starts_with("f@") && c[3] == "f", "{row}");
        assert_eq!(c[2], "base");
        steps += c[4].parse::<usize>().unwrap();
    }
    // Every trial went into the online buffer, once.
    assert_eq!(online_transitions(&h.join("runs/f")), steps);
    // The evaluations are recorded and marked, apart from the trials.
    let evals = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT count(*) FROM episodes e JOIN tags t ON t.seq = e.seq \
         WHERE e.run = 'f' AND e.source = 'rl' AND t.tag = 'eval'",
    );
    assert_eq!(evals, ["2"]);
    // The run names its parent and the offline data's hash.
    let run = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT f.kind, f.parent_run, f.subset_hash = p.subset_hash FROM runs f, runs p \
         WHERE f.name = 'f' AND p.name = 'p'",
    );
    assert_eq!(run, ["finetune|p|1"]);
    for f in [
        "plots/success_vs_trials.png",
        "plots/success_vs_trials.svg",
        "plots/losses.svg",
        "trial.csv",
        "eval.csv",
    ] {
        assert!(h.join("runs/f").join(f).exists(), "{f}");
    }
    // Lineage: trial → checkpoint → run → offline data and hash → parent run.
    let id = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT id FROM episodes WHERE run = 'f' AND source = 'online' AND trial = 1",
    );
    let l = json_of(fowm(h).args(["catalog", "lineage", &id[0]]));
    assert_eq!(l["episode"]["trial"], 1);
    assert_eq!(l["checkpoint"]["run"], "f");
    let chain: Vec<&str> = l["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["run"]["name"].as_str().unwrap())
        .collect();
    assert_eq!(chain, ["f", "p"]);
    assert_eq!(l["runs"][0]["trials"], 3);
    assert_eq!(l["runs"][0]["evaluations"], 2);
    assert_eq!(
        l["runs"][1]["run"]["subset_hash"],
        l["runs"][0]["run"]["subset_hash"]
    );
    let text = ok(fowm(h).args(["catalog", "lineage", "f"]));
    assert!(
        text.contains("parent run  p  pretrain  reach  offline query \"task=reach source=bc\""),
        "{text}"
    );
    // The Table 1 shape, from the catalog's evaluation episodes: one episode each after 0 and 2
    // trials, none after 1.
    let t = json_of(fowm(h).args(["learn", "table", "--row", "ours=f", "--at", "0,1,2"]));
    let cells = &t[0]["cells"];
    assert_eq!(cells[0]["episodes"], 1, "{t}");
    assert!(cells[1].is_null(), "{t}");
    assert_eq!(cells[2]["episodes"], 1, "{t}");
    // Mistakes are named: an unknown parent run, and a run directory already in use.
    let out = fowm(h)
        .args(["learn", "finetune", "--from", "nope", "--out"])
        .arg(h.join("runs/g"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("nope"), "{err}");
    let out = finetune(h, "runs/f", 3, &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--resume"), "{err}");
}

#[test]
fn learning_while_acting_trains_on_every_trial_and_records_the_checkpoint_that_acted() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    pretrained(h);
    let r = json_of(&mut finetune(
        h,
        "runs/w",
        3,
        &[
            "--learn-while-acting",
            "--eval-every",
            "100",
            "--eval-episodes",
            "0",
            "--time-scale",
            "20",
        ],
    ));
    assert_eq!(r["trials"], 3, "{r}");
    // Each trial's updates ran while the next acted: trials 0 and 1 were both acted by the
    // checkpoint before any online update, trial 2 by the one that had seen trial 0.
    let rows = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT e.trial, c.step FROM episodes e JOIN checkpoints c \
         ON c.id = e.checkpoint WHERE e.run = 'w' AND e.source = 'online' ORDER BY e.trial",
    );
    let pre: Vec<String> = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT max(step) FROM checkpoints WHERE run = 'p'",
    );
    let lengths = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT length FROM episodes WHERE run = 'w' AND source = 'online' ORDER BY trial",
    );
    let l0: u64 = lengths[0].parse().unwrap();
    let p: u64 = pre[0].parse().unwrap();
    assert_eq!(
        rows,
        [format!("0|{p}"), format!("1|{p}"), format!("2|{}", p + l0),],
        "{lengths:?}"
    );
    // Every trial was trained on, once: the last checkpoint has one update per step of all
    // three, and every trial is in the online buffer.
    let last = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT max(step) FROM checkpoints WHERE run = 'w'",
    );
    let total: u64 = lengths.iter().map(|l| l.parse::<u64>().unwrap()).sum();
    assert_eq!(last, [(p + total).to_string()]);
    assert_eq!(r["steps"], p + total, "{r}");
    assert_eq!(online_transitions(&h.join("runs/w")), total as usize);
    let logged = std::fs::read_to_string(h.join("runs/w/trial.csv")).unwrap();
    assert_eq!(logged.lines().count(), 4, "a row per trial: {logged}");
}

#[test]
fn finetuning_killed_mid_trial_resumes_with_no_trial_lost_or_counted_twice() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    pretrained(h);
    let episodes = |h: &Path| std::fs::read_dir(h.join("episodes")).unwrap().count();
    // Slow enough (time scale 5) that a trial takes a few seconds of wall time.
    let args = ["--eval-every", "100", "--time-scale", "5"];
    let mut child = finetune(h, "runs/f", 4, &args)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let trial_rows = |h: &Path| {
        std::fs::read_to_string(h.join("runs/f/trial.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    // Kill once a trial from 2 on has its episode file but no log row yet: it is being recorded
    // or learned from. Files by then: the 6 offline episodes, 1 evaluation, one per logged trial.
    // A test thread starved under load may see that late, or not before the run ends; the
    // resume below must hold either way.
    let offline = 6 + 1;
    loop {
        let rows = trial_rows(h);
        if (rows >= 2 && episodes(h) > offline + rows) || child.try_wait().unwrap().is_some() {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(300), "no trials");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();

    let r = json_of(&mut finetune(
        h,
        "runs/f",
        4,
        &[&args[..], &["--resume"]].concat(),
    ));
    assert_eq!(r["trials"], 4);
    assert!(r["trials_now"].as_u64().unwrap() <= 2, "{r}");
    // Each trial index has exactly one complete episode; the one killed mid-way (if the kill
    // landed inside it) was salvaged as such and is not a trial.
    let complete = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT trial, count(*), sum(length) FROM episodes \
         WHERE run = 'f' AND source = 'online' AND status = 'complete' GROUP BY trial",
    );
    let indices: Vec<&str> = complete
        .iter()
        .map(|r| r.split('|').next().unwrap())
        .collect();
    assert_eq!(indices, ["0", "1", "2", "3"], "{complete:?}");
    assert!(
        complete.iter().all(|r| r.split('|').nth(1) == Some("1")),
        "{complete:?}"
    );
    let steps: usize = complete
        .iter()
        .map(|r| r.split('|').nth(2).unwrap().parse::<usize>().unwrap())
        .sum();
    let others = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT status FROM episodes WHERE run = 'f' AND source = 'online' AND status != 'complete'",
    );
    // A cut trial is `recovered`, or `aborted` when the kill came before its first flush.
    assert!(
        others.iter().all(|s| s == "recovered" || s == "aborted"),
        "{others:?}"
    );
    // The online buffer holds those four trials, once each.
    assert_eq!(online_transitions(&h.join("runs/f")), steps);
    // The log has each trial once.
    let logged: Vec<String> = std::fs::read_to_string(h.join("runs/f/trial.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().to_string())
        .collect();
    assert_eq!(logged.len(), 4, "{logged:?}");
}

#[test]
fn an_evaluation_cut_short_is_completed_on_resume_not_restarted_or_counted_short() {
    // Ctrl-C (the run stops itself) and a crash (nothing written after the last episode).
    for signal in ["INT", "KILL"] {
        evaluation_cut_short_then_resumed(signal);
    }
}

fn evaluation_cut_short_then_resumed(signal: &str) {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    pretrained(h);
    let evals = |h: &Path| {
        sqlite3(
            &h.join("catalog.sqlite"),
            "SELECT json_extract(m.meta_json, '$.extra.eval_start'), e.success FROM episodes e \
             JOIN episode_meta m USING (seq) \
             WHERE e.run = 'f' AND e.source = 'rl' AND e.status = 'complete' ORDER BY e.seq",
        )
    };
    // One trial; the only evaluation is the one before it, of 4 episodes of a few seconds each.
    let args = [
        "--eval-episodes",
        "4",
        "--eval-every",
        "100",
        "--time-scale",
        "5",
    ];
    let mut child = finetune(h, "runs/f", 1, &args)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while evals(h).is_empty() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before the kill"
        );
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "no evaluation"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let sent = Command::new("kill")
        .args([format!("-{signal}"), child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    child.wait().unwrap();
    let before = evals(h).len();
    assert!(
        (1..4).contains(&before),
        "SIG{signal}: {before} episodes before"
    );

    let r = json_of(&mut finetune(
        h,
        "runs/f",
        1,
        &[&args[..], &["--resume"]].concat(),
    ));
    assert_eq!(r["trials"], 1, "{r}");
    // Each start once: the episodes before the kill count, and only the rest ran.
    let after = evals(h);
    let starts: Vec<&str> = after.iter().map(|r| r.split('|').next().unwrap()).collect();
    assert_eq!(starts, ["0", "1", "2", "3"], "SIG{signal}: {after:?}");
    // The one evaluation logged covers all four, as the report's tables count them.
    let rows: Vec<String> = std::fs::read_to_string(h.join("runs/f/eval.csv"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(rows.len(), 2, "SIG{signal}, one evaluation: {rows:?}");
    let col = |name: &str| {
        let i = rows[0].split(',').position(|c| c == name).unwrap();
        rows[1].split(',').nth(i).unwrap().to_string()
    };
    let successes = after.iter().filter(|r| r.ends_with("|1")).count();
    assert_eq!(
        (col("episodes"), col("successes")),
        ("4".to_string(), successes.to_string())
    );
}

#[test]
fn an_operator_paces_finetuning_aborts_a_trial_and_stops() {
    use std::collections::VecDeque;
    use std::sync::atomic::AtomicBool;
    use std::sync::Mutex;

    use fowm_learn::runs::finetune::{finetune, FinetuneJob, FinetuneSettings, OfflineData};
    use fowm_record::policy::teleop::{Key, KeySource, ScriptedKeys};
    use fowm_record::recorder::Recorder;
    use fowm_record::rig::{SimRig, SimRigConfig};
    use fowm_sim::task::TaskSpec;

    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    pretrained(h);
    let fhome = fowm_catalog::Home::new(h);
    let mut catalog = fowm_catalog::Catalog::open(&fhome).unwrap();
    let job = FinetuneJob::from_parent(
        &catalog,
        "p",
        OfflineData::Parent,
        None,
        None,
        &["optim.batch_size=16".into()],
        FinetuneSettings {
            name: "op".into(),
            out: h.join("runs/op"),
            variant: "base".into(),
            device: tch::Device::Cpu,
            resume: false,
            buffer: fowm_convert::BufferOptions::new(None),
            quiet: true,
            trials: 5,
            eval_every: 100,
            eval_episodes: Some(0),
            learn_while_acting: false,
        },
    )
    .unwrap();
    let spec = TaskSpec::parse("reach", "base").unwrap();
    let mut rig = SimRig::start(SimRigConfig {
        image_size: 64,
        time_scale: 50.0,
        ..SimRigConfig::new(spec)
    })
    .unwrap();
    let (mut recorder, _) = Recorder::open(&fhome).unwrap();
    // The keyboard, each time it is opened: trial 0 (x at its first step aborts it), trial 0
    // again (no keys), the pause before trial 1 (Enter), trial 1, the pause before trial 2 (q).
    let script: Mutex<VecDeque<Vec<Vec<Key>>>> = Mutex::new(VecDeque::from(vec![
        vec![vec![Key::Char('x')]],
        vec![],
        vec![vec![Key::Enter]],
        vec![],
        vec![vec![Key::Char('q')]],
    ]));
    let open = move || -> std::io::Result<Box<dyn KeySource>> {
        let batches = script.lock().unwrap().pop_front().unwrap_or_default();
        Ok(Box::new(ScriptedKeys::new(batches)))
    };
    let stop = AtomicBool::new(false);
    let r = finetune(
        &job,
        &mut catalog,
        &mut recorder,
        &mut rig,
        Some(&open),
        &stop,
    )
    .unwrap();
    assert_eq!((r.trials, r.stopped), (2, true));
    // Trial 0 twice: the aborted one kept and marked, then the one that counts.
    let rows = sqlite3(
        &h.join("catalog.sqlite"),
        "SELECT e.trial, e.status, (SELECT count(*) FROM tags t WHERE t.seq = e.seq \
         AND t.tag = 'discarded') FROM episodes e WHERE e.run = 'op' ORDER BY e.seq",
    );
    assert_eq!(rows, ["0|aborted|1", "0|complete|0", "1|complete|0"]);
}

#[test]
fn the_reproduction_runs_its_plan_once_and_reports_what_it_measured() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path();
    let docs = home.join("docs");
    let kept = tempfile::tempdir().unwrap();
    let ledger = kept.path().join("ledger");
    let args = |c: &mut Command, updates: &str| {
        c.args([
            "learn",
            "reproduce",
            "--tasks",
            "reach",
            "--parts",
            "table1,lambda,utd,lockstep",
        ])
        .args(["--config", "cpu-state", "--set", "optim.batch_size=16"])
        .args(["--updates", updates, "--seeds", "1", "--trials", "1"])
        .args([
            "--eval-every",
            "1",
            "--eval-episodes",
            "1",
            "--data-scale",
            "0.04",
        ])
        .args(["--time-scale", "50", "--device", "cpu", "--docs"])
        .arg(&docs)
        .arg("--ledger")
        .arg(&ledger);
    };
    let mut c = fowm(home);
    args(&mut c, "10");
    let r = json_of(&mut c);
    // 3 recordings, 1 subset, 3 pretraining runs (TD-MPC, ours, ours on the environment
    // state), 4 Table 1 finetunings, 3 more λ, 2 at utd 4 (ours and TD-MPC), and those 4 (utd
    // 1 and 4) again in lockstep.
    assert_eq!(
        (r["planned"].as_u64(), r["ran"].as_u64()),
        (Some(20), Some(20)),
        "{r}"
    );
    assert_eq!(r["stopped"], false);

    // An independent reader sees the data, the subset and the runs' lineage.
    assert_eq!(
        sqlite3(
            &home.join("catalog.sqlite"),
            "SELECT tag, count(*) FROM tags GROUP BY tag ORDER BY tag"
        ),
        // Two evaluations (before and after the trial) of one episode for each of 13 runs.
        [
            "eval|26",
            "repro-reach-bc-a|2",
            "repro-reach-bc-b|2",
            "repro-reach-explore|1"
        ]
    );
    assert_eq!(
        sqlite3(
            &home.join("catalog.sqlite"),
            "SELECT name, episode_count FROM subsets"
        ),
        ["repro-reach-diverse120|5"]
    );
    let runs = sqlite3(
        &home.join("catalog.sqlite"),
        "SELECT name, kind, coalesce(parent_run, '-'), coalesce(offline_subset, '-') FROM runs \
         ORDER BY name",
    );
    assert_eq!(
        runs,
        [
            "repro-reach-diverse120-ours-env-s1|pretrain|-|repro-reach-diverse120",
            "repro-reach-diverse120-ours-env-s1-ft|finetune|repro-reach-diverse120-ours-env-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1|pretrain|-|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft-lambda0|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft-lambda20|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft-lambda3|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft-lockstep|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft-utd4|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-ours-s1-ft-utd4-lockstep|finetune|repro-reach-diverse120-ours-s1|repro-reach-diverse120",
            "repro-reach-diverse120-tdmpc-s1|pretrain|-|repro-reach-diverse120",
            "repro-reach-diverse120-tdmpc-s1-ft|finetune|repro-reach-diverse120-tdmpc-s1|repro-reach-diverse120",
            "repro-reach-diverse120-tdmpc-s1-ft-lockstep|finetune|repro-reach-diverse120-tdmpc-s1|repro-reach-diverse120",
            "repro-reach-diverse120-tdmpc-s1-ft-utd4|finetune|repro-reach-diverse120-tdmpc-s1|repro-reach-diverse120",
            "repro-reach-diverse120-tdmpc-s1-ft-utd4-lockstep|finetune|repro-reach-diverse120-tdmpc-s1|repro-reach-diverse120",
            "repro-reach-scratch-s1-ft|finetune|-|-",
        ]
    );
    // From scratch: no offline data, no parent, TD-MPC's two Qs; its one trial is in the catalog.
    assert_eq!(
        sqlite3(
            &home.join("catalog.sqlite"),
            "SELECT notes, subset_hash IS NULL FROM runs WHERE name = 'repro-reach-scratch-s1-ft'"
        ),
        ["from scratch: online trials only|1"]
    );
    // Its first trial's state statistics standardise its inputs from then on.
    let sidecars = |run: &str| {
        let mut v: Vec<_> = std::fs::read_dir(home.join("runs").join(run).join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .collect();
        v.sort();
        v.iter()
            .map(|p| {
                serde_json::from_slice::<serde_json::Value>(&std::fs::read(p).unwrap()).unwrap()
            })
            .collect::<Vec<_>>()
    };
    let s = sidecars("repro-reach-scratch-s1-ft");
    assert_eq!(s.len(), 2, "before and after its trial");
    assert_eq!(
        s[0]["layout"]["state_shift"].as_array().map(Vec::len),
        Some(0)
    );
    assert_eq!(
        s[1]["layout"]["state_shift"].as_array().map(Vec::len),
        Some(8)
    );
    assert_eq!(
        s[1]["layout"]["cameras"].as_array().map(Vec::len),
        Some(0),
        "cpu-state"
    );
    let cfg = |run: &str| -> toml::Table {
        sqlite3(
            &home.join("catalog.sqlite"),
            &format!("SELECT config FROM runs WHERE name = '{run}'"),
        )
        .join("\n")
        .parse()
        .unwrap()
    };
    for (run, section, key, want) in [
        ("repro-reach-scratch-s1-ft", "model", "num_q", "2"),
        ("repro-reach-diverse120-tdmpc-s1", "model", "num_q", "2"),
        ("repro-reach-diverse120-ours-s1", "model", "num_q", "5"),
        (
            "repro-reach-diverse120-ours-env-s1",
            "model",
            "use_env_state",
            "true",
        ),
        (
            "repro-reach-diverse120-ours-env-s1-ft",
            "model",
            "use_env_state",
            "true",
        ),
        (
            "repro-reach-diverse120-ours-s1-ft-lambda20",
            "planner",
            "lambda",
            "20.0",
        ),
        (
            "repro-reach-diverse120-tdmpc-s1-ft-utd4",
            "train",
            "utd",
            "4.0",
        ),
        ("repro-reach-diverse120-ours-s1-ft", "train", "utd", "1.0"),
        (
            "repro-reach-diverse120-tdmpc-s1-ft-utd4-lockstep",
            "train",
            "utd",
            "4.0",
        ),
    ] {
        assert_eq!(
            cfg(run)[section][key].to_string(),
            want,
            "{run} {section}.{key}"
        );
    }
    assert_eq!(
        sqlite3(
            &home.join("catalog.sqlite"),
            "SELECT run, count(*) FROM episodes WHERE source = 'online' GROUP BY run ORDER BY run"
        )
        .len(),
        13,
        "one trial per finetuning run"
    );
    // Lockstep: the sim waits for the model, so none of those runs' steps overran, though at
    // time scale 50 (a 4 ms slot) the same runs on the wall clock overrun.
    let overruns = |lockstep: &str| {
        sqlite3(
            &home.join("catalog.sqlite"),
            &format!(
                "SELECT sum(json_extract(m.meta_json, '$.extra.control_overruns')) FROM episodes \
                 e JOIN episode_meta m ON m.seq = e.seq WHERE e.run LIKE '%-ft%' \
                 AND (e.run LIKE '%-lockstep') = {lockstep}"
            ),
        )[0]
        .parse::<u64>()
        .unwrap()
    };
    assert_eq!(overruns("1"), 0);
    assert!(overruns("0") > 0);

    // The report: every cell measured is a number, the plots are PNGs.
    let md = std::fs::read_to_string(docs.join("results.md")).unwrap();
    for row in ["| reach | 0 |", "| reach | 1 |"] {
        let line = md
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("{md}"));
        assert_eq!(line.matches(" ± ").count(), 4, "{line}");
        // Each with the 95 % interval of its pooled episodes.
        assert_eq!(line.matches(" [").count(), 4, "{line}");
    }
    assert!(
        md.contains("| finding | here | measured | Δ [95 % interval] |"),
        "{md}"
    );
    // Each Table 1 method's model report, before the first trial and after the last.
    assert!(md.contains("## Model reports"), "{md}");
    for row in [
        "| reach | ours | pretraining |",
        "| reach | ours | the last trial |",
        "| reach | ours (env. state) | pretraining |",
    ] {
        assert!(md.contains(row), "{row}: {md}");
    }
    // A row whose two trial columns (0 and 1) are measured, with `brackets` intervals in all.
    let cells_and_intervals = |row: &str, brackets: usize| {
        let line = md
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("{row}: {md}"));
        assert_eq!(line.matches(" ± ").count(), 2, "{line}");
        assert_eq!(line.matches(" [").count(), brackets, "{line}");
    };
    // The utd section: each method at 1 and 4 updates per online step, the latter with its
    // difference from the former and that difference's interval; their model reports after
    // the trial.
    for (row, brackets) in [
        ("| reach | ours | 1 |", 2),
        ("| reach | ours | 4 |", 3),
        ("| reach | TD-MPC (+offline) | 1 |", 2),
        ("| reach | TD-MPC (+offline) | 4 |", 3),
    ] {
        cells_and_intervals(row, brackets);
    }
    for row in [
        "| reach | ours, utd 4 | the last trial |",
        "| reach | TD-MPC (+offline), utd 4 | the last trial |",
    ] {
        assert!(md.contains(row), "{row}: {md}");
    }
    assert!(
        !md.contains("| reach | ours, utd 4 | pretraining |"),
        "{md}"
    );
    // The lockstep section: each utd run beside its lockstep repeat, the latter with its
    // difference from the former; ours against TD-MPC under each clock.
    assert!(md.contains("## Acting in lockstep"), "{md}");
    for (row, brackets) in [
        ("| reach | ours | 4 | real time |", 2),
        ("| reach | ours | 4 | lockstep |", 3),
        ("| reach | TD-MPC (+offline) | 1 | real time |", 2),
        ("| reach | TD-MPC (+offline) | 1 | lockstep |", 3),
    ] {
        cells_and_intervals(row, brackets);
    }
    for u in [4, 1] {
        let line = format!("- reach, utd {u}, after 1 trials: ours − TD-MPC (+offline) ");
        let found = md
            .lines()
            .find(|l| l.starts_with(&line))
            .unwrap_or_else(|| panic!("{line}: {md}"));
        assert!(
            found.contains(" in real time, ") && found.matches(" [").count() == 2,
            "{found}"
        );
    }
    assert!(md.contains("`repro-reach-diverse120` | 5 |"), "{md}");
    // The timing row counts every step that acted: evaluation (source rl) and trials (online).
    let steps = |source: &str| {
        sqlite3(
            &home.join("catalog.sqlite"),
            &format!(
                "SELECT sum(length) FROM episodes WHERE source = '{source}' \
                 AND coalesce(run, '') NOT LIKE '%-lockstep'"
            ),
        )[0]
        .clone()
    };
    let timing = md
        .lines()
        .find(|l| l.starts_with("| control steps that overran their slot"))
        .unwrap_or_else(|| panic!("{md}"));
    for (what, source) in [("evaluation", "rl"), ("online trials", "online")] {
        let of = format!(" of {} (", steps(source));
        let part = timing.split(what).nth(1).unwrap();
        assert!(
            part.split(',').next().unwrap().contains(&of),
            "{of}: {timing}"
        );
    }
    // And by method: every method that acted has its own share, and they add up to the whole.
    let by_method = md
        .lines()
        .find(|l| l.starts_with("| the same, by method |"))
        .unwrap_or_else(|| panic!("{md}"));
    let methods: Vec<&str> = by_method
        .trim_start_matches("| the same, by method |")
        .trim_end_matches('|')
        .split("; ")
        .collect();
    let labels: Vec<&str> = methods
        .iter()
        .map(|m| m.split(':').next().unwrap().trim())
        .collect();
    assert_eq!(
        labels,
        [
            "TD-MPC (scratch)",
            "TD-MPC (+offline)",
            "ours",
            "ours (env. state)"
        ],
        "{by_method}"
    );
    let eval_steps: u64 = methods
        .iter()
        .map(|m| {
            let after = m.split("evaluation ").nth(1).unwrap();
            let of = after.split(" of ").nth(1).unwrap();
            of.split(' ').next().unwrap().parse::<u64>().unwrap()
        })
        .sum();
    assert_eq!(eval_steps.to_string(), steps("rl"), "{by_method}");
    assert!(md.contains("## The paper's findings, checked"), "{md}");
    assert!(
        md.contains("learn reproduce --tasks reach --parts table1,lambda,utd,lockstep "),
        "{md}"
    );
    for png in ["table1-reach.png", "lambda.png"] {
        let bytes = std::fs::read(docs.join("results").join(png)).unwrap();
        assert_eq!(&bytes[..4], b"\x89PNG", "{png}");
    }
    // The page shows the SVG charts, each series with its band over seeds.
    for svg in ["table1-reach.svg", "lambda.svg"] {
        assert!(
            md.contains(&format!("(results/{svg})")),
            "{svg} is on the page: {md}"
        );
        let text = std::fs::read_to_string(docs.join("results").join(svg)).unwrap();
        assert!(
            text.starts_with("<svg") && text.contains("<polygon"),
            "{svg}: {text}"
        );
    }

    // A rerun finds everything done and runs nothing.
    let mut c = fowm(home);
    args(&mut c, "10");
    let r = json_of(&mut c);
    assert_eq!(
        (r["ran"].as_u64(), r["already_done"].as_u64()),
        (Some(0), Some(20)),
        "{r}"
    );

    // A fresh home (another machine, a fresh clone) records the same episodes under the same
    // ids, takes every run from the ledger, and rebuilds the same page from its own catalog.
    let other = tempfile::tempdir().unwrap();
    let mut c = fowm(other.path());
    args(&mut c, "10");
    let plan = ok(c.arg("--plan"));
    assert_eq!(plan.matches(" kept ").count(), 16, "{plan}");
    assert_eq!(plan.matches(" to do ").count(), 4, "the data: {plan}");
    let mut c = fowm(other.path());
    args(&mut c, "10");
    let r = json_of(c.arg("--report-only"));
    assert_eq!(
        (
            r["ran"].as_u64(),
            r["restored"].as_u64(),
            r["left"].as_u64()
        ),
        (Some(4), Some(16), Some(0)),
        "the data is recorded again, the 16 runs restored: {r}"
    );
    let ids = |h: &std::path::Path| {
        sqlite3(
            &h.join("catalog.sqlite"),
            "SELECT id, length, return, success FROM episodes WHERE source = 'scripted' \
             ORDER BY id",
        )
    };
    assert_eq!(ids(home), ids(other.path()));
    let tables = |md: &str| -> Vec<String> {
        md.lines()
            .filter(|l| l.starts_with("| reach |"))
            .map(str::to_string)
            .collect()
    };
    let again = std::fs::read_to_string(docs.join("results.md")).unwrap();
    assert!(!tables(&md).is_empty());
    assert_eq!(tables(&md), tables(&again));
    let notes = sqlite3(
        &other.path().join("catalog.sqlite"),
        "SELECT count(*) FROM runs WHERE notes LIKE '%restored from the ledger%'",
    );
    assert_eq!(notes, ["16"]);
    // A restored pretraining run starts a finetuning run as one trained here would.
    let out = fowm(other.path())
        .args([
            "learn",
            "diagnose",
            "repro-reach-diverse120-ours-s1",
            "--device",
            "cpu",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A ledger whose run trained on other episodes than this home records is refused, by name.
    let entry = ledger.join("runs/repro-reach-diverse120-ours-s1/run.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&entry).unwrap()).unwrap();
    v["data"][0]["length"] = 999.into();
    std::fs::write(&entry, v.to_string()).unwrap();
    let third = tempfile::tempdir().unwrap();
    let mut c = fowm(third.path());
    args(&mut c, "10");
    let out = c.arg("--report-only").output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("repro-reach-diverse120-ours-s1") && err.contains("999 steps"),
        "{err}"
    );

    // Other settings in the same home would mix models of another size into the tables.
    let mut c = fowm(home);
    args(&mut c, "20");
    let out = c.output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("reproduce-profile.json") && err.contains("updates: 10 there, 20 here"),
        "{err}"
    );
    // Nor may a report state other settings than its numbers came from.
    let mut c = fowm(home);
    args(&mut c, "20");
    let out = c.arg("--report-only").output().unwrap();
    assert!(
        !out.status.success(),
        "a report with other settings was written"
    );
    // A task the sim does not have is named, and so is a learner the plan does not have.
    for (flag, value, named) in [
        ("--tasks", "reach,moon", "moon"),
        ("--methods", "ours,iql", "\"iql\""),
    ] {
        let out = fowm(home)
            .args(["learn", "reproduce", flag, value, "--plan"])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{flag} {value}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(named),
            "{flag} {value}"
        );
    }
}

#[test]
fn a_run_holds_out_episodes_by_id_hash_and_reports_its_model_on_them() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    record(h, "reach", "scripted", 12, 0, false);
    let db = h.join("catalog.sqlite");
    let run = h.join("runs/p");
    let args = [
        "--set",
        "train.offline_steps=20",
        "--set",
        "train.eval_every=20",
        "--set",
        "train.holdout=0.45",
        "--set",
        "optim.batch_size=16",
        "--eval-rig",
        "sim",
        "--eval-episodes",
        "2",
        "--size",
        "64",
    ];
    let r = json_of(&mut pretrain(h, &run, &args));

    // The split, as Python's hashlib computes it from the ids alone, is what the catalog holds.
    let ids = sqlite3(
        &db,
        "SELECT id FROM episodes WHERE source = 'bc' ORDER BY id",
    );
    let out = Command::new(test_python())
        .args([
            "-c",
            "import hashlib, sys\n\
             for i in sys.argv[1:]:\n\
             \x20   d = hashlib.sha256(b'fowm holdout v1\\0' + i.encode()).digest()\n\
             \x20   if int.from_bytes(d[:8], 'big') / 2**64 < 0.45: print(i)",
        ])
        .args(&ids)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let expected: Vec<String> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let held = sqlite3(
        &db,
        "SELECT episode_id FROM run_holdout WHERE run = 'p' ORDER BY episode_id",
    );
    assert_eq!(held, expected);
    assert!(
        !held.is_empty() && held.len() < ids.len(),
        "{held:?} of {ids:?}"
    );
    // 12 episodes at 0.45: none held out has odds 0.55¹² ≈ 0.08 %.
    assert_eq!(
        sqlite3(&db, "SELECT holdout_share FROM runs WHERE name = 'p'"),
        ["0.45"]
    );

    // Training saw exactly the other episodes' transitions.
    let trained = sqlite3(
        &db,
        "SELECT sum(length) FROM episodes WHERE source = 'bc' AND id NOT IN \
         (SELECT episode_id FROM run_holdout WHERE run = 'p')",
    );
    assert_eq!(r["transitions"].to_string(), trained[0]);

    // Lineage names them.
    let lineage = ok(fowm(h).args(["catalog", "lineage", "p"]));
    assert!(lineage.contains("held out"), "{lineage}");
    assert!(
        held.iter().all(|i| lineage.contains(i.as_str())),
        "{lineage}"
    );

    // The evaluation wrote a report on them, and `learn diagnose` writes the same one.
    let dir = run.join("reports/20");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["held_out_episodes"], held.len());
    assert_eq!(report["checkpoint"], "p@20");
    assert_eq!(report["planning"]["episodes"], 2);
    for f in [
        "report.md",
        "values.png",
        "dynamics.png",
        "planning.png",
        "values.svg",
        "planning.svg",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    let d = json_of(fowm(h).args(["learn", "diagnose", "p@20", "--device", "cpu"]));
    assert_eq!(d["reward"], report["reward"]);
    assert_eq!(d["dynamics"], report["dynamics"]);
    assert_eq!(d["starts"], report["starts"]);

    // The starts figure: one band per evaluation episode here, at the held object's distance to
    // the target in the first environment state, as Python's mcap reads it from each file.
    let files = sqlite3(
        &db,
        "SELECT file FROM episodes WHERE checkpoint = 'p@20' ORDER BY seq",
    );
    assert_eq!(files.len(), 2);
    let out = Command::new(test_python())
        .args([
            "-c",
            "import json, math, sys\n\
             from mcap.reader import make_reader\n\
             for f in sys.argv[1:]:\n\
             \x20   r = make_reader(open(f, 'rb'))\n\
             \x20   m = next(r.iter_messages(topics=['/observation/environment']))[2]\n\
             \x20   s = dict(zip(*(json.loads(m.data)[k] for k in ('names', 'state'))))\n\
             \x20   print(math.hypot(s['object_x_mm'] - s['target_x_mm'], s['object_y_mm'] - s['target_y_mm']))",
        ])
        .args(files.iter().map(|f| h.join("episodes").join(f)))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut starts: Vec<f64> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| l.parse().unwrap())
        .collect();
    starts.sort_by(f64::total_cmp);
    let bands = report["starts"]["bands"].as_array().unwrap();
    assert_eq!(bands.len(), 2, "{bands:?}");
    for (b, want) in bands.iter().zip(&starts) {
        let got = b["nearest_mm"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-3, "{got} against {want}");
        assert_eq!(b["episodes"], 1);
    }
    assert_eq!(report["starts"]["step_limit"], 15);

    // Resuming with another split would train on what the report was measured on: refused.
    // Holding out none differs from the non-empty split above whatever the ids; another share
    // such as 0.1 can pick the very same episodes (odds 0.65¹² ≈ 0.6 % with these random ids),
    // and resuming is then rightly allowed.
    let mut more = args.to_vec();
    more[5] = "train.holdout=0";
    more.push("--resume");
    let out = pretrain(h, &run, &more).output().unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("held out"),
        "{out:?}"
    );
}

#[test]
fn a_model_of_proprioception_and_environment_state_learns_and_acts() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    record(h, "pick", "scripted", 4, 0, false);
    let run = h.join("runs/env");
    let mut c = fowm(h);
    c.args([
        "learn",
        "pretrain",
        "--query",
        "task=pick",
        "--task",
        "pick",
        "--config",
        "cpu-env",
    ])
    .args(["--device", "cpu", "--out"])
    .arg(&run)
    .args([
        "--set",
        "train.offline_steps=10",
        "--set",
        "train.eval_every=10",
        "--set",
        "optim.batch_size=16",
        "--eval-rig",
        "sim",
        "--eval-episodes",
        "1",
        "--size",
        "64",
    ]);
    let r = json_of(&mut c);
    assert_eq!(r["steps"], 10);
    // The model takes 8 proprioceptive values and the pick detector's 4 after them.
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("checkpoints/step-00000010.json")).unwrap())
            .unwrap();
    assert_eq!(meta["layout"]["state_dim"], 12);
    assert_eq!(meta["layout"]["env_dim"], 4);
    assert_eq!(meta["layout"]["cameras"], serde_json::json!([]));
    // It acted on the rig from the detector's live estimate: the evaluation episode is there.
    let db = h.join("catalog.sqlite");
    assert_eq!(
        sqlite3(
            &db,
            "SELECT count(*) FROM episodes WHERE run = 'env' AND source = 'rl'"
        ),
        ["1"]
    );
}

#[test]
fn a_pretraining_run_cut_short_goes_on_in_a_fresh_home_from_the_ledger() {
    let kept = tempfile::tempdir().unwrap();
    let ledger = kept.path().join("ledger");
    let spawn = |home: &Path| {
        let mut c = fowm(home);
        c.args([
            "learn",
            "reproduce",
            "--tasks",
            "reach",
            "--parts",
            "table1",
        ])
        .args(["--config", "cpu-state", "--set", "optim.batch_size=16"])
        .args([
            "--updates",
            "1000000",
            "--seeds",
            "1",
            "--eval-episodes",
            "1",
        ])
        .args(["--data-scale", "0.04", "--device", "cpu", "--docs"])
        .arg(home.join("docs"))
        .arg("--ledger")
        .arg(&ledger)
        .arg("--json")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null());
        c.spawn().unwrap()
    };
    let run = "repro-reach-diverse120-ours-s1";
    let entry = ledger.join("runs").join(run).join("run.json");
    let stop_when = |home: &Path, what: &dyn Fn() -> bool| {
        let mut child = spawn(home);
        let started = Instant::now();
        while !what() {
            assert!(child.try_wait().unwrap().is_none(), "it ended by itself");
            assert!(
                started.elapsed() < Duration::from_secs(300),
                "never got there"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        // Some updates past that point, then Ctrl-C.
        std::thread::sleep(Duration::from_secs(2));
        let sent = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "a stop is a clean exit");
        // The summary counts the step the stop cut short, and every one after it, as left.
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let n = |k: &str| r[k].as_u64().unwrap();
        assert_eq!(r["stopped"], true, "{r}");
        assert_eq!(
            n("left"),
            n("planned") - n("already_done") - n("restored") - n("ran") + 1,
            "{r}"
        );
        assert!(n("left") > 1, "{r}");
    };
    let kept_step = || -> u64 {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&entry).unwrap()).unwrap();
        assert_eq!(v["partial"], true, "{v}");
        let side = v["checkpoint"].as_str().unwrap();
        side.strip_prefix("step-").unwrap()[..8].parse().unwrap()
    };

    let a = tempfile::tempdir().unwrap();
    let a_run = a.path().join("runs").join(run);
    stop_when(a.path(), &|| a_run.join("train.csv").exists());
    let first = kept_step();
    assert!(first > 0, "the stop saved where it got to");

    // A fresh home takes the run up from that checkpoint and gets further.
    let b = tempfile::tempdir().unwrap();
    let db = b.path().join("catalog.sqlite");
    let b_ckpt = b
        .path()
        .join("runs")
        .join(run)
        .join(format!("checkpoints/step-{first:08}.json"));
    stop_when(b.path(), &|| b_ckpt.exists() && db.exists());
    let second = kept_step();
    assert!(second > first, "resumed at {first}, stopped at {second}");
    let notes = sqlite3(&db, &format!("SELECT notes FROM runs WHERE name = '{run}'"));
    assert!(
        notes[0].contains("trained in part (resumed here)"),
        "{notes:?}"
    );
    // Its checkpoints in that home start where the first home stopped.
    let steps = sqlite3(
        &db,
        &format!("SELECT step FROM checkpoints WHERE run = '{run}' ORDER BY step"),
    );
    assert_eq!(steps, [first.to_string(), second.to_string()]);
}

#[test]
fn a_run_this_home_left_unfinished_gives_way_to_the_one_the_ledger_holds_finished() {
    let kept = tempfile::tempdir().unwrap();
    let ledger = kept.path().join("ledger");
    let reproduce = |home: &Path, extra: &[&str]| {
        let mut c = fowm(home);
        c.args([
            "learn",
            "reproduce",
            "--tasks",
            "reach",
            "--parts",
            "table1",
        ])
        .args(["--methods", "ours", "--config", "cpu-state"])
        .args(["--set", "optim.batch_size=16", "--updates", "10"])
        .args(["--seeds", "1", "--trials", "1", "--eval-every", "1"])
        .args(["--eval-episodes", "1", "--data-scale", "0.04"])
        .args(["--time-scale", "50", "--device", "cpu", "--docs"])
        .arg(home.join("docs"))
        .arg("--ledger")
        .arg(&ledger)
        .args(extra);
        c
    };
    let run = "repro-reach-diverse120-ours-s1";
    // Homes A and C record the data and begin the pretraining run themselves (3 of its 10
    // updates); C's also evaluated, so it recorded an episode.
    let begin = |home: &Path, eval: bool| {
        json_of(&mut reproduce(home, &["--report-only"]));
        let mut c = fowm(home);
        c.args(["learn", "pretrain", "--subset", "repro-reach-diverse120"])
            .args([
                "--task",
                "reach",
                "--config",
                "cpu-state",
                "--device",
                "cpu",
            ])
            .args([
                "--set",
                "optim.batch_size=16",
                "--set",
                "train.offline_steps=3",
            ])
            .arg("--out")
            .arg(home.join("runs").join(run));
        if eval {
            c.args(["--set", "train.eval_every=3", "--eval-rig", "sim"])
                .args(["--eval-episodes", "1", "--size", "64", "--time-scale", "50"]);
        }
        ok(&mut c);
    };
    let a = tempfile::tempdir().unwrap();
    let c = tempfile::tempdir().unwrap();
    begin(a.path(), false);
    begin(c.path(), true);
    // Home B runs the plan to its end and keeps it in the ledger.
    let b = tempfile::tempdir().unwrap();
    let r = json_of(&mut reproduce(b.path(), &[]));
    assert_eq!(r["stopped"], false, "{r}");

    // A takes the ledger's finished run in place of its own: only the ledger's checkpoint is
    // in its catalog, and its own run's files are kept aside, as the run's notes say.
    let r = json_of(&mut reproduce(a.path(), &["--report-only"]));
    assert_eq!(
        r["restored"], 2,
        "the pretraining run and its finetuning: {r}"
    );
    let db = a.path().join("catalog.sqlite");
    assert_eq!(
        sqlite3(
            &db,
            &format!("SELECT step FROM checkpoints WHERE run = '{run}' ORDER BY step")
        ),
        ["10"]
    );
    let aside = a.path().join("runs").join(format!("{run}.superseded"));
    assert!(
        aside.join("checkpoints/step-00000003.json").exists(),
        "kept"
    );
    assert!(!a
        .path()
        .join("runs")
        .join(run)
        .join("checkpoints/step-00000003.json")
        .exists());
    let notes = sqlite3(&db, &format!("SELECT notes FROM runs WHERE name = '{run}'"));
    assert!(
        notes[0].contains("replaced this home's unfinished run")
            && notes[0].contains(".superseded"),
        "{notes:?}"
    );

    // C's run recorded an episode, which must keep the run it came from: refused, naming the
    // run and the way out, and C is as it was.
    let out = reproduce(c.path(), &["--report-only"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(run) && err.contains("1 episodes") && err.contains("fresh home"),
        "{err}"
    );
    let db = c.path().join("catalog.sqlite");
    assert_eq!(
        sqlite3(
            &db,
            &format!("SELECT step FROM checkpoints WHERE run = '{run}'")
        ),
        ["3"]
    );
    assert!(c
        .path()
        .join("runs")
        .join(run)
        .join("checkpoints/step-00000003.json")
        .exists());
    assert!(!c
        .path()
        .join("runs")
        .join(format!("{run}.superseded"))
        .exists());
}
