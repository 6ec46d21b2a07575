//! How well the detectors agree with the sim's ground truth, on random states of every task and
//! variant: precision and recall of success (and of "grasped or better" where a task has that
//! level). Not a test: `fowm sim bench` prints it.
//!
//! States are drawn the way episodes visit them, with the interesting cases made common: reach
//! holds the object near the target half the time; pick and kitchen mix a free gripper, grasps of
//! the task object (at random heights on it) carried and lifted to random places, grasps of
//! distractors, and objects let go (onto the table, onto each other, into the sink).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;

use crate::detect::for_task;
use crate::observation::Observation;
use fowm_sim::camera::SimCameras;
use fowm_sim::scene::Scene;
use fowm_sim::task::{TaskKind, TaskSpec, AREA_X, AREA_Y};

/// Gripper pulses: fully open and closed.
const OPEN: f32 = 850.0;
const CLOSED: f32 = 0.0;

/// Agreement on one binary question.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Agreement {
    /// Both say yes.
    pub true_pos: usize,
    /// Detector yes, truth no.
    pub false_pos: usize,
    /// Detector no, truth yes.
    pub false_neg: usize,
    /// Both say no.
    pub true_neg: usize,
}

impl Agreement {
    fn add(&mut self, detected: bool, truth: bool) {
        match (detected, truth) {
            (true, true) => self.true_pos += 1,
            (true, false) => self.false_pos += 1,
            (false, true) => self.false_neg += 1,
            (false, false) => self.true_neg += 1,
        }
    }

    /// TP / (TP + FP); 1 when the detector never says yes.
    pub fn precision(&self) -> f64 {
        let d = self.true_pos + self.false_pos;
        if d == 0 {
            1.0
        } else {
            self.true_pos as f64 / d as f64
        }
    }

    /// TP / (TP + FN); 1 when the truth is never yes.
    pub fn recall(&self) -> f64 {
        let d = self.true_pos + self.false_neg;
        if d == 0 {
            1.0
        } else {
            self.true_pos as f64 / d as f64
        }
    }

    /// States the truth says yes to.
    pub fn positives(&self) -> usize {
        self.true_pos + self.false_neg
    }
}

/// The figures for one task and variant.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorScore {
    /// The task and variant.
    pub spec: TaskSpec,
    /// The detector's name and version.
    pub detector: String,
    /// States judged.
    pub states: usize,
    /// Success (the top reward level).
    pub success: Agreement,
    /// Reward ≥ 0.5 (pick and kitchen).
    pub grasped: Option<Agreement>,
    /// States whose exact reward level the detector got right.
    pub level_right: usize,
}

/// Judges `n` random states of `spec` (seeded by `seed`) at `size` pixels.
pub fn score(spec: TaskSpec, n: usize, seed: u64, size: usize) -> DetectorScore {
    let det = for_task(spec);
    let cams = SimCameras::new(spec.cameras(), size, true, Box::new(|| None));
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    let mut success = Agreement::default();
    let mut grasped = Agreement::default();
    let mut level_right = 0;
    for i in 0..n {
        let (scene, command) = random_state(spec, &mut rng, seed.wrapping_mul(7919) + i as u64);
        let truth = spec.reward(&scene);
        let obs = Observation::of_scene(&scene, &cams, command);
        let d = det.detect(&obs).expect("the sim gives every stream");
        success.add(d.success, truth >= 1.0);
        grasped.add(d.reward >= 0.5, truth >= 0.5);
        if (d.reward - truth).abs() < 1e-6 {
            level_right += 1;
        }
    }
    DetectorScore {
        spec,
        detector: format!("{} v{}", det.name(), det.version()),
        states: n,
        success,
        grasped: (spec.kind != TaskKind::Reach).then_some(grasped),
        level_right,
    }
}

/// Every task and variant.
pub fn all_specs() -> Vec<TaskSpec> {
    [
        ("reach", "base"),
        ("reach", "distractor"),
        ("reach", "shape"),
        ("pick", "base"),
        ("pick", "distractor"),
        ("pick", "colour"),
        ("kitchen", "base"),
        ("kitchen", "distractor"),
    ]
    .into_iter()
    .map(|(t, v)| TaskSpec::parse(t, v).expect("valid task"))
    .collect()
}

