//! The `fowm` command end to end, as a user runs it: the README's catalog walk-through, bad input,
//! two writers at once, and the catalog read by independent tools (Python's sqlite3, jsonschema).

use crate::common::{fowm, json_of, ok, run};

use std::path::{Path, PathBuf};
use std::process::Command;

use fowm_testkit::python::test_python;
use serde_json::Value;

fn py(script: &str, args: &[&Path]) -> String {
    let out = Command::new(test_python())
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// A home with 40 generated episodes added.
fn demo_home() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    let meta = dir.path().join("meta");
    ok(fowm(&home).args(["catalog", "init"]));
    ok(fowm(&home)
        .args(["catalog", "demo-data", "--episodes", "40", "--out"])
        .arg(&meta));
    let mut add = fowm(&home);
    add.args(["catalog", "add", "--meta"]);
    for e in std::fs::read_dir(&meta).unwrap() {
        add.arg(e.unwrap().path());
    }
    assert!(ok(&mut add).contains("added 40 new"));
    (dir, home, meta)
}

#[test]
fn help_lists_every_subcommand() {
    let out = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).arg("--help"));
    for sub in ["sim", "record", "episode", "catalog", "convert", "learn"] {
        assert!(
            out.contains(&format!("  {sub} ")),
            "{sub} missing from --help:\n{out}"
        );
        let help = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args([sub, "--help"]));
        assert!(help.contains("Usage: fowm"), "{sub} --help: {help}");
    }
    for opt in [
        "--home",
        "--catalog",
        "--json",
        "--version",
        "--verbose",
        "--quiet",
    ] {
        assert!(out.contains(opt), "{opt} missing");
    }
    assert!(
        out.contains("Exit status: 0") && out.contains("1 when a check"),
        "{out}"
    );
    let v = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).arg("--version"));
    assert_eq!(v.trim(), format!("fowm {}", env!("CARGO_PKG_VERSION")));
    // The learner's commands are listed and explained as fowm's own, however help is asked for.
    let learn = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args(["learn", "--help"]));
    for s in [
        "Usage: fowm learn",
        "pretrain",
        "finetune",
        "--home",
        "--json",
    ] {
        assert!(learn.contains(s), "{s} missing from learn --help:\n{learn}");
    }
    let asked = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args(["help", "learn"]));
    assert_eq!(asked, learn);
    let sub = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args(["learn", "pretrain", "--help"]));
    assert!(sub.contains("Usage: fowm learn pretrain"), "{sub}");
}

/// What the dynamic loader loads for `args`, as glibc's `LD_DEBUG=libs` reports it.
fn libraries_loaded(exe: &str, args: &[&str]) -> String {
    let out = Command::new(exe)
        .args(args)
        .env("LD_DEBUG", "libs")
        .output()
        .unwrap();
    assert!(out.status.success(), "{exe} {args:?}: {:?}", out.status);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn commands_that_do_not_learn_start_without_libtorch() {
    // libtorch costs about a second and 500 MB to load; only the learner executable links it.
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().to_str().unwrap();
    for args in [
        &["--version"][..],
        &["--home", home, "catalog", "init"],
        &["--home", home, "catalog", "ls"],
    ] {
        let libs = libraries_loaded(env!("CARGO_BIN_EXE_fowm"), args);
        assert!(
            libs.contains("calling init"),
            "LD_DEBUG said nothing: {libs}"
        );
        assert!(
            !libs.contains("libtorch") && !libs.contains("libc10"),
            "fowm {args:?} loaded libtorch:\n{libs}"
        );
    }
    let libs = libraries_loaded(env!("CARGO_BIN_EXE_fowm-learn"), &["--version"]);
    assert!(libs.contains("libtorch_cpu"), "{libs}");
}

#[test]
fn warnings_reach_stderr_and_rust_log_is_checked() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("h");
    ok(fowm(&home).args(["catalog", "init"]));
    let out = run(fowm(&home)
        .args(["catalog", "ls"])
        .env("RUST_LOG", "info,fowm_record=loud"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning: RUST_LOG directive \"fowm_record=loud\""),
        "{err}"
    );
}

