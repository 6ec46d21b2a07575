//! The success detectors judge from observations only; these tests hold them against the sim's
//! ground truth on random states and on the cases each task's variants were made for.

use fowm_camera::StreamKind;
use fowm_record::detect::bench::{all_specs, score};
use fowm_record::detect::{for_task, DetectError};
use fowm_record::observation::Observation;
use fowm_sim::camera::SimCameras;
use fowm_sim::scene::Scene;
use fowm_sim::task::TaskSpec;

const OPEN: f32 = 850.0;
const CLOSED: f32 = 0.0;

fn spec(t: &str, v: &str) -> TaskSpec {
    TaskSpec::parse(t, v).unwrap()
}

fn judge(spec: TaskSpec, scene: &Scene, command: f32) -> (f32, f32) {
    let cams = SimCameras::new(spec.cameras(), 224, true, Box::new(|| None));
    let d = for_task(spec)
        .detect(&Observation::of_scene(scene, &cams, command))
        .unwrap();
    assert_eq!(d.success, d.reward >= 1.0);
    assert!((0.0..=1.0).contains(&d.confidence));
    (d.reward, spec.reward(scene))
}

#[test]
fn agree_with_ground_truth_on_random_states() {
    // A small sample here; `fowm sim bench` runs 500 per task and variant.
    for spec in all_specs() {
        let s = score(spec, 40, 11, 224);
        assert!(
            s.level_right >= 38,
            "{} {}: {} of 40 levels right ({:?})",
            spec.kind,
            spec.variant.as_str(),
            s.level_right,
            s.success
        );
    }
}

#[test]
fn reach_judges_the_bottle_by_its_bottom_not_the_gripper() {
    let t = spec("reach", "shape");
    let mut s = t.start(4);
    let c = s.target.unwrap().centre;
    // The gripper right over the target: the bottle's body hangs 35 mm aside, off the target.
    s.update([c[0], c[1], 250.0], CLOSED);
    assert_eq!(judge(t, &s, CLOSED), (0.0, 0.0));
    // Its body over the target.
    let g = s.objects[0].grip_offset;
    s.update([c[0] + g[0], c[1] + g[1], 250.0], CLOSED);
    assert_eq!(judge(t, &s, CLOSED), (1.0, 1.0));
}

#[test]
fn pick_does_not_count_a_lifted_distractor() {
    let t = spec("pick", "distractor");
    let mut s = t.start(2);
    let g = s.objects[1].grip_point();
    s.update([g[0], g[1], g[2] + 60.0], OPEN);
    s.update(g, OPEN);
    s.update(g, CLOSED);
    s.update([g[0], g[1], g[2] + 100.0], CLOSED);
    assert_eq!(s.held, Some(1));
    assert_eq!(
        judge(t, &s, CLOSED),
        (0.0, 0.0),
        "the yellow cube is not the prism"
    );
    // The prism itself, grasped low and lifted 40 then 80 mm.
    let mut s = t.start(2);
    let g = s.objects[0].grip_point();
    let low = [g[0], g[1], s.objects[0].position[2] + 10.0];
    s.update([low[0], low[1], low[2] + 60.0], OPEN);
    s.update(low, OPEN);
    s.update(low, CLOSED);
    s.update([low[0], low[1], low[2] + 40.0], CLOSED);
    assert_eq!(judge(t, &s, CLOSED), (0.5, 0.5));
    s.update([low[0], low[1], low[2] + 80.0], CLOSED);
    assert_eq!(judge(t, &s, CLOSED), (1.0, 1.0));
}

