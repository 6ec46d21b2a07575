//! The recorder on the sim rig: episodes of several policies and tasks land in the catalog as
//! complete, hashed files that the Python `mcap` reader (an independent implementation) reads
//! channel by channel; faults end episodes as aborted with valid files.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use fowm_catalog::{Home, Query};
use fowm_record::policy;
use fowm_record::recorder::{EpisodeOptions, EpisodeOutcome, Recorder};
use fowm_record::rig::{Rig, SimRig, SimRigConfig};
use fowm_schemas::{EpisodeStatus, Source};
use fowm_sim::task::TaskSpec;
use fowm_testkit::python::check_episodes;

fn rig(task: &str) -> SimRig {
    SimRig::start(SimRigConfig {
        image_size: 84,
        time_scale: 20.0,
        ..SimRigConfig::new(TaskSpec::parse(task, "base").unwrap())
    })
    .unwrap()
}

fn opts(source: Source, seed: u64, max_steps: u64) -> EpisodeOptions {
    EpisodeOptions {
        operator: Some("test".into()),
        ..EpisodeOptions::seeded(source, seed, max_steps)
    }
}

fn record(
    rec: &mut Recorder,
    rig: &mut dyn Rig,
    desc: &str,
    source: Source,
    seed: u64,
    steps: u64,
) -> EpisodeOutcome {
    let mut p = policy::parse(desc, rig.spec()).unwrap();
    rec.record(
        rig,
        p.as_mut(),
        &opts(source, seed, steps),
        &AtomicBool::new(false),
    )
    .unwrap()
}

#[test]
fn twenty_episodes_land_complete_and_readable() {
    let dir = tempfile::tempdir().unwrap();
    let home = Home::new(dir.path());
    let (mut rec, recovered) = Recorder::open(&home).unwrap();
    assert!(recovered.is_empty());
    let mut outcomes = Vec::new();
    let mut pick = rig("pick");
    for i in 0..10 {
        outcomes.push(record(&mut rec, &mut pick, "scripted", Source::Bc, i, 12));
    }
    for i in 0..6 {
        outcomes.push(record(
            &mut rec,
            &mut pick,
            "explore",
            Source::Scripted,
            100 + i,
            8,
        ));
    }
    drop(pick);
    let mut kitchen = rig("kitchen");
    for i in 0..2 {
        outcomes.push(record(&mut rec, &mut kitchen, "scripted", Source::Bc, i, 6));
    }
    drop(kitchen);
    let mut reach = rig("reach");
    for i in 0..2 {
        outcomes.push(record(
            &mut rec,
            &mut reach,
            "explore",
            Source::Scripted,
            i,
            6,
        ));
    }
    drop(reach);

    let cat = rec.catalog();
    assert_eq!(cat.count(&Query::all()).unwrap(), 20);
    assert_eq!(
        cat.count(&Query::parse("status=complete").unwrap())
            .unwrap(),
        20
    );
    assert_eq!(
        cat.count(&Query::parse("task=pick source=bc").unwrap())
            .unwrap(),
        10
    );
    let files: Vec<PathBuf> = outcomes
        .iter()
        .map(|o| cat.resolve_path(&o.meta.file))
        .collect();
    for (o, f) in outcomes.iter().zip(&files) {
        let m = &o.meta;
        assert_eq!(m.status, EpisodeStatus::Complete);
        assert!(
            m.success.is_some() && m.label.is_some(),
            "labelled by the detector"
        );
        let hash = fowm_catalog::hash::file_hash(f).unwrap();
        assert_eq!(
            m.content_hash.as_deref(),
            Some(hash.as_str()),
            "hash of the finished file"
        );
        assert!(o.save_s < 1.0, "finishing took {} s", o.save_s);
    }
    for (o, found) in outcomes.iter().zip(check_episodes(
        "seekable",
        &files.iter().map(PathBuf::as_path).collect::<Vec<_>>(),
    )) {
        let m = &o.meta;
        assert_eq!(found["problems"], serde_json::json!([]), "{found}");
        let t = &found["topics"];
        let steps = m.length;
        for cam in m.cameras.iter().map(|c| c.name.as_str()) {
            assert_eq!(
                t[format!("/{cam}/image")],
                steps + 1,
                "one frame per observation"
            );
            assert_eq!(t[format!("/{cam}/calibration")], 1);
            assert_eq!(
                found["schemas"][format!("/{cam}/image")],
                serde_json::json!(["foxglove.CompressedImage", "protobuf", "protobuf"])
            );
        }
        assert_eq!(t["/robot/action"], steps);
        assert_eq!(t["/detection"], steps + 1);
        assert_eq!(t["/observation/proprio"], steps + 1);
        assert_eq!(t["/events"], 2);
        assert!(
            t["/robot/state"].as_u64().unwrap() > 0,
            "robot state recorded"
        );
        let metas = found["metadata"].as_array().unwrap();
        assert_eq!(metas.first().unwrap()["meta"]["status"], "recording");
        assert_eq!(metas.last().unwrap()["meta"]["status"], "complete");
        assert_eq!(
            found["attachments"],
            serde_json::json!(["task-config.json"])
        );
    }
    // Kitchen records both cameras.
    assert_eq!(outcomes[16].meta.cameras.len(), 2);
}