#[test]
fn a_closed_pipe_ends_a_listing_quietly_and_a_full_disk_is_an_error() {
    // `fowm catalog ls | head`: the reader goes away before the listing is written.
    let (_dir, home, _) = demo_home();
    let mut child = fowm(&home)
        .args(["catalog", "ls"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The child is still loading libtorch when its reader closes.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(!err.contains("panicked"), "{err}");

    // Output that cannot be written is not silently dropped.
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let out = fowm(&home)
        .args(["catalog", "ls"])
        .stdout(full)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("writing to stdout") && err.contains("No space left"),
        "{err}"
    );
}

#[test]
fn the_command_carries_libtorchs_cuda_backend() {
    // So that the same build uses a GPU where one exists.
    let r = json_of(Command::new(env!("CARGO_BIN_EXE_fowm")).args(["learn", "devices"]));
    assert_eq!(r["cuda_backend"], true, "{r}");
    assert!(r["cpu_threads"].as_i64().unwrap() >= 1);
}

#[test]
fn the_learner_runs_under_its_tuned_runtime_unless_told_otherwise() {
    let devices = |env: &[(&str, &str)]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_fowm"));
        c.args(["learn", "devices", "--json"])
            .env_remove("GOMP_SPINCOUNT")
            .env_remove("OMP_WAIT_POLICY")
            .env_remove("FOWM_RUNTIME")
            .env_remove("FOWM_OPENMP_SET");
        for (k, v) in env {
            c.env(k, v);
        }
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<Value>(&out.stdout).unwrap()["runtime"].clone()
    };
    // Tuned: libgomp was started with passive waiting (the program re-executed itself, its
    // arguments intact: --json still took effect), glibc keeps freed memory, threads are split.
    let r = devices(&[]);
    assert_eq!(r["openmp"], serde_json::json!(["GOMP_SPINCOUNT=0"]), "{r}");
    assert_eq!(r["allocator"].as_array().unwrap().len(), 3, "{r}");
    assert_eq!(r["threads"][1], 1, "{r}");
    // A user's own settings win.
    let r = devices(&[("GOMP_SPINCOUNT", "5000"), ("MALLOC_TOP_PAD_", "1048576")]);
    assert_eq!(
        r["openmp"],
        serde_json::json!(["GOMP_SPINCOUNT=5000"]),
        "{r}"
    );
    assert_eq!(r["allocator"].as_array().unwrap().len(), 2, "{r}");
    // FOWM_RUNTIME=plain changes nothing.
    let r = devices(&[("FOWM_RUNTIME", "plain")]);
    assert_eq!(r["tuned"], false);
    assert_eq!(r["openmp"], serde_json::json!([]), "{r}");
    assert!(
        r["allocator"].as_array().unwrap().is_empty() && r["threads"].is_null(),
        "{r}"
    );
}

