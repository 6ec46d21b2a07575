//! The paper's three real-world tasks on the simulated rig (its appendix "Real-World Tasks and
//! Datasets"), their variants, reward levels, seeded start states and fixed evaluation starts.
//!
//! - reach: hold the red hexagonal prism above the blue square (reward 1 above it, else 0);
//!   actions are the two planar dimensions. Variants: `distractor` (a second red prism on the
//!   table), `shape` (a bottle held by its neck, so its bottom is not under the end-effector).
//! - pick: grasp the red prism (0.5) and lift it above 50 mm (1); actions xyz + gripper.
//!   Variants: `distractor` (two objects of other shapes and colours), `colour` (a green
//!   octagonal prism instead).
//! - kitchen: grasp the pot (0.5) and put it in the sink (1); front and top cameras. Variant:
//!   `distractor` (a teapot of similar colour).

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;

use crate::scene::{Area, Object, Rgb, Scene, Shape, BLUE, GREEN, RED, TABLE_Z};

/// Lift above the table that counts as "lifted" in pick, mm.
pub const LIFT_MM: f32 = 50.0;
/// Where the workspace lets objects stand: x and y ranges, mm.
pub const AREA_X: (f32, f32) = (220.0, 480.0);
/// See [`AREA_X`].
pub const AREA_Y: (f32, f32) = (-130.0, 130.0);
/// Number of fixed evaluation starts per task (the paper evaluates 18 episodes).
pub const EVAL_STARTS: usize = 18;
/// The least distance, mm, between the end-effector and the task's object (or target) at a
/// fixed evaluation start: nearer, the task would be (nearly) solved at reset.
pub const EVAL_MIN_GAP_MM: f32 = 100.0;
/// The ChaCha stream of the evaluation starts beyond the fixed grid (seeded starts use stream 0).
const EXTRA_EVAL_STREAM: u64 = 0xE7A1;

/// The pot: a slate blue-grey.
const POT: Rgb = [95, 112, 140];
/// The teapot: a similar blue-grey with a touch of violet (the paper's "similar colour").
const TEAPOT: Rgb = [125, 105, 140];
const YELLOW: Rgb = [220, 190, 40];

/// A task name or variant that does not exist.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TaskError {
    /// Not reach, pick or kitchen.
    #[error("unknown task {0:?}; the sim has reach, pick and kitchen")]
    UnknownTask(String),
    /// Not a variant of that task.
    #[error("task {task} has no variant {variant:?}; it has {valid}")]
    UnknownVariant {
        /// The task.
        task: TaskKind,
        /// The variant asked for.
        variant: String,
        /// The variants it has.
        valid: &'static str,
    },
}

/// Which task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskKind {
    /// Reach.
    Reach,
    /// Pick.
    Pick,
    /// Kitchen.
    Kitchen,
}

impl TaskKind {
    /// Every task's name, as the command line and catalogs write it.
    pub const NAMES: [&'static str; 3] = [
        TaskKind::Reach.as_str(),
        TaskKind::Pick.as_str(),
        TaskKind::Kitchen.as_str(),
    ];

    /// The name used in catalogs and on the command line.
    pub const fn as_str(self) -> &'static str {
        match self {
            TaskKind::Reach => "reach",
            TaskKind::Pick => "pick",
            TaskKind::Kitchen => "kitchen",
        }
    }
}

impl fmt::Display for TaskKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TaskKind {
    type Err = TaskError;
    fn from_str(s: &str) -> Result<Self, TaskError> {
        match s {
            "reach" => Ok(TaskKind::Reach),
            "pick" => Ok(TaskKind::Pick),
            "kitchen" => Ok(TaskKind::Kitchen),
            other => Err(TaskError::UnknownTask(other.to_string())),
        }
    }
}

/// A variant of a task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// The task as trained.
    Base,
    /// Extra objects that look alike or differ (per task).
    Distractor,
    /// Reach: a differently shaped held object.
    Shape,
    /// Pick: a differently coloured target.
    Colour,
}