#[test]
fn faults_abort_the_episode_and_keep_a_valid_file() {
    let dir = tempfile::tempdir().unwrap();
    let home = Home::new(dir.path());
    let (mut rec, _) = Recorder::open(&home).unwrap();
    let mut pick = rig("pick");
    let stop = AtomicBool::new(false);
    let mut p = policy::parse("explore", pick.spec()).unwrap();

    // A collision on the next motion: the arm stops and the episode ends as aborted.
    pick.controller()
        .faults()
        .error_on_motion
        .store(31, Ordering::SeqCst);
    let robot = rec
        .record(&mut pick, p.as_mut(), &opts(Source::Scripted, 1, 10), &stop)
        .unwrap();
    let why = robot.aborted.clone().unwrap();
    assert!(why.contains("31"), "{why}");
    assert_eq!(robot.meta.status, EpisodeStatus::Aborted);
    assert_eq!(
        pick.controller().with_arm(|a| a.state()),
        4,
        "the arm is stopped"
    );
    pick.controller().faults().clear();

    // The cameras stop delivering mid-episode (as an unplugged camera does).
    let faults = pick.controller().faults_handle();
    let killer = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(150));
        faults.cameras_dead.store(true, Ordering::SeqCst);
    });
    let cams = rec
        .record(
            &mut pick,
            p.as_mut(),
            &opts(Source::Scripted, 2, 1000),
            &stop,
        )
        .unwrap();
    killer.join().unwrap();
    let why = cams.aborted.clone().unwrap();
    assert!(why.contains("camera") && !why.starts_with("reset"), "{why}");
    assert!(
        cams.meta.length > 0,
        "it failed mid-episode, after some steps"
    );
    pick.controller().faults().clear();

    // Ctrl-C: a clean finish of what was recorded.
    let interrupted = rec
        .record(
            &mut pick,
            p.as_mut(),
            &opts(Source::Scripted, 3, 10),
            &AtomicBool::new(true),
        )
        .unwrap();
    assert_eq!(
        interrupted.aborted.as_deref(),
        Some("interrupted by the operator")
    );

    let cat = rec.catalog();
    let files: Vec<PathBuf> = [&robot, &cams, &interrupted]
        .iter()
        .map(|o| cat.resolve_path(&o.meta.file))
        .collect();
    for found in check_episodes(
        "seekable",
        &files.iter().map(PathBuf::as_path).collect::<Vec<_>>(),
    ) {
        assert_eq!(found["problems"], serde_json::json!([]));
        let last = found["metadata"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .clone();
        assert_eq!(last["meta"]["status"], "aborted", "{found}");
        assert!(last["meta"]["extra"]["abort_reason"].is_string());
    }
    assert_eq!(
        cat.count(&Query::parse("status=aborted").unwrap()).unwrap(),
        3
    );
}