#[test]
fn sim_serve_speaks_the_protocol_to_our_client() {
    use std::io::BufRead;
    let mut child = Command::new(env!("CARGO_BIN_EXE_fowm"))
        .args([
            "--json",
            "sim",
            "serve",
            "--port",
            "0",
            "--rich-port",
            "0",
            "--real-port",
            "0",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addrs: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
    let port = |k: &str| -> u16 {
        addrs[k]
            .as_str()
            .unwrap()
            .rsplit(':')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let cfg = fowm_xarm::client::ClientConfig {
        command_port: port("command"),
        report_port: Some(port("real_report")),
        ..fowm_xarm::client::ClientConfig::new("127.0.0.1")
    };
    let envelope = fowm_xarm::envelope::Envelope::new(Default::default()).unwrap();
    let result = fowm_xarm::client::XArmClient::connect(cfg, envelope).and_then(|mut c| {
        c.bring_up(0)?;
        Ok((c.version().axes, c.state()?))
    });
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(result.unwrap(), (7, 2), "an xArm 7, ready after bring-up");
}

#[test]
fn sim_render_writes_every_camera_into_a_png() {
    let dir = tempfile::tempdir().unwrap();
    for (task, size, cameras) in [("reach", 224u32, 1u32), ("kitchen", 84, 2)] {
        let out = dir.path().join(format!("{task}.png"));
        ok(Command::new(env!("CARGO_BIN_EXE_fowm"))
            .args([
                "sim",
                "render",
                "--task",
                task,
                "--seed",
                "3",
                "--size",
                &size.to_string(),
                "--out",
            ])
            .arg(&out));
        let png = std::fs::read(&out).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let dim = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
        assert_eq!(
            (dim(16), dim(20)),
            (size * cameras, size),
            "{task}: cameras side by side"
        );
    }
    let bad = run(Command::new(env!("CARGO_BIN_EXE_fowm"))
        .args(["sim", "render", "--task", "push", "--out", "x.png"]));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("'push'") && err.contains("possible values: reach, pick, kitchen"),
        "{err}"
    );
}

#[test]
fn sim_bench_runs_and_reports_each_figure() {
    // Behaviour only: the figures themselves are for people to read, not for a test to time.
    let out = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args([
        "sim",
        "bench",
        "--calls",
        "5",
        "--seconds",
        "0.1",
        "--states",
        "20",
    ]));
    for call in [
        "render 224x224",
        "render 84x84",
        "get_state",
        "get_position",
        "get_joint_angles",
        "servo streaming",
        "success detectors",
        "reach-object-over-target v1",
        "pick-grasp-lift v1",
        "kitchen-pot-in-sink v1",
    ] {
        assert!(out.contains(call), "{call} missing:\n{out}");
    }
    let j = json_of(Command::new(env!("CARGO_BIN_EXE_fowm")).args([
        "sim",
        "bench",
        "--calls",
        "5",
        "--seconds",
        "0.1",
        "--states",
        "5",
    ]));
    let detectors = j["detectors"].as_array().unwrap();
    assert_eq!(detectors.len(), 8, "every task and variant");
    for d in detectors {
        assert_eq!(d["states"], 5);
        let s = &d["success"];
        let judged: u64 = ["true_pos", "false_pos", "false_neg", "true_neg"]
            .iter()
            .map(|k| s[k].as_u64().unwrap())
            .sum();
        assert_eq!(judged, 5, "{d}");
    }
    assert_eq!(j["render"].as_array().unwrap().len(), 2);
    assert_eq!(j["latency"].as_array().unwrap().len(), 3);
    assert!(j["streaming"]["achieved_hz"].as_f64().unwrap() > 0.0);
}

#[test]
fn walk_through() {
    let (dir, home, _meta) = demo_home();
    let ls = ok(fowm(&home).args(["catalog", "ls", "--limit", "5"]));
    assert_eq!(ls.lines().count(), 6, "header + 5 rows:\n{ls}");

    let rows = json_of(fowm(&home).args(["catalog", "query", "task=reach source=bc,teleop"]));
    let rows = rows.as_array().unwrap();
    assert!(!rows.is_empty());
    assert!(rows
        .iter()
        .all(|r| r["task"] == "reach" && (r["source"] == "bc" || r["source"] == "teleop")));

    let stats = json_of(fowm(&home).args(["catalog", "stats", "--by", "task"]));
    let total: u64 = stats
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["episodes"].as_u64().unwrap())
        .sum();
    assert_eq!(total, 40);
    assert_eq!(stats[0]["group"], serde_json::json!({"task": "kitchen"}));
    assert!(stats[0]["success_rate"].as_f64().is_some());

    // Curate: tag, then freeze base and diverse.
    let first = rows[0]["id"].as_str().unwrap().to_string();
    // A prefix that names one episode: the first 10 characters of a ULID are its millisecond,
    // shared by episodes generated together, so take 8 of the random ones too.
    ok(fowm(&home).args(["catalog", "tag", &first[..18], "--add", "checked"]));
    let tagged = ok(fowm(&home).args(["catalog", "query", "--ids", "tag=checked"]));
    assert_eq!(tagged.trim(), first);
    let base = json_of(fowm(&home).args([
        "catalog",
        "subset",
        "create",
        "base",
        "--query",
        "task=reach source=bc",
    ]));
    let diverse = json_of(fowm(&home).args([
        "catalog",
        "subset",
        "create",
        "diverse",
        "--query",
        "task=reach source=bc,scripted",
    ]));
    assert!(base["content_hash"]
        .as_str()
        .unwrap()
        .starts_with("sha256:"));
    let list = json_of(fowm(&home).args(["catalog", "subset", "list"]));
    assert_eq!(list.as_array().unwrap().len(), 2);
    let diff = json_of(fowm(&home).args(["catalog", "subset", "diff", "base", "diverse"]));
    assert_eq!(diff["only_a"].as_array().unwrap().len(), 0);
    assert_eq!(
        diff["common"].as_u64().unwrap() + diff["only_b"].as_array().unwrap().len() as u64,
        diverse["members"].as_array().unwrap().len() as u64
    );

    // More data arrives: the subset stays frozen until refreshed.
    let more = dir.path().join("more");
    ok(fowm(&home)
        .args([
            "catalog",
            "demo-data",
            "--episodes",
            "20",
            "--seed",
            "2",
            "--out",
        ])
        .arg(&more));
    let mut add = fowm(&home);
    add.args(["catalog", "add", "--meta"]);
    for e in std::fs::read_dir(&more).unwrap() {
        add.arg(e.unwrap().path());
    }
    ok(&mut add);
    let shown = json_of(fowm(&home).args(["catalog", "subset", "show", "base"]));
    assert_eq!(shown["members"], base["members"]);
    let matching = ok(fowm(&home).args(["catalog", "query", "--ids", "task=reach source=bc"]));
    let frozen = base["members"].as_array().unwrap().len();
    assert!(
        matching.lines().count() > frozen,
        "seed 2 adds reach bc episodes"
    );
    let refresh = json_of(fowm(&home).args(["catalog", "subset", "refresh", "base"]));
    assert_eq!(refresh["applied"], true);
    assert_eq!(
        refresh["added"].as_array().unwrap().len(),
        matching.lines().count() - frozen
    );
    let now = json_of(fowm(&home).args(["catalog", "subset", "show", "base"]));
    assert_eq!(
        now["episode_count"].as_u64().unwrap() as usize,
        matching.lines().count()
    );

    let show = json_of(fowm(&home).args(["catalog", "show", &first]));
    assert_eq!(show["tags"], serde_json::json!(["checked"]));
    assert_eq!(show["meta"]["id"], first.as_str());

    // verify: clean, then a deleted and a changed file, then an orphan.
    assert!(ok(fowm(&home).args(["catalog", "verify"])).contains("60 ok"));
    let files: Vec<PathBuf> = std::fs::read_dir(home.join("episodes/demo"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    std::fs::remove_file(&files[0]).unwrap();
    std::fs::write(&files[1], "changed").unwrap();
    std::fs::write(home.join("episodes/stray.mcap"), "x").unwrap();
    let v = run(fowm(&home).args(["catalog", "verify"]));
    assert_eq!(v.status.code(), Some(1));
    let text = String::from_utf8_lossy(&v.stdout);
    assert!(text.contains("1 missing, 1 changed"), "{text}");
    assert!(text.contains("1 orphan"), "{text}");
    assert!(text.contains(&files[0].display().to_string()));

    // Read-only SQL.
    let n = json_of(fowm(&home).args(["catalog", "sql", "SELECT count(*) AS n FROM episodes"]));
    assert_eq!(n[0]["n"], 60);
    for bad in [
        "DELETE FROM episodes",
        "DROP TABLE episodes",
        "UPDATE episodes SET task = 'x'",
    ] {
        let out = run(fowm(&home).args(["catalog", "sql", bad]));
        assert!(!out.status.success(), "{bad} ran");
    }
    assert_eq!(
        json_of(fowm(&home).args(["catalog", "sql", "SELECT count(*) AS n FROM episodes"]))[0]["n"],
        60
    );
}

#[test]
fn a_query_that_starts_with_a_minus_needs_no_double_dash() {
    let (_dir, home, _meta) = demo_home();
    let all = ok(fowm(&home).args(["catalog", "query", "--ids", ""]));
    let teleop = ok(fowm(&home).args(["catalog", "query", "--ids", "source=teleop"]));
    let others = ok(fowm(&home).args(["catalog", "query", "-source=teleop", "--ids"]));
    let (teleop, others) = (teleop.lines().count(), others.lines().count());
    assert!(teleop > 0 && others > 0);
    assert_eq!(teleop + others, all.lines().count());
    // The same as an option's value, wherever a query is taken.
    let stats = json_of(fowm(&home).args([
        "catalog",
        "stats",
        "--by",
        "source",
        "--query",
        "-source=teleop",
    ]));
    assert!(stats
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["group"]["source"] != "teleop"));
    ok(fowm(&home).args([
        "catalog",
        "tag",
        "--query",
        "-source=teleop",
        "--add",
        "not-teleop",
    ]));
    let tagged = ok(fowm(&home).args(["catalog", "query", "--ids", "tag=not-teleop"]));
    assert_eq!(tagged.lines().count(), others);
    let subset = json_of(fowm(&home).args([
        "catalog",
        "subset",
        "create",
        "no-teleop",
        "--query",
        "-source=teleop",
    ]));
    assert_eq!(subset["episode_count"], others as u64, "{subset}");
    // Flags are still flags.
    assert!(ok(fowm(&home).args(["catalog", "query", "-h"])).contains("Usage"));
}

#[test]
fn bash_completes_subcommands_learn_included_and_the_values_of_task() {
    let script = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args(["completions", "bash"]));
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("fowm.bash");
    std::fs::write(&file, script).unwrap();
    // What bash offers after the words typed so far, as its completion machinery calls it.
    let offers = |words: &[&str]| -> Vec<String> {
        let line = words.join(" ");
        let program = format!(
            "source {file}; COMP_WORDS=({line}); COMP_CWORD={cword}; COMP_LINE='{line}'; \
             COMP_POINT=${{#COMP_LINE}}; _fowm fowm \"${{COMP_WORDS[COMP_CWORD]}}\" \
             \"${{COMP_WORDS[COMP_CWORD-1]}}\"; printf '%s\\n' \"${{COMPREPLY[@]}}\"",
            file = file.display(),
            cword = words.len() - 1,
        );
        let out = Command::new("bash")
            .args(["-c", &program])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .map(String::from)
            .collect()
    };
    let top = offers(&["fowm", "''"]);
    for sub in ["catalog", "learn", "record", "completions"] {
        assert!(top.contains(&sub.to_string()), "{top:?}");
    }
    assert_eq!(offers(&["fowm", "learn", "pre"]), ["pretrain"]);
    assert_eq!(
        offers(&["fowm", "record", "policy", "--task", "''"]),
        ["reach", "pick", "kitchen"]
    );
    // A closed pipe ends the listing quietly.
    let mut head = Command::new(env!("CARGO_BIN_EXE_fowm"))
        .args(["completions", "zsh"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(head.stdout.take());
    assert!(head.wait().unwrap().success());
}

#[test]
fn help_lists_the_values_that_task_variant_source_and_device_take() {
    let help = |args: &[&str]| ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args(args));
    let record = help(&["record", "policy", "--help"]);
    let record = record.split_whitespace().collect::<Vec<_>>().join(" ");
    for listed in [
        "[possible values: reach, pick, kitchen]",
        "[possible values: base, distractor, shape, colour]",
        "[possible values: bc, rl, scripted]",
    ] {
        assert!(record.contains(listed), "{listed}:\n{record}");
    }
    let import = help(&["convert", "import-lerobot", "--help"]);
    // Help wraps at any word: compare it unwrapped.
    let import = import.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        import.contains("[possible values: teleop, bc, rl, online, scripted]"),
        "{import}"
    );
    let learn = help(&["learn", "pretrain", "--help"]);
    for listed in ["- auto: CUDA when present", "- cpu", "- cuda"] {
        assert!(learn.contains(listed), "{listed}:\n{learn}");
    }
}

