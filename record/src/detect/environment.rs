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