#[test]
fn kitchen_does_not_count_the_teapot_in_the_sink() {
    let t = spec("kitchen", "distractor");
    let mut s = t.start(5);
    let sink = s.sink.unwrap();
    for (i, want) in [(1usize, 0.0f32), (0, 1.0)] {
        let h = s.objects[i].grip_point();
        s.update([h[0], h[1], h[2] + 60.0], OPEN);
        s.update(h, OPEN);
        s.update(h, CLOSED);
        assert_eq!(s.held, Some(i));
        let off = s.objects[i].grip_offset;
        let over = [sink.centre[0] + off[0], sink.centre[1] + off[1], 220.0];
        s.update(over, CLOSED);
        let grasped = if i == 0 { 0.5 } else { 0.0 };
        assert_eq!(judge(t, &s, CLOSED), (grasped, grasped));
        s.update(over, OPEN);
        s.update([over[0], over[1], 300.0], OPEN);
        assert_eq!(judge(t, &s, OPEN), (want, want), "object {i} in the sink");
    }
}

#[test]
fn missing_streams_are_named() {
    let t = spec("kitchen", "base");
    let s = t.start(1);
    let cams = SimCameras::new(&["front"], 84, true, Box::new(|| None));
    let err = for_task(t)
        .detect(&Observation::of_scene(&s, &cams, OPEN))
        .unwrap_err();
    assert_eq!(
        err,
        DetectError::MissingStream {
            detector: "kitchen-pot-in-sink",
            camera: "top",
            stream: "color"
        }
    );
    let t = spec("pick", "base");
    let no_depth = SimCameras::new(&["front"], 84, false, Box::new(|| None));
    let obs = Observation::of_scene(&t.start(1), &no_depth, OPEN);
    assert!(obs.views[0].depth.is_none());
    assert!(obs.views[0].color.kind == StreamKind::Color);
    assert!(matches!(
        for_task(t).detect(&obs),
        Err(DetectError::MissingStream {
            stream: "depth",
            ..
        })
    ));
}

/// Each detector's environment state against the sim's ground truth on random states: objects
/// found where they are (the first object is the task's), flags saying whether they were seen.
#[test]
fn environment_states_put_the_objects_where_they_are() {
    use fowm_record::detect::bench::random_state;
    use rand::SeedableRng;
    for spec in all_specs() {
        let det = for_task(spec);
        let cams = SimCameras::new(spec.cameras(), 224, true, Box::new(|| None));
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(5);
        let (mut seen, mut worst) = (0, 0.0f32);
        let n = 30;
        for i in 0..n {
            let (scene, command) = random_state(spec, &mut rng, 100 + i);
            let obs = Observation::of_scene(&scene, &cams, command);
            let e = det.environment(&obs).unwrap();
            assert_eq!(e.names.len(), e.values.len());
            assert_eq!((e.detector, e.version), (det.name(), det.version()));
            let o = &scene.objects[0];
            let (xy, flag) = (
                [e.values[0], e.values[1]],
                e.values[e.names.iter().position(|n| n.ends_with("_seen")).unwrap()],
            );
            assert!(flag == 0.0 || flag == 1.0);
            if flag == 1.0 {
                seen += 1;
                let d = (xy[0] - o.position[0]).hypot(xy[1] - o.position[1]);
                worst = worst.max(d);
            } else {
                assert_eq!(xy, [0.0, 0.0], "an object not seen has no coordinates");
            }
            if spec.kind == fowm_sim::task::TaskKind::Reach {
                let t = scene.target.unwrap().centre;
                assert_eq!(e.values[5], 1.0, "the target is seen");
                let d = (e.values[3] - t[0]).hypot(e.values[4] - t[1]);
                assert!(d < 5.0, "{spec:?}: target off by {d} mm");
            }
            if spec.kind == fowm_sim::task::TaskKind::Kitchen {
                assert_eq!([e.values[4], e.values[5]], scene.sink.unwrap().centre);
            }
        }
        eprintln!(
            "{:?} {}: seen {seen}/{n}, worst {worst:.1} mm",
            spec.kind,
            spec.variant.as_str()
        );
        assert!(
            seen >= n * 8 / 10,
            "{spec:?}: the object seen in {seen} of {n} states"
        );
        assert!(worst < 40.0, "{spec:?}: the object found {worst} mm off");
    }
}
