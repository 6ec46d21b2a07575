//! The safety envelope every motion passes through: a workspace box, a limit on how far one
//! command may move the end-effector, speed and acceleration limits, and the gripper's range.
//!
//! A motion command can only be sent as a [`CheckedMotion`], and only [`Envelope`] makes those,
//! so no code path can send an unchecked command. Out-of-box targets (and over-long steps) are
//! clamped or refused according to [`OutOfBox`]; every clamp is logged (`log::warn!`) and returned.

use fowm_schemas::{Millimetres, MillimetresPerSecond, MillimetresPerSecond2};

use crate::gripper;
use crate::Command;

/// An axis-aligned box in the robot's base frame, in millimetres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkspaceBox {
    /// Lower corner (x, y, z).
    pub min: [f32; 3],
    /// Upper corner (x, y, z).
    pub max: [f32; 3],
}

impl WorkspaceBox {
    /// A cube of side `side` centred on `centre`.
    pub fn cube(centre: [Millimetres; 3], side: Millimetres) -> Self {
        let h = side.0 / 2.0;
        WorkspaceBox {
            min: centre.map(|c| c.0 - h),
            max: centre.map(|c| c.0 + h),
        }
    }

    /// The paper's workspace: a 30 × 30 × 30 cm cube. Its centre, (350, 0, 250) mm, is this
    /// project's choice (reachable by an xArm 7 in front of its base, above a table at z = 100);
    /// configure it per task and rig.
    pub fn paper_default() -> Self {
        Self::cube(
            [Millimetres(350.0), Millimetres(0.0), Millimetres(250.0)],
            Millimetres(300.0),
        )
    }

    /// Whether `p` lies inside (boundary included).
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// What to do with a target outside the box (or a step longer than allowed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutOfBox {
    /// Move it to the nearest allowed point, log the clamp, and send that.
    Clamp,
    /// Refuse the command with an error.
    Refuse,
}

/// The limits.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvelopeConfig {
    /// Where the end-effector may go.
    pub workspace: WorkspaceBox,
    /// The longest move one command may make.
    pub max_step: Millimetres,
    /// Speed limit.
    pub max_speed: MillimetresPerSecond,
    /// Acceleration limit.
    pub max_acc: MillimetresPerSecond2,
    /// Gripper range in pulses (0 closed … 850 open).
    pub gripper: (i32, i32),
    /// Clamp or refuse.
    pub out_of_box: OutOfBox,
}

impl Default for EnvelopeConfig {
    /// The paper's cube, 50 mm per command, 250 mm/s, 2000 mm/s² (the SDK's default
    /// acceleration), the gripper's full range, clamping.
    fn default() -> Self {
        EnvelopeConfig {
            workspace: WorkspaceBox::paper_default(),
            max_step: Millimetres(50.0),
            max_speed: MillimetresPerSecond(250.0),
            max_acc: MillimetresPerSecond2(2000.0),
            gripper: (gripper::CLOSED, gripper::OPEN),
            out_of_box: OutOfBox::Clamp,
        }
    }
}

/// One value the envelope changed.
#[derive(Debug, Clone, PartialEq)]
pub struct Clamp {
    /// What was clamped (`x`, `step`, `speed`, `gripper`, ...).
    pub what: &'static str,
    /// The value asked for.
    pub requested: f32,
    /// The value sent.
    pub applied: f32,
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvelopeError {
    /// NaN or infinity where a number is needed.
    #[error("{0} is not a finite number")]
    NotFinite(&'static str),
    /// A target outside the box, with `OutOfBox::Refuse`.
    #[error("target {axis} = {value} mm is outside the workspace box [{min}, {max}] mm")]
    OutsideWorkspace {
        /// Axis name.
        axis: &'static str,
        /// Requested coordinate.
        value: f32,
        /// Box minimum.
        min: f32,
        /// Box maximum.
        max: f32,
    },
    /// A step longer than allowed, with `OutOfBox::Refuse`.
    #[error("a step of {length:.1} mm is longer than the limit of {max} mm")]
    StepTooLong {
        /// Requested step length.
        length: f32,
        /// The limit.
        max: f32,
    },
    /// The arm is outside the box already; moving it from there is left to a person.
    #[error("the arm is at ({x:.1}, {y:.1}, {z:.1}) mm, outside the workspace box: bring it back by hand before commanding it")]
    ArmOutsideWorkspace {
        /// Current x.
        x: f32,
        /// Current y.
        y: f32,
        /// Current z.
        z: f32,
    },
    /// A gripper target outside its range, with `OutOfBox::Refuse`.
    #[error("gripper target {value} is outside [{min}, {max}] pulses")]
    GripperRange {
        /// Requested target.
        value: i32,
        /// Range minimum.
        min: i32,
        /// Range maximum.
        max: i32,
    },
    /// The configuration itself is unusable.
    #[error("invalid safety envelope: {0}")]
    Config(&'static str),
}

/// A motion command that passed the envelope. It cannot be built any other way.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedMotion {
    command: Command,
    clamps: Vec<Clamp>,
}

impl CheckedMotion {
    /// The command to send.
    pub fn command(&self) -> &Command {
        &self.command
    }

    /// What was clamped on the way.
    pub fn clamps(&self) -> &[Clamp] {
        &self.clamps
    }
}

/// A gripper target that passed the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckedGripper {
    pulses: i32,
}

impl CheckedGripper {
    /// The target in pulses.
    pub fn pulses(self) -> i32 {
        self.pulses
    }
}

/// The one safety envelope of a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    cfg: EnvelopeConfig,
}