#[test]
fn metadata_paths_are_read_relative_to_the_metadata_file() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    ok(fowm(&home).args(["catalog", "init"]));
    // Sidecar metadata next to an episode inside the home, and a batch file elsewhere.
    let inside = home.join("episodes/2026-03");
    std::fs::create_dir_all(&inside).unwrap();
    std::fs::write(inside.join("a.mcap"), "a").unwrap();
    let meta = r#"{"task": "reach", "source": "teleop", "variant": "base", "success": true,
        "length": 5, "fps": 10, "started_at": "2026-03-01T00:00:00Z", "file": "a.mcap"}"#;
    std::fs::write(inside.join("a.json"), meta).unwrap();
    let outside = dir.path().join("lab");
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("b.mcap"), "b").unwrap();
    std::fs::write(
        outside.join("batch.json"),
        format!("[{}]", meta.replace("a.mcap", "b.mcap")),
    )
    .unwrap();
    // Metadata named relative to the current folder, as a user types it.
    ok(fowm(&home).current_dir(dir.path()).args([
        "catalog",
        "add",
        "--meta",
        "home/episodes/2026-03/a.json",
        "lab/batch.json",
    ]));
    let files =
        json_of(fowm(&home).args(["catalog", "sql", "SELECT file FROM episodes ORDER BY file"]));
    let mut got: Vec<String> = files
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["file"].as_str().unwrap().to_string())
        .collect();
    got.sort();
    let mut want = vec![
        "2026-03/a.mcap".to_string(),
        outside.join("b.mcap").to_string_lossy().into_owned(),
    ];
    want.sort();
    assert_eq!(
        got, want,
        "inside the home: relative to episodes/; outside: absolute"
    );
    // Adding the same sidecar again updates, it does not duplicate.
    let again = json_of(
        fowm(&home)
            .args(["catalog", "add", "--meta"])
            .arg(inside.join("a.json")),
    );
    assert_eq!(
        (again["inserted"].as_u64(), again["updated"].as_u64()),
        (Some(0), Some(1))
    );
    // Only episode files belong under episodes/: verify lists the sidecar JSON as an orphan.
    let v = run(fowm(&home).args(["catalog", "verify"]));
    assert!(String::from_utf8_lossy(&v.stdout).contains("a.json"));
}