#[test]
fn teleop_keys_drive_the_arm_and_the_operator_labels() {
    use fowm_record::policy::teleop::{Key, ScriptedKeys, Teleop};
    use fowm_schemas::LabelProvenance;
    let dir = tempfile::tempdir().unwrap();
    let home = Home::new(dir.path());
    let (mut rec, _) = Recorder::open(&home).unwrap();
    let mut pick = rig("pick");
    let stop = AtomicBool::new(false);
    let o = |seed| EpisodeOptions {
        source: Source::Teleop,
        ..opts(Source::Teleop, seed, 100)
    };
    // Three steps up, then "success": the mark overrides the detector (which saw nothing).
    let keys = ScriptedKeys::new(vec![
        vec![Key::Char('w')],
        vec![Key::Char('w')],
        vec![Key::Char('w')],
        vec![Key::Char('y')],
    ]);
    let mut t = Teleop::new(pick.spec(), Box::new(keys));
    let marked = rec.record(&mut pick, &mut t, &o(1), &stop).unwrap();
    assert_eq!(marked.meta.length, 3);
    assert_eq!(marked.meta.success, Some(true));
    assert_eq!(
        marked.meta.label,
        Some(LabelProvenance::Human {
            operator: Some("test".into()),
            at: None,
        })
    );
    let z: Vec<f32> = pick.controller().with_arm(|a| a.pose()).to_vec();
    assert!(z[2] > 250.0 + 50.0, "three steps of 20 mm up: z = {}", z[2]);
    // Discard: kept, aborted, tagged; quit: flagged for the caller.
    let mut t = Teleop::new(
        pick.spec(),
        Box::new(ScriptedKeys::new(vec![vec![Key::Char('x')]])),
    );
    let discarded = rec.record(&mut pick, &mut t, &o(2), &stop).unwrap();
    assert_eq!(discarded.meta.status, EpisodeStatus::Aborted);
    let tags = rec.catalog().get(&discarded.id).unwrap().tags;
    assert_eq!(tags, vec!["discarded".to_string()]);
    let mut t = Teleop::new(
        pick.spec(),
        Box::new(ScriptedKeys::new(vec![vec![Key::Esc]])),
    );
    let quit = rec.record(&mut pick, &mut t, &o(3), &stop).unwrap();
    assert!(quit.quit);
}

#[test]
fn a_teleop_session_waits_for_enter_between_episodes_and_ends_when_the_operator_quits() {
    use fowm_record::policy::teleop::{Key, ScriptedKeys, Teleop};
    use fowm_record::session::{record_session, Session, SessionEvent};
    let dir = tempfile::tempdir().unwrap();
    let (mut rec, _) = Recorder::open(&Home::new(dir.path())).unwrap();
    let mut pick = rig("pick");
    let session = Session {
        source: Source::Teleop,
        operator: Some("test".into()),
        episodes: 5,
        seed: 7,
        eval: false,
        max_steps: 100,
        end_on_success: true,
    };
    // Enter, one step up, "success"; Enter, then Esc mid-episode: the session ends there.
    let keys = ScriptedKeys::new(vec![
        vec![Key::Enter],
        vec![Key::Char('w')],
        vec![Key::Char('y')],
        vec![Key::Enter],
        vec![Key::Esc],
    ]);
    // Records the session with `keys` at the terminal; returns the episodes and the events.
    let mut run = |keys: ScriptedKeys| {
        let mut teleop = Teleop::new(pick.spec(), Box::new(keys));
        let mut events = Vec::new();
        let out = record_session(
            &mut rec,
            &mut pick,
            &mut teleop,
            &session,
            &AtomicBool::new(false),
            &mut |e| {
                events.push(match e {
                    SessionEvent::Starting { index, .. } => format!("start {index}"),
                    SessionEvent::Finished { index, outcome, .. } => {
                        format!("done {index} quit={}", outcome.quit)
                    }
                })
            },
        )
        .unwrap();
        (out, events)
    };
    let (out, events) = run(keys);
    assert_eq!(
        events,
        [
            "start 0",
            "done 0 quit=false",
            "start 1",
            "done 1 quit=true"
        ]
    );
    assert_eq!(out.len(), 2);
    assert_eq!(out[0].meta.success, Some(true));
    assert_eq!(
        out.iter().map(|o| o.meta.seed).collect::<Vec<_>>(),
        [Some(7), Some(8)],
        "episode i of the session starts from seed + i"
    );

    // q while waiting for Enter: nothing is recorded.
    let (out, events) = run(ScriptedKeys::new(vec![vec![Key::Char('q')]]));
    assert!(out.is_empty());
    assert_eq!(events, ["start 0"]);
}