fn area_xy(rng: &mut ChaCha12Rng) -> [f32; 2] {
    [
        rng.random_range(AREA_X.0..AREA_X.1),
        rng.random_range(AREA_Y.0..AREA_Y.1),
    ]
}

/// One random state and the gripper command (pulses) that goes with it.
pub fn random_state(spec: TaskSpec, rng: &mut ChaCha12Rng, start_seed: u64) -> (Scene, f32) {
    let mut s = spec.start(start_seed);
    match spec.kind {
        TaskKind::Reach => {
            let g = s.objects[0].grip_offset;
            let xy = if rng.random_bool(0.5) {
                let c = s.target.expect("reach has a target").centre;
                [
                    c[0] + g[0] + rng.random_range(-70.0..70.0),
                    c[1] + g[1] + rng.random_range(-70.0..70.0),
                ]
            } else {
                area_xy(rng)
            };
            s.update([xy[0], xy[1], s.ee[2]], CLOSED);
            (s, CLOSED)
        }
        TaskKind::Pick | TaskKind::Kitchen => {
            let n = s.objects.len();
            match rng.random_range(0..10) {
                // A free gripper somewhere, open or closed.
                0 | 1 => {
                    let xy = area_xy(rng);
                    let z = rng.random_range(110.0..320.0);
                    let cmd = if rng.random_bool(0.5) { OPEN } else { CLOSED };
                    s.update([xy[0], xy[1], z], OPEN);
                    s.update([xy[0], xy[1], z], cmd);
                    (s, cmd)
                }
                // The task object grasped, carried and perhaps let go.
                2..=6 => {
                    grasp(&mut s, 0, rng);
                    carry(&mut s, spec, rng)
                }
                // Something else grasped (where there is something else).
                _ => {
                    let i = if n > 1 { rng.random_range(1..n) } else { 0 };
                    grasp(&mut s, i, rng);
                    carry(&mut s, spec, rng)
                }
            }
        }
    }
}

/// Opens above object `i`, goes down to a random height on it, closes.
fn grasp(s: &mut Scene, i: usize, rng: &mut ChaCha12Rng) {
    let o = &s.objects[i];
    let g = o.grip_point();
    let z = if matches!(
        o.shape,
        fowm_sim::scene::Shape::Pot | fowm_sim::scene::Shape::Teapot
    ) {
        g[2]
    } else {
        o.position[2] + rng.random_range(6.0..o.height - 1.0)
    };
    s.update([g[0], g[1], z + 80.0], OPEN);
    s.update([g[0], g[1], z], OPEN);
    s.update([g[0], g[1], z], CLOSED);
}

/// Moves what is held to a random place and height; sometimes lets it go there.
fn carry(s: &mut Scene, spec: TaskSpec, rng: &mut ChaCha12Rng) -> (Scene, f32) {
    let target = match (spec.kind, s.sink) {
        (TaskKind::Kitchen, Some(k)) if rng.random_bool(0.6) => {
            // Somewhere around the sink, held by the handle: offset the end-effector.
            let h = s.held.map_or([0.0; 3], |i| s.objects[i].grip_offset);
            [
                k.centre[0] + h[0] + rng.random_range(-110.0..110.0),
                k.centre[1] + h[1] + rng.random_range(-100.0..100.0),
            ]
        }
        _ => {
            let e = s.ee;
            [
                (e[0] + rng.random_range(-100.0..100.0)).clamp(AREA_X.0 - 60.0, AREA_X.1 + 60.0),
                (e[1] + rng.random_range(-100.0..100.0)).clamp(AREA_Y.0 - 60.0, AREA_Y.1 + 60.0),
            ]
        }
    };
    let z = s.ee[2] + rng.random_range(0.0..150.0);
    let z = if spec.kind == TaskKind::Kitchen {
        // Low over the sink too (the workspace floor is the table top).
        rng.random_range(100.0..300.0)
    } else {
        z
    };
    s.update([target[0], target[1], z], CLOSED);
    let release = if spec.kind == TaskKind::Kitchen {
        0.5
    } else {
        0.3
    };
    if rng.random_bool(release) {
        s.update([target[0], target[1], z], OPEN);
        // Move away a little so the open fingers are clear of it.
        s.update([target[0], target[1], z + 60.0], OPEN);
        return (s.clone(), OPEN);
    }
    (s.clone(), CLOSED)
}