#[test]
fn bad_input_gets_a_clear_error() {
    let (dir, home, _) = demo_home();
    let out = run(fowm(&home).args(["catalog", "query", "task=reach colour=red"]));
    // A failed command exits 2; 1 is kept for a check that found problems.
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("\"colour=red\"") && err.contains("valid keys"),
        "{err}"
    );

    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"task": "reach", "source": "bc", "variant": "base", "sucess": true}"#,
    )
    .unwrap();
    let out = run(fowm(&home).args(["catalog", "add", "--meta"]).arg(&bad));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("bad.json") && err.contains("sucess"), "{err}");

    let lines = dir.path().join("two.jsonl");
    std::fs::write(&lines, "{\"task\": \"reach\"}\n\n{not json\n").unwrap();
    let err = String::from_utf8_lossy(
        &run(fowm(&home).args(["catalog", "add", "--meta"]).arg(&lines)).stderr,
    )
    .into_owned();
    assert!(err.contains("two.jsonl:1"), "{err}");

    let nowhere = dir.path().join("nowhere");
    let out = run(fowm(&nowhere).args(["catalog", "ls"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("fowm catalog init"),
        "{err}"
    );
    assert!(!nowhere.exists(), "reading must not create a catalog");

    let err = String::from_utf8_lossy(&run(fowm(&home).args(["catalog", "show", "ZZZZ"])).stderr)
        .into_owned();
    assert!(err.contains("no episode with id \"ZZZZ\""), "{err}");
}

#[test]
fn two_processes_adding_at_once_lose_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    ok(fowm(&home).args(["catalog", "init"]));
    let mut lists = Vec::new();
    for w in 0..2 {
        let eps = home.join(format!("episodes/w{w}"));
        std::fs::create_dir_all(&eps).unwrap();
        let mut text = String::new();
        for i in 0..1000 {
            let file = eps.join(format!("{i}.ep"));
            std::fs::write(&file, format!("writer {w} episode {i}")).unwrap();
            let m = serde_json::json!({
                "task": "reach", "source": "bc", "variant": "base", "success": i % 2 == 0,
                "length": 10, "fps": 10.0, "started_at": "2026-02-01T00:00:00Z",
                "file": file, "operator": format!("writer-{w}"),
            });
            text.push_str(&m.to_string());
            text.push('\n');
        }
        let list = dir.path().join(format!("w{w}.jsonl"));
        std::fs::write(&list, text).unwrap();
        lists.push(list);
    }
    // One transaction per row, so the two writers interleave.
    let children: Vec<_> = lists
        .iter()
        .map(|l| {
            fowm(&home)
                .args(["catalog", "add", "--batch-size", "1", "--meta"])
                .arg(l)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for c in children {
        let out = c.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // Counted by an independent reader.
    let counts = py(
        "import sqlite3, sys\n\
         c = sqlite3.connect(sys.argv[1])\n\
         print(c.execute('PRAGMA integrity_check').fetchone()[0])\n\
         for op, n in c.execute('SELECT operator, count(DISTINCT file) FROM episodes GROUP BY operator ORDER BY operator'):\n\
         \x20   print(op, n)\n",
        &[&home.join("catalog.sqlite")],
    );
    assert_eq!(counts, "ok\nwriter-0 1000\nwriter-1 1000\n");
}

#[test]
fn independent_readers_accept_what_we_write() {
    let (_dir, home, meta) = demo_home();
    ok(fowm(&home).args([
        "catalog",
        "subset",
        "create",
        "base",
        "--query",
        "source=bc",
    ]));
    // Python's sqlite3 reads the catalog: schema version, tables, and every stored metadata
    // record parses as JSON that agrees with its row.
    let out = py(
        "import sqlite3, sys, json\n\
         c = sqlite3.connect(sys.argv[1])\n\
         assert c.execute('PRAGMA integrity_check').fetchone()[0] == 'ok'\n\
         print(c.execute('PRAGMA user_version').fetchone()[0])\n\
         print(c.execute('PRAGMA journal_mode').fetchone()[0])\n\
         n = 0\n\
         for id_, task, src, js in c.execute('SELECT id, task, source, meta_json FROM episodes JOIN episode_meta USING (seq)'):\n\
         \x20   m = json.loads(js)\n\
         \x20   assert (m['id'], m['task'], m['source']) == (id_, task, src), (id_, m)\n\
         \x20   n += 1\n\
         print(n)\n\
         print(c.execute(\"SELECT episode_count FROM subsets WHERE name = 'base'\").fetchone()[0] ==\n\
         \x20     c.execute(\"SELECT count(*) FROM subset_members WHERE subset = 'base'\").fetchone()[0])\n",
        &[&home.join("catalog.sqlite")],
    );
    assert_eq!(
        out,
        format!(
            "{}\nwal\n40\nTrue\n",
            fowm_catalog::migration::CURRENT_VERSION
        )
    );

    // jsonschema validates our metadata against our generated schema, and rejects a broken one.
    let schema = ok(Command::new(env!("CARGO_BIN_EXE_fowm")).args(["episode", "schema"]));
    let schema_file = meta.join("schema.json.txt");
    std::fs::write(&schema_file, schema).unwrap();
    let out = py(
        "import json, sys, glob, os, jsonschema\n\
         schema = json.load(open(sys.argv[1]))\n\
         jsonschema.Draft202012Validator.check_schema(schema)\n\
         v = jsonschema.Draft202012Validator(schema)\n\
         files = sorted(glob.glob(os.path.join(sys.argv[2], '*.json')))\n\
         for f in files:\n\
         \x20   v.validate(json.load(open(f)))\n\
         bad = json.load(open(files[0])); bad['source'] = 'human'\n\
         print(len(files), v.is_valid(bad))\n",
        &[&schema_file, &meta],
    );
    assert_eq!(out, "40 False\n");
}

/// The README's catalog commands against a lab catalog on PostgreSQL (`--catalog postgres://…`),
/// with the password from the environment only.
#[test]
fn a_lab_catalog_on_postgres_takes_the_same_commands() {
    use fowm_testkit::postgres::{server, PASSWORD_GROUP, SUPERUSER};
    let s = server();
    let db = s.create_database();
    let url = s.url(SUPERUSER, &db);
    let dir = tempfile::tempdir().unwrap();
    let home = dir.path().join("home");
    let meta = dir.path().join("meta");
    let lab = |args: &[&str]| {
        let mut c = fowm(&home);
        c.arg("--catalog").arg(&url).args(args);
        c
    };
    assert!(ok(&mut lab(&["catalog", "init"])).contains("schema version"));
    ok(fowm(&home)
        .args(["catalog", "demo-data", "--episodes", "40", "--out"])
        .arg(&meta));
    let mut add = lab(&["catalog", "add", "--meta"]);
    for e in std::fs::read_dir(&meta).unwrap() {
        add.arg(e.unwrap().path());
    }
    assert!(ok(&mut add).contains("added 40 new"));
    let listed = json_of(&mut lab(&["catalog", "ls"]));
    assert_eq!(listed.as_array().map(Vec::len), Some(40), "{listed}");
    let counted = json_of(&mut lab(&[
        "catalog",
        "sql",
        "SELECT count(*) AS n FROM episodes",
    ]));
    assert_eq!(counted[0]["n"], 40, "{counted}");
    let refused = run(&mut lab(&["catalog", "sql", "DELETE FROM episodes"]));
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("read-only"));

    // A password in the URL is refused and never repeated.
    let out = run(fowm(&home).args([
        "--catalog",
        "postgres://ann:hunter2@db.lab/fowm",
        "catalog",
        "ls",
    ]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("PGPASSWORD") && !err.contains("hunter2"),
        "{err}"
    );

    // A role that logs in with a password gets it from PGPASSWORD.
    let user = format!("bob_{db}");
    s.psql(
        &db,
        &format!(
            "CREATE ROLE {user} LOGIN PASSWORD 'pa55-w0rd' IN ROLE {PASSWORD_GROUP}; \
             GRANT USAGE ON SCHEMA fowm TO {user}; \
             GRANT SELECT ON ALL TABLES IN SCHEMA fowm TO {user};"
        ),
    )
    .unwrap();
    let bob = s.url(&user, &db);
    let nowhere = dir.path().join("no-pgpass");
    let out = run(fowm(&home).env("PGPASSWORD", "pa55-w0rd").args([
        "--json",
        "--catalog",
        &bob,
        "catalog",
        "ls",
    ]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run(fowm(&home)
        .env_remove("PGPASSWORD")
        .env("PGPASSFILE", &nowhere)
        .args(["--catalog", &bob, "catalog", "ls"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&user) && !err.contains("pa55"), "{err}");
    // A service file entry supplies the server, database, user and password instead.
    let service_file = dir.path().join("pg_service.conf");
    std::fs::write(
        &service_file,
        format!(
            "[other]\nhost=/nowhere\n\n[lab]\nhost={}\nport={}\ndbname={db}\nuser={user}\n\
             password=pa55-w0rd\nsslmode=disable\n",
            s.dir.display(),
            fowm_testkit::postgres::PORT
        ),
    )
    .unwrap();
    let listed = json_of(
        fowm(&home)
            .env_remove("PGPASSWORD")
            .env("PGPASSFILE", &nowhere)
            .env("PGSERVICEFILE", &service_file)
            .args(["--catalog", "postgres:///?service=lab", "catalog", "ls"]),
    );
    assert_eq!(listed.as_array().map(Vec::len), Some(40));
    // The reader cannot write.
    let out = run(fowm(&home)
        .env("PGPASSWORD", "pa55-w0rd")
        .args(["--catalog", &bob, "catalog", "tag", "--add", "x"])
        .arg(listed[0]["id"].as_str().unwrap()));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("permission denied"), "{err}");
}

/// `catalog bench --catalog postgres://…` measures both backends in one run and says so.
#[test]
fn the_catalog_benchmark_puts_sqlite_and_postgres_side_by_side() {
    let s = fowm_testkit::postgres::server();
    let url = s.url(fowm_testkit::postgres::SUPERUSER, &s.create_database());
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "--catalog",
        url.as_str(),
        "catalog",
        "bench",
        "--episodes",
        "2000",
        "--repeats",
        "3",
        "--push-episodes",
        "100",
        "--keep",
    ];
    let out = ok(fowm(dir.path()).args(args).arg(dir.path().join("b1")));
    for want in [
        "SQLite",
        "PostgreSQL",
        "ingest of 2000 episodes",
        "tag p50",
        "push: rows of 100",
    ] {
        assert!(out.contains(want), "{want} missing:\n{out}");
    }
    // The database is full now: a second run refuses rather than mixing its figures.
    let again = run(fowm(dir.path()).args(args).arg(dir.path().join("b2")));
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("is not empty"));
    let s2 = fowm_testkit::postgres::server();
    let url = s2.url(fowm_testkit::postgres::SUPERUSER, &s2.create_database());
    let j = json_of(fowm(dir.path()).args([
        "--catalog",
        &url,
        "catalog",
        "bench",
        "--episodes",
        "500",
        "--repeats",
        "2",
        "--push-episodes",
        "20",
    ]));
    assert_eq!(j["postgres"]["catalog"]["episodes"], 500);
    assert_eq!(j["postgres"]["push"]["episodes"], 20);
    assert_eq!(
        j["sqlite"]["catalog"]["queries"].as_array().unwrap().len(),
        5
    );
}