const AXES: [&str; 3] = ["x", "y", "z"];

impl Envelope {
    /// Checks the configuration: a non-empty box, positive finite limits, a sane gripper range.
    pub fn new(cfg: EnvelopeConfig) -> Result<Self, EnvelopeError> {
        let w = &cfg.workspace;
        if !(0..3).all(|i| w.min[i].is_finite() && w.max[i].is_finite() && w.min[i] < w.max[i]) {
            return Err(EnvelopeError::Config(
                "the workspace box needs finite min < max on every axis",
            ));
        }
        for (v, what) in [
            (cfg.max_step.0, "max_step must be positive"),
            (cfg.max_speed.0, "max_speed must be positive"),
            (cfg.max_acc.0, "max_acc must be positive"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(EnvelopeError::Config(what));
            }
        }
        if cfg.gripper.0 > cfg.gripper.1 {
            return Err(EnvelopeError::Config("gripper range min exceeds max"));
        }
        Ok(Envelope { cfg })
    }

    /// The limits in force.
    pub fn config(&self) -> &EnvelopeConfig {
        &self.cfg
    }

    /// A position-mode linear move from `current` (x, y, z mm) to `target` (x, y, z mm, roll,
    /// pitch, yaw rad).
    pub fn move_line(
        &self,
        current: [f32; 3],
        target: [f32; 6],
        speed: MillimetresPerSecond,
        acc: MillimetresPerSecond2,
    ) -> Result<CheckedMotion, EnvelopeError> {
        let (pose, speed, acc, clamps) = self.check_cartesian(current, target, speed, acc)?;
        Ok(CheckedMotion {
            command: Command::MoveLine {
                pose,
                speed,
                acc,
                mvtime: 0.0,
                radius: -1.0,
            },
            clamps,
        })
    }

    /// A servo-mode (mode 1) step from `current` to `target`, same rules as [`Envelope::move_line`].
    pub fn servo_cartesian(
        &self,
        current: [f32; 3],
        target: [f32; 6],
        speed: MillimetresPerSecond,
        acc: MillimetresPerSecond2,
    ) -> Result<CheckedMotion, EnvelopeError> {
        let (pose, speed, acc, clamps) = self.check_cartesian(current, target, speed, acc)?;
        Ok(CheckedMotion {
            command: Command::ServoCartesian {
                pose,
                speed,
                acc,
                tool_coord: false,
            },
            clamps,
        })
    }

    /// A gripper target in pulses.
    pub fn gripper(&self, pulses: i32) -> Result<CheckedGripper, EnvelopeError> {
        let (min, max) = self.cfg.gripper;
        if (min..=max).contains(&pulses) {
            return Ok(CheckedGripper { pulses });
        }
        match self.cfg.out_of_box {
            OutOfBox::Refuse => Err(EnvelopeError::GripperRange {
                value: pulses,
                min,
                max,
            }),
            OutOfBox::Clamp => {
                let applied = pulses.clamp(min, max);
                log_clamp(&Clamp {
                    what: "gripper",
                    requested: pulses as f32,
                    applied: applied as f32,
                });
                Ok(CheckedGripper { pulses: applied })
            }
        }
    }

