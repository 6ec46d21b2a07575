//! An episode file read as control steps: row k pairs action k with the latest camera frame of
//! every camera and the latest proprioception logged at or before the action was sent, and with
//! the reward and success the detector gave the observation that followed. How far back those
//! frames lie is measured and reported (the alignment error).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use prost::Message;

use fowm_record::episode::schema::CompressedImage;
use fowm_record::episode::{check_mcap, read_mcap, records};

use crate::image;
use crate::ConvertError;

/// What to read out of an episode file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StepOptions {
    /// Square image side to bring every camera to; `None` keeps the recorded size (which must
    /// then be square).
    pub image_size: Option<usize>,
    /// Cameras to keep, in this order; `None` keeps every camera the file has.
    pub cameras: Option<Vec<String>>,
}

/// One episode as control steps, images decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSteps {
    /// Episode id.
    pub id: String,
    /// The file read.
    pub path: PathBuf,
    /// Control rate, steps per second.
    pub fps: f64,
    /// Camera names, in output order.
    pub cameras: Vec<String>,
    /// Square image side, pixels.
    pub image_size: usize,
    /// Length of the state vector.
    pub state_dim: usize,
    /// Length of the action vector.
    pub action_dim: usize,
    /// Observations held: `steps() + 1` when the observation after the last action was
    /// recorded, else `steps()`.
    pub observations: usize,
    /// Per camera, `observations` images of `image_size² × 3` bytes (RGB, row-major).
    pub images: Vec<Vec<u8>>,
    /// `observations × state_dim` values.
    pub states: Vec<f32>,
    /// What each environment-state value is (empty when the file has none: recorded before
    /// environment states, or imported without one).
    pub env_names: Vec<String>,
    /// `observations × env_names.len()` values: where the detector found the task's objects.
    pub env_states: Vec<f32>,
    /// `steps × action_dim` values.
    pub actions: Vec<f32>,
    /// Reward of the observation each action led to.
    pub rewards: Vec<f32>,
    /// Whether the observation each action led to was a success.
    pub successes: Vec<bool>,
    /// Host time each action was sent, ns.
    pub action_times_ns: Vec<u64>,
    /// The largest gap between an action and the frames or state paired with it, ns.
    pub worst_alignment_ns: u64,
}