impl Variant {
    /// Every variant's name; which belong to which task, [`TaskSpec::parse`] checks.
    pub const NAMES: [&'static str; 4] = [
        Variant::Base.as_str(),
        Variant::Distractor.as_str(),
        Variant::Shape.as_str(),
        Variant::Colour.as_str(),
    ];

    /// The name used in catalogs and on the command line.
    pub const fn as_str(self) -> &'static str {
        match self {
            Variant::Base => "base",
            Variant::Distractor => "distractor",
            Variant::Shape => "shape",
            Variant::Colour => "colour",
        }
    }
}

/// A task and variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskSpec {
    /// The task.
    pub kind: TaskKind,
    /// The variant.
    pub variant: Variant,
}

impl TaskSpec {
    /// Parses `task` and `variant` names, checking the variant belongs to the task.
    pub fn parse(task: &str, variant: &str) -> Result<Self, TaskError> {
        let kind: TaskKind = task.parse()?;
        let (allowed, valid): (&[Variant], &'static str) = match kind {
            TaskKind::Reach => (
                &[Variant::Base, Variant::Distractor, Variant::Shape],
                "base, distractor, shape",
            ),
            TaskKind::Pick => (
                &[Variant::Base, Variant::Distractor, Variant::Colour],
                "base, distractor, colour",
            ),
            TaskKind::Kitchen => (&[Variant::Base, Variant::Distractor], "base, distractor"),
        };
        let v = allowed
            .iter()
            .copied()
            .find(|v| v.as_str() == variant)
            .ok_or_else(|| TaskError::UnknownVariant {
                task: kind,
                variant: variant.to_string(),
                valid,
            })?;
        Ok(TaskSpec { kind, variant: v })
    }

    /// Action dimensions: 2 for reach (planar), 4 for pick and kitchen (xyz + gripper).
    pub fn action_dim(&self) -> usize {
        match self.kind {
            TaskKind::Reach => 2,
            TaskKind::Pick | TaskKind::Kitchen => 4,
        }
    }

    /// Control steps an episode may take before its time limit: room for the scripted expert
    /// about twice over.
    pub fn episode_steps(&self) -> u64 {
        match self.kind {
            TaskKind::Reach => 15,
            TaskKind::Pick => 40,
            TaskKind::Kitchen => 50,
        }
    }