#[test]
fn evaluation_starts_beyond_the_fixed_eighteen_are_the_tasks_further_seeded_ones() {
    let mut reach = rig("reach");
    let spec = reach.spec();
    for i in [2usize, 7, 20, 35] {
        reach.reset(fowm_record::rig::Start::Eval(i)).unwrap();
        let pose: Vec<f32> = reach.controller().with_arm(|a| a.pose()).to_vec();
        let want = spec.eval_start(i).ee;
        assert!(
            (0..3).all(|k| (pose[k] - want[k]).abs() < 1.0),
            "start {i}: the arm is at {pose:?}, the start puts it at {want:?}"
        );
    }
    assert_ne!(
        spec.eval_start(20),
        spec.eval_start(20 - 18),
        "no start repeats"
    );
}

#[test]
fn a_derived_id_names_the_same_episode_in_every_home_and_only_once_in_each() {
    use fowm_schemas::EpisodeId;
    let id = EpisodeId::derived("repro-reach-bc-a/3");
    let in_fresh_home = || {
        let dir = tempfile::tempdir().unwrap();
        let home = Home::new(dir.path());
        let (mut rec, _) = Recorder::open(&home).unwrap();
        let mut r = rig("reach");
        let mut p = policy::parse("scripted", r.spec()).unwrap();
        let o = EpisodeOptions {
            id: Some(id.clone()),
            ..opts(Source::Scripted, 3, 20)
        };
        let stop = AtomicBool::new(false);
        let out = rec.record(&mut r, p.as_mut(), &o, &stop).unwrap();
        assert_eq!(out.id, id.to_string());
        // The catalog holds it already: a second episode under its id is refused, and nothing
        // is added.
        let again = rec.record(&mut r, p.as_mut(), &o, &stop).unwrap_err();
        assert!(again.to_string().contains(id.as_str()), "{again}");
        let cat = rec.catalog_mut();
        assert_eq!(cat.count(&Query::all()).unwrap(), 1);
        let m = cat.get(id.as_str()).unwrap().meta;
        (dir, m.length, m.return_, m.success)
    };
    // The sim is deterministic: the same start seed gives the same episode, which is what lets a
    // reproduction ledger restore a run onto data recorded again elsewhere.
    let (_a, la, ra, sa) = in_fresh_home();
    let (_b, lb, rb, sb) = in_fresh_home();
    assert_eq!((la, ra, sa), (lb, rb, sb));
}

/// Drives a pick episode from `seed` by hand and returns each step's end-effector, gripper
/// opening, reward and overrun flag; `think` is how long the policy takes per step.
fn pick_trace(
    rig: &mut SimRig,
    seed: u64,
    think: impl Fn(usize) -> u64,
) -> Vec<([f32; 3], f32, f32, bool)> {
    use fowm_record::rig::Start;
    let mut p = policy::parse("scripted", rig.spec()).unwrap();
    p.reset(seed);
    let mut t = rig.reset(Start::Seed(seed)).unwrap();
    let mut out = Vec::new();
    for i in 0..rig.spec().episode_steps() as usize {
        let a = p.act(&t.observation).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(think(i)));
        t = rig.step(&a).unwrap();
        let pr = &t.observation.proprio;
        out.push((
            pr.ee_mm(),
            pr.gripper_opening.get(),
            t.detection.reward,
            t.overrun,
        ));
        if t.detection.success {
            break;
        }
    }
    out
}