impl EpisodeSteps {
    /// Control steps (actions).
    pub fn steps(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the observation after the last action is there (a transition needs it).
    pub fn has_final_observation(&self) -> bool {
        self.observations == self.steps() + 1
    }

    /// Bytes of one image.
    pub fn image_bytes(&self) -> usize {
        self.image_size * self.image_size * 3
    }

    /// Camera `cam`'s image of observation `obs`.
    pub fn image(&self, cam: usize, obs: usize) -> &[u8] {
        let n = self.image_bytes();
        &self.images[cam][obs * n..(obs + 1) * n]
    }

    /// The state of observation `obs`.
    pub fn state(&self, obs: usize) -> &[f32] {
        &self.states[obs * self.state_dim..(obs + 1) * self.state_dim]
    }

    /// Length of the environment state (0: none).
    pub fn env_dim(&self) -> usize {
        self.env_names.len()
    }

    /// The environment state of observation `obs` (empty when there is none).
    pub fn env_state(&self, obs: usize) -> &[f32] {
        let n = self.env_dim();
        &self.env_states[obs * n..(obs + 1) * n]
    }

    /// Action `k`.
    pub fn action(&self, k: usize) -> &[f32] {
        &self.actions[k * self.action_dim..(k + 1) * self.action_dim]
    }
}

struct Stamped<T> {
    t: u64,
    v: T,
}

/// Reads the episode `id` from `path` (metadata from the catalog gives `fps`).
pub fn read_steps(
    id: &str,
    path: &Path,
    fps: f64,
    opts: &StepOptions,
) -> Result<EpisodeSteps, ConvertError> {
    let bytes = read_mcap(path).map_err(|source| ConvertError::Episode {
        id: id.to_string(),
        source,
    })?;
    steps_from_bytes(id, path, &bytes, fps, opts)
}

/// [`read_steps`] on the file's bytes, already read (`path` names them in errors).
pub fn steps_from_bytes(
    id: &str,
    path: &Path,
    bytes: &[u8],
    fps: f64,
    opts: &StepOptions,
) -> Result<EpisodeSteps, ConvertError> {
    let damaged = |why: String| ConvertError::Damaged {
        id: id.to_string(),
        path: path.to_path_buf(),
        why,
    };
    check_mcap(path, bytes).map_err(|source| ConvertError::Episode {
        id: id.to_string(),
        source,
    })?;
    let reader = records(path, bytes).map_err(|source| ConvertError::Episode {
        id: id.to_string(),
        source,
    })?;

    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut camera_order: Vec<String> = Vec::new();
    let mut frames: BTreeMap<String, Vec<Stamped<Vec<u8>>>> = BTreeMap::new();
    let mut states: Vec<Stamped<Vec<f32>>> = Vec::new();
    let mut actions: BTreeMap<u64, Stamped<Vec<f32>>> = BTreeMap::new();
    let mut detections: BTreeMap<u64, Stamped<(f32, bool)>> = BTreeMap::new();
    let mut environment: BTreeMap<u64, (Vec<String>, Vec<f32>, u64)> = BTreeMap::new();
    let mut footer = false;
    for rec in reader {
        let rec = rec.map_err(|e| {
            damaged(format!(
                "it is cut off or corrupt ({e}); if a recording was cut off, `fowm record recover` saves what was written"
            ))
        })?;
        use mcap::records::Record;
        match rec {
            Record::Channel(c) => {
                if let Some(cam) = c
                    .topic
                    .strip_prefix('/')
                    .and_then(|t| t.strip_suffix("/image"))
                {
                    if !camera_order.iter().any(|x| x == cam) {
                        camera_order.push(cam.to_string());
                    }
                }
                topics.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => {
                let Some(topic) = topics.get(&header.channel_id) else {
                    continue;
                };
                let t = header.log_time;
                let json = |what: &str| -> Result<serde_json::Value, ConvertError> {
                    serde_json::from_slice(&data)
                        .map_err(|e| damaged(format!("a {what} message is not JSON: {e}")))
                };
                match topic.as_str() {
                    "/robot/action" => {
                        let v = json("action")?;
                        let step = v["step"]
                            .as_u64()
                            .ok_or_else(|| damaged("an action message has no step".into()))?;
                        let a = floats(&v["action"]).ok_or_else(|| {
                            damaged(format!("action {step} is not a list of numbers"))
                        })?;
                        actions.insert(step, Stamped { t, v: a });
                    }
                    "/observation/proprio" => {
                        let v = json("proprio")?;
                        let s = floats(&v["state"]).ok_or_else(|| {
                            damaged("a proprio state is not a list of numbers".into())
                        })?;
                        states.push(Stamped { t, v: s });
                    }
                    "/observation/environment" => {
                        let v = json("environment state")?;
                        let step = v["step"]
                            .as_u64()
                            .ok_or_else(|| damaged("an environment state has no step".into()))?;
                        let names: Option<Vec<String>> = v["names"].as_array().and_then(|a| {
                            a.iter().map(|n| n.as_str().map(str::to_string)).collect()
                        });
                        let (Some(names), Some(state)) = (names, floats(&v["state"])) else {
                            return Err(damaged(format!(
                                "the environment state at step {step} has no names or values"
                            )));
                        };
                        if names.len() != state.len() {
                            return Err(damaged(format!(
                                "the environment state at step {step} has {} names for {} values",
                                names.len(),
                                state.len()
                            )));
                        }
                        environment.insert(step, (names, state, t));
                    }
                    "/detection" => {
                        let v = json("detection")?;
                        let step = v["step"]
                            .as_u64()
                            .ok_or_else(|| damaged("a detection has no step".into()))?;
                        let r = v["reward"]
                            .as_f64()
                            .ok_or_else(|| damaged(format!("detection {step} has no reward")))?;
                        let ok = v["success"].as_bool().unwrap_or(false);
                        detections.insert(
                            step,
                            Stamped {
                                t,
                                v: (r as f32, ok),
                            },
                        );
                    }
                    other => {
                        if let Some(cam) = other
                            .strip_prefix('/')
                            .and_then(|t| t.strip_suffix("/image"))
                        {
                            let msg = CompressedImage::decode(&data[..]).map_err(|e| {
                                damaged(format!(
                                    "a frame of camera {cam} is not a CompressedImage: {e}"
                                ))
                            })?;
                            frames
                                .entry(cam.to_string())
                                .or_default()
                                .push(Stamped { t, v: msg.data });
                        }
                    }
                }
            }
            Record::Footer(_) => footer = true,
            _ => {}
        }
    }
    if !footer || !bytes.ends_with(mcap::MAGIC) {
        return Err(damaged(
            "it is cut off (no footer): it was cut off while recording; `fowm record recover` saves what was written"
                .into(),
        ));
    }

    let cameras = match &opts.cameras {
        Some(want) => {
            for c in want {
                if !frames.contains_key(c) {
                    return Err(ConvertError::Mismatch(format!(
                        "episode {id} has no camera {c:?} (it has: {})",
                        if camera_order.is_empty() {
                            "none".to_string()
                        } else {
                            camera_order.join(", ")
                        }
                    )));
                }
            }
            want.clone()
        }
        None => camera_order
            .iter()
            .filter(|c| frames.contains_key(*c))
            .cloned()
            .collect(),
    };
    for list in frames.values_mut() {
        list.sort_by_key(|s| s.t);
    }
    states.sort_by_key(|s| s.t);

    // Actions must run 0, 1, 2, ... without gaps.
    for (i, step) in actions.keys().enumerate() {
        if *step != i as u64 {
            return Err(damaged(format!(
                "action {i} is missing (the next one is {step})"
            )));
        }
    }
    let latest = |times: &[u64], t: u64| -> Option<usize> {
        let n = times.partition_point(|&x| x <= t);
        n.checked_sub(1)
    };
    let frame_times: Vec<Vec<u64>> = cameras
        .iter()
        .map(|c| frames[c].iter().map(|s| s.t).collect())
        .collect();
    let state_times: Vec<u64> = states.iter().map(|s| s.t).collect();
    let first_t = frame_times
        .iter()
        .filter_map(|v| v.first().copied())
        .chain(state_times.first().copied())
        .min()
        .unwrap_or(0);
    let time_s = |t: u64| t.saturating_sub(first_t) as f64 / 1e9;

    // Pair every action that has an outcome with what was observed before it.
    let mut picks: Vec<(Vec<usize>, usize)> = Vec::new();
    let mut out_actions = Vec::new();
    let mut rewards = Vec::new();
    let mut successes = Vec::new();
    let mut action_times = Vec::new();
    let mut worst = 0u64;
    let n_actions = actions.len();
    for (k, a) in actions.values().enumerate() {
        let Some(det) = detections.get(&(k as u64 + 1)) else {
            if k + 1 == n_actions {
                break; // the last action's outcome was never observed (aborted episode)
            }
            return Err(damaged(format!("no detection follows action {k}")));
        };
        let mut idx = Vec::with_capacity(cameras.len());
        let mut oldest = a.t;
        for (c, times) in cameras.iter().zip(&frame_times) {
            let i = latest(times, a.t)
                .ok_or_else(|| damaged(format!("camera {c} has no frame before action {k}")))?;
            oldest = oldest.min(times[i]);
            idx.push(i);
        }
        let si = latest(&state_times, a.t)
            .ok_or_else(|| damaged(format!("no proprioception before action {k}")))?;
        oldest = oldest.min(state_times[si]);
        worst = worst.max(a.t - oldest);
        picks.push((idx, si));
        out_actions.push(a);
        rewards.push(det.v.0);
        successes.push(det.v.1);
        action_times.push(a.t);
    }
    if out_actions.is_empty() {
        return Err(damaged("it holds no complete control step".into()));
    }
    // The observation the last action led to: frames after that action, up to its detection.
    let last_t = *action_times.last().expect("at least one step");
    let final_det_t = detections[&(out_actions.len() as u64)].t;
    let after = |times: &[u64]| -> Option<usize> {
        latest(times, final_det_t).filter(|&i| times[i] > last_t)
    };
    let final_pick = (|| {
        let idx = frame_times
            .iter()
            .map(|t| after(t))
            .collect::<Option<Vec<_>>>()?;
        Some((idx, after(&state_times)?))
    })();
    let observations = out_actions.len() + usize::from(final_pick.is_some());
    picks.extend(final_pick);

    let state_dim = states.first().map_or(0, |s| s.v.len());
    let action_dim = out_actions[0].v.len();
    let mut out_states = Vec::with_capacity(observations * state_dim);
    for (obs, (_, si)) in picks.iter().enumerate() {
        let s = &states[*si];
        if s.v.len() != state_dim {
            return Err(damaged(format!(
                "the state at step {obs} has {} values, earlier ones {state_dim}",
                s.v.len()
            )));
        }
        if let Some(&bad) = s.v.iter().find(|v| !v.is_finite()) {
            return Err(ConvertError::NonFinite {
                id: id.into(),
                what: "observation.state".into(),
                step: obs,
                time_s: time_s(s.t),
                value: bad,
            });
        }
        out_states.extend_from_slice(&s.v);
    }
    // The environment state of observation k is the one logged at step k: every observation
    // has one, with the same names, or the file has none.
    let env_names = environment
        .values()
        .next()
        .map(|(n, _, _)| n.clone())
        .unwrap_or_default();
    let mut env_states = Vec::with_capacity(observations * env_names.len());
    if !env_names.is_empty() {
        for obs in 0..observations {
            let (names, v, at) = environment
                .get(&(obs as u64))
                .ok_or_else(|| damaged(format!("observation {obs} has no environment state")))?;
            if *names != env_names {
                return Err(damaged(format!(
                    "the environment state at step {obs} names {names:?}, step 0 {env_names:?}"
                )));
            }
            if let Some(&bad) = v.iter().find(|x| !x.is_finite()) {
                return Err(ConvertError::NonFinite {
                    id: id.into(),
                    what: "observation.environment_state".into(),
                    step: obs,
                    time_s: time_s(*at),
                    value: bad,
                });
            }
            env_states.extend_from_slice(v);
        }
    }
    let mut flat_actions = Vec::with_capacity(out_actions.len() * action_dim);
    for (k, a) in out_actions.iter().enumerate() {
        if a.v.len() != action_dim {
            return Err(damaged(format!(
                "action {k} has {} values, action 0 has {action_dim}",
                a.v.len()
            )));
        }
        if let Some(&bad) = a.v.iter().find(|v| !v.is_finite()) {
            return Err(ConvertError::NonFinite {
                id: id.into(),
                what: "action".into(),
                step: k,
                time_s: time_s(a.t),
                value: bad,
            });
        }
        flat_actions.extend_from_slice(&a.v);
    }

    // Decode only the frames that were picked.
    let mut size = opts.image_size;
    let mut images = vec![Vec::new(); cameras.len()];
    for (obs, (idx, _)) in picks.iter().enumerate() {
        for (ci, &fi) in idx.iter().enumerate() {
            let cam = &cameras[ci];
            let rgb = image::decode(&frames[cam][fi].v)
                .map_err(|e| damaged(format!("camera {cam}, step {obs}: {e}")))?;
            let side = *size.get_or_insert(rgb.width);
            if opts.image_size.is_none() && (rgb.width != side || rgb.height != side) {
                return Err(ConvertError::Mismatch(format!(
                    "episode {id}: camera {cam} is {}x{}, not a {side}x{side} square; pass an image size",
                    rgb.width, rgb.height
                )));
            }
            // Asking for larger images than were recorded is a wrong option, not a damaged file.
            if rgb.width.min(rgb.height) < side {
                return Err(ConvertError::Options(format!(
                    "episode {id}: camera {cam} recorded {}x{} images, smaller than the \
                     {side}x{side} asked for (model.image_size); ask for at most {} or record \
                     at that size",
                    rgb.width,
                    rgb.height,
                    rgb.width.min(rgb.height)
                )));
            }
            let px = image::to_square(rgb, side)
                .map_err(|e| damaged(format!("camera {cam}, step {obs}: {e}")))?;
            images[ci].extend_from_slice(&px);
        }
    }
    Ok(EpisodeSteps {
        id: id.to_string(),
        path: path.to_path_buf(),
        fps,
        cameras,
        image_size: size.unwrap_or(0),
        state_dim,
        action_dim,
        observations,
        images,
        states: out_states,
        env_names,
        env_states,
        actions: flat_actions,
        rewards,
        successes,
        action_times_ns: action_times,
        worst_alignment_ns: worst,
    })
}

fn floats(v: &serde_json::Value) -> Option<Vec<f32>> {
    v.as_array()?
        .iter()
        .map(|x| match x {
            serde_json::Value::Number(n) => n.as_f64().map(|f| f as f32),
            // serde_json writes NaN and infinities as null: keep them visible as NaN so the
            // finiteness check names them.
            serde_json::Value::Null => Some(f32::NAN),
            _ => None,
        })
        .collect()
}