    /// Camera names: a front (third-person) camera, plus a top view for kitchen.
    pub fn cameras(&self) -> &'static [&'static str] {
        match self.kind {
            TaskKind::Reach | TaskKind::Pick => &["front"],
            TaskKind::Kitchen => &["front", "top"],
        }
    }

    /// The levels [`TaskSpec::reward`] takes, lowest first: what a learned reward head is
    /// checked against (the detectors on a real rig give the same levels).
    pub fn reward_levels(&self) -> &'static [f32] {
        match self.kind {
            TaskKind::Reach => &[0.0, 1.0],
            TaskKind::Pick | TaskKind::Kitchen => &[0.0, 0.5, 1.0],
        }
    }

    /// The reward level of a scene: 0, 0.5 or 1 (reach: 0 or 1).
    pub fn reward(&self, s: &Scene) -> f32 {
        let held = s.held == Some(0);
        match self.kind {
            TaskKind::Reach => {
                let o = &s.objects[0];
                let over = s
                    .target
                    .is_some_and(|t| t.covers(o.position[0], o.position[1]));
                if held && over {
                    1.0
                } else {
                    0.0
                }
            }
            TaskKind::Pick => match (held, s.lift(0) > LIFT_MM) {
                (true, true) => 1.0,
                (true, false) => 0.5,
                _ => 0.0,
            },
            TaskKind::Kitchen => {
                let o = &s.objects[0];
                let in_sink = s
                    .sink
                    .is_some_and(|k| k.covers(o.position[0], o.position[1]))
                    && s.lift(0) < -10.0;
                if in_sink {
                    1.0
                } else if held {
                    0.5
                } else {
                    0.0
                }
            }
        }
    }

    /// Whether the scene is a success (the top reward level).
    pub fn success(&self, s: &Scene) -> bool {
        self.reward(s) >= 1.0
    }

    /// A start state drawn from `seed` (the same seed gives the same scene).
    pub fn start(&self, seed: u64) -> Scene {
        self.random_start(ChaCha12Rng::seed_from_u64(seed ^ 0x5EED_F0A1))
    }

    fn random_start(&self, mut rng: ChaCha12Rng) -> Scene {
        let main = random_xy(&mut rng);
        let ee = loop {
            let p = random_xy(&mut rng);
            if dist(p, main) > 80.0 {
                break p;
            }
        };
        self.build(main, ee, &mut rng)
    }

    /// The fixed evaluation starts: the task's object (or target) on a 6 × 3 grid, the
    /// end-effector mirrored across the workspace centre (or, where that leaves it nearer the
    /// object than [`EVAL_MIN_GAP_MM`], at the far edge of the workspace), extra objects placed
    /// from a fixed seed.
    pub fn eval_starts(&self) -> Vec<Scene> {
        (0..EVAL_STARTS).map(|i| self.eval_start(i)).collect()
    }

    /// Evaluation start `i`: the fixed grid of [`TaskSpec::eval_starts`] for the first
    /// [`EVAL_STARTS`], then further starts drawn as seeded starts are, from a stream of their
    /// own (no recording seed gives the same scenes), so an evaluation of more than 18 episodes
    /// does not repeat a start.
    pub fn eval_start(&self, i: usize) -> Scene {
        if i >= EVAL_STARTS {
            let mut rng = ChaCha12Rng::seed_from_u64(i as u64);
            rng.set_stream(EXTRA_EVAL_STREAM);
            return self.random_start(rng);
        }
        let (col, row) = (i / 3, i % 3);
        let x = AREA_X.0 + 10.0 + col as f32 * (AREA_X.1 - AREA_X.0 - 20.0) / 5.0;
        let y = [-100.0f32, 0.0, 100.0][row];
        let main = [x, y];
        let mut ee = [AREA_X.0 + AREA_X.1 - x, -y];
        if dist(ee, main) < EVAL_MIN_GAP_MM {
            // Mirroring a point near the centre lands next to it: such a start would be solved
            // at reset (reach's held object over its target), so the arm starts across the
            // workspace instead.
            let far = if x < (AREA_X.0 + AREA_X.1) / 2.0 {
                AREA_X.1 - 10.0
            } else {
                AREA_X.0 + 10.0
            };
            ee = [far, -y];
        }
        let mut rng = ChaCha12Rng::seed_from_u64(1000 + i as u64);
        self.build(main, ee, &mut rng)
    }

    fn build(&self, main: [f32; 2], ee: [f32; 2], rng: &mut ChaCha12Rng) -> Scene {
        let mut objects = Vec::new();
        let mut target = None;
        let mut sink = None;
        let ee_z;
        let mut hold = false;
        match self.kind {
            TaskKind::Reach => {
                target = Some(Area {
                    centre: main,
                    half: [30.0, 30.0],
                    z: TABLE_Z,
                });
                let held = if self.variant == Variant::Shape {
                    // Held by the neck 35 mm off its axis: its bottom is not under the gripper.
                    Object {
                        name: "held",
                        shape: Shape::Bottle,
                        colour: RED,
                        position: [0.0; 3],
                        radius: 20.0,
                        height: 90.0,
                        grip_offset: [35.0, 0.0, 80.0],
                        grip_width: 16.0,
                    }
                } else {
                    prism("held", Shape::HexPrism, RED)
                };
                objects.push(held);
                hold = true;
                ee_z = 250.0;
                if self.variant == Variant::Distractor {
                    let p = free_spot(rng, &[main, ee], 90.0);
                    objects.push(placed(prism("distractor", Shape::HexPrism, RED), p));
                }
            }
            TaskKind::Pick => {
                let colour_variant = self.variant == Variant::Colour;
                let (shape, colour) = if colour_variant {
                    (Shape::OctPrism, GREEN)
                } else {
                    (Shape::HexPrism, RED)
                };
                objects.push(placed(prism("target", shape, colour), main));
                ee_z = 250.0;
                if self.variant == Variant::Distractor {
                    let a = free_spot(rng, &[main, ee], 80.0);
                    let b = free_spot(rng, &[main, ee, a], 80.0);
                    objects.push(placed(
                        Object {
                            shape: Shape::Cube,
                            colour: YELLOW,
                            ..prism("distractor-1", Shape::Cube, YELLOW)
                        },
                        a,
                    ));
                    objects.push(placed(
                        Object {
                            shape: Shape::Cylinder,
                            colour: BLUE,
                            ..prism("distractor-2", Shape::Cylinder, BLUE)
                        },
                        b,
                    ));
                }
            }
            TaskKind::Kitchen => {
                // The sink sits at the far right of the workspace; the pot starts elsewhere.
                let sink_area = Area {
                    centre: [420.0, 80.0],
                    half: [70.0, 60.0],
                    z: TABLE_Z - 80.0,
                };
                sink = Some(sink_area);
                let spot = if sink_area.covers(main[0], main[1]) {
                    [main[0] - 160.0, main[1] - 140.0].map(|v| v.max(AREA_Y.0))
                } else {
                    main
                };
                let spot = [
                    spot[0].clamp(AREA_X.0, AREA_X.1),
                    spot[1].clamp(AREA_Y.0, AREA_Y.1),
                ];
                objects.push(placed(pot("pot", Shape::Pot, POT), spot));
                ee_z = 250.0;
                if self.variant == Variant::Distractor {
                    let p = loop {
                        let p = free_spot(rng, &[spot, ee], 130.0);
                        // Clear of the sink, so the pot has room to go in.
                        if dist(p, sink_area.centre) >= 190.0 {
                            break p;
                        }
                    };
                    objects.push(placed(pot("teapot", Shape::Teapot, TEAPOT), p));
                }
            }
        }
        let mut scene = Scene {
            objects,
            target,
            sink,
            ee: [ee[0], ee[1], ee_z],
            opening: 85.0,
            held: None,
        };
        if hold {
            scene.hold(0);
        }
        scene
    }
}