    fn check_cartesian(
        &self,
        current: [f32; 3],
        target: [f32; 6],
        speed: MillimetresPerSecond,
        acc: MillimetresPerSecond2,
    ) -> Result<([f32; 6], f32, f32, Vec<Clamp>), EnvelopeError> {
        const POSE: [&str; 6] = [
            "target x",
            "target y",
            "target z",
            "target roll",
            "target pitch",
            "target yaw",
        ];
        for (v, name) in target.iter().zip(POSE) {
            if !v.is_finite() {
                return Err(EnvelopeError::NotFinite(name));
            }
        }
        if current.iter().any(|v| !v.is_finite()) {
            return Err(EnvelopeError::NotFinite("current position"));
        }
        for (v, name) in [(speed.0, "speed"), (acc.0, "acceleration")] {
            if !v.is_finite() || v <= 0.0 {
                return Err(EnvelopeError::NotFinite(name));
            }
        }
        let w = &self.cfg.workspace;
        if !w.contains(current) {
            return Err(EnvelopeError::ArmOutsideWorkspace {
                x: current[0],
                y: current[1],
                z: current[2],
            });
        }
        let refuse = self.cfg.out_of_box == OutOfBox::Refuse;
        let mut clamps = Vec::new();
        let mut p = [target[0], target[1], target[2]];
        for i in 0..3 {
            let c = p[i].clamp(w.min[i], w.max[i]);
            if c != p[i] {
                if refuse {
                    return Err(EnvelopeError::OutsideWorkspace {
                        axis: AXES[i],
                        value: p[i],
                        min: w.min[i],
                        max: w.max[i],
                    });
                }
                clamps.push(Clamp {
                    what: AXES[i],
                    requested: p[i],
                    applied: c,
                });
                p[i] = c;
            }
        }
        // The box is convex and `current` is inside it, so shortening the step along the segment
        // keeps the target inside.
        let d = [p[0] - current[0], p[1] - current[1], p[2] - current[2]];
        let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let max_step = self.cfg.max_step.0;
        if length > max_step {
            if refuse {
                return Err(EnvelopeError::StepTooLong {
                    length,
                    max: max_step,
                });
            }
            let k = max_step / length;
            // Rounding must not carry the point out of the box.
            p = std::array::from_fn(|i| (current[i] + d[i] * k).clamp(w.min[i], w.max[i]));
            clamps.push(Clamp {
                what: "step",
                requested: length,
                applied: max_step,
            });
        }
        let mut limit = |what: &'static str, v: f32, max: f32| {
            if v > max {
                clamps.push(Clamp {
                    what,
                    requested: v,
                    applied: max,
                });
                max
            } else {
                v
            }
        };
        let speed = limit("speed", speed.0, self.cfg.max_speed.0);
        let acc = limit("acceleration", acc.0, self.cfg.max_acc.0);
        for c in &clamps {
            log_clamp(c);
        }
        Ok((
            [p[0], p[1], p[2], target[3], target[4], target[5]],
            speed,
            acc,
            clamps,
        ))
    }
}

