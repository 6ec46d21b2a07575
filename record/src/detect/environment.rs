//! The environment state a detector estimates from RGB-D alongside its verdict: where the task's
//! objects are (the held object, the reach target, the pot, the sink), in the robot's frame in
//! millimetres, with a 0/1 flag per object saying whether it was seen. It is recorded with every
//! observation (docs/episode-files.md), exported as LeRobot's `observation.environment_state`,
//! and a model may take it as input beside proprioception (`model.use_env_state`). A real rig
//! with a calibrated camera computes the same from its frames; nothing here reads the sim's
//! ground truth.

/// One observation's environment state.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentState {
    /// The detector that estimated it.
    pub detector: &'static str,
    /// Its version.
    pub version: u32,
    /// What each value is (units in the name), fixed per task.
    pub names: &'static [&'static str],
    /// The values, one per name. An object not seen has its flag at 0 and its coordinates at 0.
    pub values: Vec<f32>,
}

/// The reach task's state: the held object's axis and the target's centre.
pub const REACH: &[&str] = &[
    "object_x_mm",
    "object_y_mm",
    "object_seen",
    "target_x_mm",
    "target_y_mm",
    "target_seen",
];

/// The pick task's state: the task object's centroid.
pub const PICK: &[&str] = &["object_x_mm", "object_y_mm", "object_z_mm", "object_seen"];

/// The kitchen task's state: the pot's top-face centre and height, and the sink's centre (measured
/// once on the rig, so constant: it tells a model that learns several layouts where the sink is).
pub const KITCHEN: &[&str] = &[
    "pot_x_mm",
    "pot_y_mm",
    "pot_z_mm",
    "pot_seen",
    "sink_x_mm",
    "sink_y_mm",
];

/// The names of `kind`'s environment state.
pub fn names(kind: fowm_sim::task::TaskKind) -> &'static [&'static str] {
    use fowm_sim::task::TaskKind;
    match kind {
        TaskKind::Reach => REACH,
        TaskKind::Pick => PICK,
        TaskKind::Kitchen => KITCHEN,
    }
}

/// Coordinates and a seen flag: the coordinates when seen, zeros and 0 when not.
pub fn seen<const N: usize>(p: Option<[f32; N]>) -> impl Iterator<Item = f32> {
    let (v, flag) = match p {
        Some(v) => (v, 1.0),
        None => ([0.0; N], 0.0),
    };
    v.into_iter().chain(std::iter::once(flag))
}

/// The planar distance the arm still has to cover to finish `kind`'s task from
/// an observation whose gripper is at `gripper_xy` (mm, as the proprioceptive state holds it)
/// and whose environment state is `env`,
/// named by `names` (as an episode file records them): reach, the held object to the target;
/// pick, the gripper to the object; kitchen, the gripper to the pot and the pot to the sink.
/// `None` when a needed object was not seen or the state lacks its coordinates. It says how far
/// a start is: a model that fails only on far starts is too slow for the episode limit.
pub fn distance_to_go(
    kind: fowm_sim::task::TaskKind,
    names: &[impl AsRef<str>],
    gripper_xy: [f32; 2],
    env: &[f32],
) -> Option<fowm_schemas::Millimetres> {
    use fowm_sim::task::TaskKind;
    let value = |name: &str| {
        names
            .iter()
            .position(|n| n.as_ref() == name)
            .and_then(|i| env.get(i).copied())
    };
    // An object's planar position, when its detector saw it (the sink has no flag: it is
    // measured once on the rig).
    let at = |object: &str| -> Option<[f32; 2]> {
        if value(&format!("{object}_seen")).is_some_and(|s| s < 0.5) {
            return None;
        }
        Some([
            value(&format!("{object}_x_mm"))?,
            value(&format!("{object}_y_mm"))?,
        ])
    };
    let between = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let mm = match kind {
        TaskKind::Reach => between(at("object")?, at("target")?),
        TaskKind::Pick => between(gripper_xy, at("object")?),
        TaskKind::Kitchen => {
            let pot = at("pot")?;
            between(gripper_xy, pot) + between(pot, at("sink")?)
        }
    };
    Some(fowm_schemas::Millimetres(mm))
}

#[cfg(test)]
mod tests {
    use super::*;
    use fowm_schemas::Millimetres;
    use fowm_sim::task::TaskKind;

    #[test]
    fn the_distance_to_go_follows_each_tasks_legs() {
        // Reach: object (0, 0) to target (30, 40): 50 mm, wherever the gripper is.
        let reach = [0.0, 0.0, 1.0, 30.0, 40.0, 1.0];
        assert_eq!(
            distance_to_go(TaskKind::Reach, REACH, [500.0, 500.0], &reach),
            Some(Millimetres(50.0))
        );
        // Pick: the gripper to the object, in the plane (z does not count).
        let pick = [300.0, 40.0, 25.0, 1.0];
        assert_eq!(
            distance_to_go(TaskKind::Pick, PICK, [0.0, 0.0], &pick),
            Some(Millimetres(300.0f32.hypot(40.0)))
        );
        // Kitchen: gripper (0, 0) to pot (60, 80) is 100, pot to sink (60, 200) is 120.
        let kitchen = [60.0, 80.0, 10.0, 1.0, 60.0, 200.0];
        assert_eq!(
            distance_to_go(TaskKind::Kitchen, KITCHEN, [0.0, 0.0], &kitchen),
            Some(Millimetres(220.0))
        );
    }

    #[test]
    fn an_object_not_seen_or_not_recorded_has_no_distance() {
        let unseen = [0.0, 0.0, 0.0, 30.0, 40.0, 1.0];
        assert_eq!(
            distance_to_go(TaskKind::Reach, REACH, [0.0, 0.0], &unseen),
            None
        );
        // A file recorded before environment states: no names, no values.
        let none: [&str; 0] = [];
        assert_eq!(distance_to_go(TaskKind::Pick, &none, [0.0, 0.0], &[]), None);
        // Names from another task's detector.
        assert_eq!(
            distance_to_go(TaskKind::Kitchen, REACH, [0.0, 0.0], &[1.0; 6]),
            None
        );
    }
}