fn prism(name: &'static str, shape: Shape, colour: Rgb) -> Object {
    Object {
        name,
        shape,
        colour,
        position: [0.0, 0.0, TABLE_Z],
        radius: 25.0,
        height: 60.0,
        grip_offset: [0.0, 0.0, 40.0],
        grip_width: 44.0,
    }
}

fn pot(name: &'static str, shape: Shape, colour: Rgb) -> Object {
    // Held by its handle, which sticks out 80 mm towards the robot.
    Object {
        name,
        shape,
        colour,
        position: [0.0, 0.0, TABLE_Z],
        radius: 55.0,
        height: 50.0,
        grip_offset: [-80.0, 0.0, 40.0],
        grip_width: 18.0,
    }
}

fn placed(mut o: Object, xy: [f32; 2]) -> Object {
    o.position = [xy[0], xy[1], TABLE_Z];
    o
}

fn random_xy(rng: &mut ChaCha12Rng) -> [f32; 2] {
    [
        rng.random_range(AREA_X.0..AREA_X.1),
        rng.random_range(AREA_Y.0..AREA_Y.1),
    ]
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// A random spot at least `gap` from every spot in `taken` (the workspace is large enough that
/// this ends quickly; after many tries the last candidate is taken).
fn free_spot(rng: &mut ChaCha12Rng, taken: &[[f32; 2]], gap: f32) -> [f32; 2] {
    let mut p = random_xy(rng);
    for _ in 0..1000 {
        if taken.iter().all(|t| dist(*t, p) >= gap) {
            break;
        }
        p = random_xy(rng);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(t: &str, v: &str) -> TaskSpec {
        TaskSpec::parse(t, v).unwrap()
    }

    #[test]
    fn names_and_spaces() {
        assert_eq!(spec("reach", "base").action_dim(), 2);
        assert_eq!(spec("pick", "colour").action_dim(), 4);
        assert_eq!(spec("kitchen", "distractor").cameras(), ["front", "top"]);
        assert!(matches!(
            TaskSpec::parse("reach", "colour"),
            Err(TaskError::UnknownVariant { .. })
        ));
        assert!(matches!(
            TaskSpec::parse("push", "base"),
            Err(TaskError::UnknownTask(_))
        ));
    }

    #[test]
    fn reach_rewards_the_held_object_over_the_target() {
        for (v, seed) in ["base", "distractor", "shape"]
            .into_iter()
            .flat_map(|v| (0..10).map(move |s| (v, s)))
        {
            let t = spec("reach", v);
            let mut s = t.start(seed);
            assert_eq!(t.reward(&s), 0.0, "{v}: starts away from the target");
            let c = s.target.unwrap().centre;
            // Put the held object's bottom centre over the target: the end-effector goes to the
            // target plus the object's grip offset.
            let g = s.objects[0].grip_offset;
            s.update([c[0] + g[0], c[1] + g[1], 250.0], 0.0);
            assert_eq!(t.reward(&s), 1.0, "{v}");
            if v == "shape" {
                // The end-effector itself over the target is not enough for the bottle.
                s.update([c[0], c[1], 250.0], 0.0);
                assert_eq!(t.reward(&s), 0.0);
            }
        }
    }

    #[test]
    fn pick_levels() {
        for (v, seed) in ["base", "distractor", "colour"]
            .into_iter()
            .flat_map(|v| (0..10).map(move |s| (v, s)))
        {
            let t = spec("pick", v);
            let mut s = t.start(seed);
            let o = s.objects[0].grip_point();
            assert_eq!(t.reward(&s), 0.0);
            s.update([o[0], o[1], o[2]], 850.0);
            s.update([o[0], o[1], o[2]], 0.0);
            assert_eq!(t.reward(&s), 0.5, "{v}: grasped");
            s.update([o[0], o[1], o[2] + 60.0], 0.0);
            assert_eq!(t.reward(&s), 1.0, "{v}: lifted");
            assert!(t.success(&s));
            assert_eq!(
                t.reward_levels(),
                [0.0, 0.5, 1.0],
                "the levels seen, in order"
            );
        }
        assert_eq!(spec("pick", "colour").start(1).objects[0].colour, GREEN);
        assert_eq!(spec("pick", "distractor").start(1).objects.len(), 3);
    }

    #[test]
    fn kitchen_pot_into_the_sink() {
        for seed in 0..30 {
            kitchen_once(seed);
        }
    }

    fn kitchen_once(seed: u64) {
        let t = spec("kitchen", "distractor");
        let mut s = t.start(seed);
        assert_eq!(s.objects.len(), 2);
        let h = s.objects[0].grip_point();
        s.update(h, 850.0);
        s.update(h, 0.0);
        assert_eq!(t.reward(&s), 0.5);
        let sink = s.sink.unwrap();
        let g = s.objects[0].grip_offset;
        s.update([sink.centre[0] + g[0], sink.centre[1] + g[1], 200.0], 0.0);
        assert_eq!(t.reward(&s), 0.5, "over the sink but not in it");
        s.update([sink.centre[0] + g[0], sink.centre[1] + g[1], 200.0], 850.0);
        assert_eq!(t.reward(&s), 1.0);
    }

    #[test]
    fn starts_are_seeded_and_eval_starts_fixed() {
        for (task, v) in [
            ("reach", "distractor"),
            ("pick", "distractor"),
            ("kitchen", "distractor"),
        ] {
            let t = spec(task, v);
            assert_eq!(t.start(42), t.start(42));
            assert_ne!(t.start(42), t.start(43));
            let evals = t.eval_starts();
            assert_eq!(evals.len(), EVAL_STARTS);
            assert_eq!(evals, t.eval_starts());
            for s in &evals {
                assert_eq!(
                    t.reward(s),
                    0.0,
                    "{task}: an eval start is not already solved"
                );
                for o in &s.objects {
                    assert!(o.position[0] >= AREA_X.0 - 100.0 && o.position[0] <= AREA_X.1 + 100.0);
                }
            }
        }
    }

    #[test]
    fn no_fixed_evaluation_start_is_solved_at_reset_and_further_ones_are_new() {
        for (task, v) in [("reach", "base"), ("pick", "base"), ("kitchen", "base")] {
            let t = spec(task, v);
            let fixed = t.eval_starts();
            for (i, s) in fixed.iter().enumerate() {
                // Where the arm must get to first: the reach target, the object to pick. (The
                // kitchen's pot is only the first half of its task.)
                let goal = match (&s.target, task) {
                    (Some(a), _) => Some(a.centre),
                    (None, "pick") => Some([s.objects[0].position[0], s.objects[0].position[1]]),
                    _ => None,
                };
                if let Some(goal) = goal {
                    let gap = dist([s.ee[0], s.ee[1]], goal);
                    assert!(gap >= EVAL_MIN_GAP_MM, "{task} start {i}: {gap} mm");
                }
                assert_eq!(t.reward(s), 0.0, "{task} start {i}");
                assert_eq!(&t.eval_start(i), s);
            }
            // Beyond the grid: seeded, repeatable, and none of the fixed or seeded starts.
            let extra: Vec<Scene> = (EVAL_STARTS..EVAL_STARTS + 18)
                .map(|i| t.eval_start(i))
                .collect();
            assert_eq!(extra[3], t.eval_start(EVAL_STARTS + 3));
            for (k, e) in extra.iter().enumerate() {
                assert!(!fixed.contains(e), "{task} start {}", EVAL_STARTS + k);
                assert!((0..100).all(|seed| t.start(seed) != *e));
            }
        }
    }

    #[test]
    fn seeded_starts_do_not_move_between_releases() {
        // Results and their evaluation starts are compared across versions of fowm, so the
        // scenes a seed gives are pinned here: a change of generator (or of how its output
        // becomes a position) fails this test instead of silently moving every start.
        let near = |a: [f32; 3], b: [f32; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-3);
        let t = spec("pick", "distractor");
        let e5 = &t.eval_starts()[5];
        let s3 = t.start(3);
        let e20 = t.eval_start(20);
        assert!(near(e20.ee, [226.82532, -46.481705, 250.0]), "{:?}", e20.ee);
        // Start 7 mirrored its arm onto the object; it starts across the workspace instead.
        assert!(near(t.eval_start(7).ee, [470.0, 0.0, 250.0]));
        for (scene, want) in [
            (
                e5,
                [
                    [278.0, 100.0, 100.0],
                    [240.69023, -29.130692, 100.0],
                    [366.81433, 63.823135, 100.0],
                ],
            ),
            (
                &s3,
                [
                    [280.6196, -129.7042, 100.0],
                    [414.5239, 44.327225, 100.0],
                    [400.49326, -67.176674, 100.0],
                ],
            ),
            (
                &e20,
                [
                    [427.338, -76.13059, 100.0],
                    [341.23645, -46.181526, 100.0],
                    [315.56042, 34.380646, 100.0],
                ],
            ),
        ] {
            let got: Vec<[f32; 3]> = scene.objects.iter().map(|o| o.position).collect();
            assert_eq!(got.len(), 3, "{got:?}");
            assert!(got.iter().zip(&want).all(|(g, w)| near(*g, *w)), "{got:?}");
        }
    }
}