fn log_clamp(c: &Clamp) {
    log::warn!(
        "safety envelope clamped {} from {} to {}",
        c.what,
        c.requested,
        c.applied
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn env(mode: OutOfBox) -> Envelope {
        Envelope::new(EnvelopeConfig {
            out_of_box: mode,
            ..EnvelopeConfig::default()
        })
        .unwrap()
    }

    const HOME: [f32; 3] = [350.0, 0.0, 250.0];
    const DOWN: [f32; 3] = [std::f32::consts::PI, 0.0, 0.0];

    fn looking_down(p: [f32; 3]) -> [f32; 6] {
        [p[0], p[1], p[2], DOWN[0], DOWN[1], DOWN[2]]
    }

    #[test]
    fn targets_inside_pass_unchanged() {
        let m = env(OutOfBox::Clamp)
            .move_line(
                HOME,
                looking_down([370.0, 10.0, 240.0]),
                MillimetresPerSecond(100.0),
                MillimetresPerSecond2(1000.0),
            )
            .unwrap();
        assert!(m.clamps().is_empty());
        assert!(
            matches!(m.command(), Command::MoveLine { pose, speed, .. } if pose[0] == 370.0 && *speed == 100.0)
        );
    }

    #[test]
    fn clamping_and_refusing() {
        let far = looking_down([900.0, 0.0, 250.0]);
        let m = env(OutOfBox::Clamp)
            .move_line(
                HOME,
                far,
                MillimetresPerSecond(999.0),
                MillimetresPerSecond2(1000.0),
            )
            .unwrap();
        let whats: Vec<_> = m.clamps().iter().map(|c| c.what).collect();
        assert_eq!(whats, ["x", "step", "speed"]);
        let Command::MoveLine { pose, speed, .. } = m.command() else {
            panic!()
        };
        assert!(
            (pose[0] - 400.0).abs() < 1e-3,
            "one 50 mm step towards the box edge: {pose:?}"
        );
        assert_eq!(*speed, 250.0);
        let e = env(OutOfBox::Refuse)
            .move_line(
                HOME,
                far,
                MillimetresPerSecond(100.0),
                MillimetresPerSecond2(1000.0),
            )
            .unwrap_err();
        assert!(
            matches!(e, EnvelopeError::OutsideWorkspace { axis: "x", .. }),
            "{e}"
        );
        let e = env(OutOfBox::Refuse)
            .servo_cartesian(
                HOME,
                looking_down([350.0, 0.0, 320.0]),
                MillimetresPerSecond(100.0),
                MillimetresPerSecond2(1000.0),
            )
            .unwrap_err();
        assert!(matches!(e, EnvelopeError::StepTooLong { .. }), "{e}");
    }

    #[test]
    fn nonsense_is_refused() {
        let e = env(OutOfBox::Clamp);
        let s = MillimetresPerSecond(100.0);
        let a = MillimetresPerSecond2(1000.0);
        assert!(e
            .move_line(HOME, looking_down([f32::NAN, 0.0, 250.0]), s, a)
            .is_err());
        assert!(e
            .move_line(HOME, [350.0, 0.0, 250.0, f32::INFINITY, 0.0, 0.0], s, a)
            .is_err());
        assert!(e
            .move_line(HOME, looking_down(HOME), MillimetresPerSecond(-1.0), a)
            .is_err());
        assert!(matches!(
            e.move_line([0.0, 0.0, 0.0], looking_down(HOME), s, a),
            Err(EnvelopeError::ArmOutsideWorkspace { .. })
        ));
        assert_eq!(e.gripper(900).unwrap().pulses(), 850);
        assert!(env(OutOfBox::Refuse).gripper(-3).is_err());
        assert!(Envelope::new(EnvelopeConfig {
            max_step: Millimetres(0.0),
            ..Default::default()
        })
        .is_err());
        let inverted = WorkspaceBox {
            min: [1.0, 0.0, 0.0],
            max: [0.0, 1.0, 1.0],
        };
        assert!(Envelope::new(EnvelopeConfig {
            workspace: inverted,
            ..Default::default()
        })
        .is_err());
    }

    fn coord() -> impl Strategy<Value = f32> {
        prop_oneof![
            8 => -2000.0f32..2000.0,
            1 => Just(f32::NAN),
            1 => Just(f32::INFINITY),
            1 => Just(-f32::INFINITY),
            1 => Just(f32::MAX),
        ]
    }

    proptest! {
        /// Whatever is asked, what leaves the envelope is inside the box, at most one step from
        /// where the arm is, within the speed and acceleration limits, and finite.
        #[test]
        fn nothing_outside_the_envelope_leaves_it(
            cur in (200.0f32..500.0, -150.0f32..150.0, 100.0f32..400.0),
            t in (coord(), coord(), coord(), coord()),
            speed in prop_oneof![0.0f32..5000.0, Just(f32::NAN)],
            acc in prop_oneof![0.0f32..100000.0, Just(f32::INFINITY)],
            refuse in any::<bool>(),
            servo in any::<bool>(),
        ) {
            let e = env(if refuse { OutOfBox::Refuse } else { OutOfBox::Clamp });
            let cfg = e.config().clone();
            let current = [cur.0, cur.1, cur.2];
            let target = [t.0, t.1, t.2, t.3, 0.0, 0.0];
            let r = if servo {
                e.servo_cartesian(current, target, MillimetresPerSecond(speed), MillimetresPerSecond2(acc))
            } else {
                e.move_line(current, target, MillimetresPerSecond(speed), MillimetresPerSecond2(acc))
            };
            if let Ok(m) = r {
                let (pose, speed, acc) = match m.command() {
                    Command::MoveLine { pose, speed, acc, .. } => (*pose, *speed, *acc),
                    Command::ServoCartesian { pose, speed, acc, .. } => (*pose, *speed, *acc),
                    other => panic!("{other:?}"),
                };
                prop_assert!(pose.iter().all(|v| v.is_finite()));
                prop_assert!(cfg.workspace.contains([pose[0], pose[1], pose[2]]), "{pose:?}");
                let d: f32 = (0..3).map(|i| (pose[i] - current[i]).powi(2)).sum::<f32>().sqrt();
                prop_assert!(d <= cfg.max_step.0 + 1e-3, "step {d}");
                prop_assert!(speed > 0.0 && speed <= cfg.max_speed.0);
                prop_assert!(acc > 0.0 && acc <= cfg.max_acc.0);
                if refuse {
                    prop_assert!(m.clamps().iter().all(|c| c.what == "speed" || c.what == "acceleration"));
                }
            }
        }
    }
}