#[test]
fn in_lockstep_an_episode_does_not_depend_on_how_long_its_steps_take() {
    let lockstep = |lockstep: bool, time_scale: f64| {
        SimRig::start(SimRigConfig {
            image_size: 64,
            time_scale,
            lockstep,
            ..SimRigConfig::new(TaskSpec::parse("pick", "base").unwrap())
        })
        .unwrap()
    };
    let mut a = lockstep(true, 1.0);
    let mut b = lockstep(true, 1.0);
    for seed in [10001, 10007] {
        let fast = pick_trace(&mut a, seed, |_| 0);
        // A policy that thinks up to a whole control period (200 ms) on some steps.
        let slow = pick_trace(&mut b, seed, |i| [0, 30, 210, 5][i % 4]);
        assert_eq!(fast, slow, "seed {seed}");
        assert!(fast.iter().all(|s| !s.3), "no step overruns in lockstep");
        assert_eq!(
            fast.last().map(|s| s.2),
            Some(1.0),
            "the expert lifts: {fast:?}"
        );
    }
    // On a wall clock sped up 50 times a step's 20 ms of polling is a whole second of the sim:
    // every step overruns, which is what lockstep is for.
    let mut wall = lockstep(false, 50.0);
    let fast50 = pick_trace(&mut wall, 10001, |_| 0);
    assert!(
        fast50.iter().filter(|s| s.3).count() * 2 > fast50.len(),
        "{fast50:?}"
    );
}

/// Says at every step whether some process holds an acting claim on `lock`, then acts as the
/// policy it wraps.
struct ClaimProbe {
    inner: Box<dyn policy::Policy>,
    probe: fowm_record::acting::TrainingYield,
    seen: std::sync::Arc<std::sync::Mutex<Vec<bool>>>,
}

impl policy::Policy for ClaimProbe {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed)
    }
    fn act(
        &mut self,
        obs: &fowm_record::observation::Observation,
    ) -> Result<Vec<f32>, policy::PolicyError> {
        self.seen
            .lock()
            .unwrap()
            .push(self.probe.acting_elsewhere());
        self.inner.act(obs)
    }
}

#[test]
fn a_paced_episode_claims_the_machine_from_pretraining_and_a_lockstep_one_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let locks = tempfile::tempdir().unwrap();
    let lock = locks.path().join("acting.lock");
    let home = Home::new(dir.path());
    let (mut rec, _) = Recorder::open(&home).unwrap();
    rec.set_acting_lock(Some(lock.clone()));
    for lockstep in [false, true] {
        let mut rig = SimRig::start(SimRigConfig {
            image_size: 64,
            time_scale: 20.0,
            lockstep,
            ..SimRigConfig::new(TaskSpec::parse("reach", "base").unwrap())
        })
        .unwrap();
        assert_eq!(rig.paced(), !lockstep);
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut p = ClaimProbe {
            inner: policy::parse("explore", rig.spec()).unwrap(),
            probe: fowm_record::acting::TrainingYield::new(Some(&lock)),
            seen: seen.clone(),
        };
        rec.record(
            &mut rig,
            &mut p,
            &opts(Source::Bc, 3, 6),
            &AtomicBool::new(false),
        )
        .unwrap();
        let seen = seen.lock().unwrap().clone();
        assert_eq!(seen.len(), 6);
        assert!(
            seen.iter().all(|&held| held != lockstep),
            "lockstep {lockstep}: claim held at each step {seen:?}"
        );
        let after = fowm_record::acting::TrainingYield::new(Some(&lock));
        assert!(!after.acting_elsewhere(), "released when the episode ends");
    }
}
