//! Replay buffers for the learner: per-episode observations (per-camera uint8 images, CHW, at the
//! training size; f32 state), actions, rewards, done and mask per transition, and episode
//! boundaries, built from a catalog subset or query or from a LeRobot dataset. Loading is cached
//! on disk under a key made of the data's content hash and the layout asked for, so a second
//! load is a file read, and a subset whose content changed can never hit a stale cache.
//! Normalisation statistics are computed from exactly the episodes loaded and kept with them.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use fowm_catalog::Catalog;

use crate::lerobot::dataset::{Column, Dataset};
use crate::selection::{in_order, Member, Selection};
use crate::stats::Stats;
use crate::steps::{EpisodeSteps, StepOptions};
use crate::ConvertError;

/// Layout and behaviour of a buffer load.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BufferOptions {
    /// Square image side (84 in the paper).
    pub image_size: usize,
    /// Cameras, in order; `None` for every camera of the first episode.
    pub cameras: Option<Vec<String>>,
    /// Leave out damaged episodes (listed in [`LoadInfo::skipped`]) instead of failing.
    pub skip_bad: bool,
    /// Where cached buffers live; `None` turns caching off.
    pub cache_dir: Option<PathBuf>,
    /// Episodes decoded at once.
    pub threads: usize,
    /// Append each observation's environment state (where the detector found the task's
    /// objects) to its state vector; every episode must then have one.
    pub env_state: bool,
}

impl BufferOptions {
    /// 84-pixel images, all cameras, no skipping, cache in `cache_dir`.
    pub fn new(cache_dir: Option<PathBuf>) -> Self {
        BufferOptions {
            image_size: 84,
            cameras: None,
            skip_bad: false,
            cache_dir,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            env_state: false,
        }
    }
}

/// Where one episode sits in a buffer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeSpan {
    /// Catalog id (or `lerobot:<index>`).
    pub id: String,
    /// Index of its first observation.
    pub obs_start: usize,
    /// Index of its first transition.
    pub step_start: usize,
    /// Transitions (its observations are `steps + 1`).
    pub steps: usize,
}

/// Statistics of a buffer's own contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BufferStats {
    /// Over every observation's state.
    pub state: Stats,
    /// Over every action.
    pub action: Stats,
    /// Over every reward.
    pub reward: Stats,
    /// Per camera, over every observation's pixels (scaled to [0, 1]).
    pub images: Vec<Stats>,
}

/// Transitions in memory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    /// Camera names, in image order.
    pub cameras: Vec<String>,
    /// Square image side.
    pub image_size: usize,
    /// State length, the environment state's included.
    pub state_dim: usize,
    /// How many of each state's values, at its end, are the environment state (0: none).
    #[serde(default)]
    pub env_dim: usize,
    /// Action length.
    pub action_dim: usize,
    /// Control rate of the episodes, Hz.
    pub fps: f64,
    /// Per camera, `observations × 3 × size × size` bytes (CHW, RGB).
    #[serde(skip)]
    pub images: Vec<Vec<u8>>,
    /// `observations × state_dim`.
    #[serde(skip)]
    pub states: Vec<f32>,
    /// `transitions × action_dim`.
    #[serde(skip)]
    pub actions: Vec<f32>,
    /// One per transition.
    #[serde(skip)]
    pub rewards: Vec<f32>,
    /// True on each episode's last transition.
    #[serde(skip)]
    pub dones: Vec<bool>,
    /// 0 where the transition ends in a terminal state, else 1. An episode that ended on the
    /// detector's success ends in one (the task is done and nothing follows); one that hit its
    /// time limit does not (it bootstraps, as the reference's xArm episodes always do).
    #[serde(skip)]
    pub masks: Vec<f32>,
    /// Episode boundaries.
    pub episodes: Vec<EpisodeSpan>,
    /// Statistics of exactly these episodes (`None` while empty).
    pub stats: Option<BufferStats>,
    /// The content hash of the data loaded (`None` for an online buffer being filled).
    pub content_hash: Option<String>,
}

/// How a load went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoadInfo {
    /// The cache file used or written, if caching is on.
    pub cache_file: Option<PathBuf>,
    /// Whether the buffer came from the cache.
    pub cache_hit: bool,
    /// Why a cache file present was not used (unreadable, wrong key).
    pub cache_note: Option<String>,
    /// Episodes left out under `skip_bad`, with why.
    pub skipped: Vec<(String, String)>,
    /// Episodes whose last action had no observation after it (so that step is not a
    /// transition).
    pub truncated: Vec<String>,
    /// Wall time, seconds.
    pub seconds: f64,
}

impl ReplayBuffer {
    /// An empty buffer with this layout (an online buffer next to an offline one).
    pub fn empty(
        cameras: Vec<String>,
        image_size: usize,
        state_dim: usize,
        action_dim: usize,
        fps: f64,
    ) -> Self {
        ReplayBuffer {
            cameras,
            image_size,
            state_dim,
            env_dim: 0,
            action_dim,
            fps,
            images: Vec::new(),
            states: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            masks: Vec::new(),
            episodes: Vec::new(),
            stats: None,
            content_hash: None,
        }
    }

    /// An empty buffer laid out like this one.
    pub fn empty_like(&self) -> Self {
        ReplayBuffer::empty(
            self.cameras.clone(),
            self.image_size,
            self.state_dim,
            self.action_dim,
            self.fps,
        )
        .with_env_dim(self.env_dim)
    }

    /// This (empty) buffer with its states' last `env_dim` values taken from each episode's
    /// environment state.
    pub fn with_env_dim(mut self, env_dim: usize) -> Self {
        self.env_dim = env_dim;
        self
    }

    /// Transitions held.
    pub fn transitions(&self) -> usize {
        self.rewards.len()
    }

    /// Observations held.
    pub fn observations(&self) -> usize {
        self.states.len() / self.state_dim.max(1)
    }

    /// Bytes of one image.
    pub fn image_bytes(&self) -> usize {
        3 * self.image_size * self.image_size
    }

    /// For transition `i`: the index of its observation (the next observation is that + 1).
    pub fn obs_of(&self, i: usize) -> usize {
        let e = self.episodes.partition_point(|s| s.step_start <= i) - 1;
        let s = &self.episodes[e];
        s.obs_start + (i - s.step_start)
    }

    /// Camera `cam`'s image of observation `obs` (CHW).
    pub fn image(&self, cam: usize, obs: usize) -> &[u8] {
        let n = self.image_bytes();
        &self.images[cam][obs * n..(obs + 1) * n]
    }

    /// The state of observation `obs`.
    pub fn state(&self, obs: usize) -> &[f32] {
        &self.states[obs * self.state_dim..(obs + 1) * self.state_dim]
    }

    /// Action of transition `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Appends one episode. Its last step is kept only if the observation after it is there
    /// (returns whether it was dropped). Layouts must match.
    pub fn push_episode(&mut self, ep: &EpisodeSteps) -> Result<bool, ConvertError> {
        let mut diffs = Vec::new();
        if ep.cameras != self.cameras {
            diffs.push(format!("cameras {:?}, not {:?}", ep.cameras, self.cameras));
        }
        if !ep.cameras.is_empty() && ep.image_size != self.image_size {
            diffs.push(format!(
                "{0}x{0} images, not {1}x{1}",
                ep.image_size, self.image_size
            ));
        }
        let proprio = self.state_dim - self.env_dim;
        if ep.state_dim != proprio {
            diffs.push(format!("a state of {} values, not {proprio}", ep.state_dim));
        }
        if self.env_dim > 0 && ep.env_dim() != self.env_dim {
            diffs.push(if ep.env_dim() == 0 {
                "no environment state (recorded before they were, or imported without one)"
                    .to_string()
            } else {
                format!(
                    "an environment state of {} values, not {}",
                    ep.env_dim(),
                    self.env_dim
                )
            });
        }
        if ep.action_dim != self.action_dim {
            diffs.push(format!(
                "an action of {} values, not {}",
                ep.action_dim, self.action_dim
            ));
        }
        if !diffs.is_empty() {
            let first = self
                .episodes
                .first()
                .map_or("the buffer".to_string(), |s| format!("episode {}", s.id));
            return Err(ConvertError::Mismatch(format!(
                "episode {} has {} (the layout of {first})",
                ep.id,
                diffs.join(" and ")
            )));
        }
        let steps = if ep.has_final_observation() {
            ep.steps()
        } else {
            ep.steps() - 1
        };
        if steps == 0 {
            return Ok(true);
        }
        let obs = steps + 1;
        let size = self.image_size;
        self.images.resize(self.cameras.len(), Vec::new());
        for (c, imgs) in self.images.iter_mut().enumerate() {
            for o in 0..obs {
                hwc_to_chw(ep.image(c, o), size, imgs);
            }
        }
        self.episodes.push(EpisodeSpan {
            id: ep.id.clone(),
            obs_start: self.observations(),
            step_start: self.transitions(),
            steps,
        });
        if self.env_dim > 0 {
            for o in 0..obs {
                self.states.extend_from_slice(ep.state(o));
                self.states.extend_from_slice(ep.env_state(o));
            }
        } else {
            self.states
                .extend_from_slice(&ep.states[..obs * ep.state_dim]);
        }
        self.actions
            .extend_from_slice(&ep.actions[..steps * ep.action_dim]);
        self.rewards.extend_from_slice(&ep.rewards[..steps]);
        self.dones.extend((0..steps).map(|k| k + 1 == steps));
        // A success that ended the episode is terminal: the task is done and no observation
        // follows it, so its value must not be bootstrapped from an unseen state. (The reference
        // runs xArm episodes to their time limit, so it never has such a transition.)
        let all = ep.steps();
        self.masks.extend((0..steps).map(|k| {
            if k + 1 == all && ep.successes[k] {
                0.0
            } else {
                1.0
            }
        }));
        self.stats = None;
        Ok(steps < ep.steps())
    }

    /// Moves the episodes whose id `held` picks into a buffer of their own, which it returns;
    /// this one keeps the rest in their order. Both recompute their statistics (so a model
    /// normalised by this one's never sees the others'), and both keep the content hash of the
    /// data loaded: the split is a function of the ids, so that hash still names both.
    pub fn split_off(&mut self, held: impl Fn(&str) -> bool) -> ReplayBuffer {
        let mut kept = self.empty_like();
        let mut out = self.empty_like();
        let n = self.image_bytes();
        for span in &self.episodes {
            let into = if held(&span.id) { &mut out } else { &mut kept };
            let obs = span.steps + 1;
            into.images.resize(self.cameras.len(), Vec::new());
            for (c, imgs) in self.images.iter().enumerate() {
                into.images[c]
                    .extend_from_slice(&imgs[span.obs_start * n..(span.obs_start + obs) * n]);
            }
            into.episodes.push(EpisodeSpan {
                id: span.id.clone(),
                obs_start: into.observations(),
                step_start: into.transitions(),
                steps: span.steps,
            });
            let d = self.state_dim;
            into.states
                .extend_from_slice(&self.states[span.obs_start * d..(span.obs_start + obs) * d]);
            let a = self.action_dim;
            let steps = span.step_start..span.step_start + span.steps;
            into.actions
                .extend_from_slice(&self.actions[steps.start * a..steps.end * a]);
            into.rewards.extend_from_slice(&self.rewards[steps.clone()]);
            into.dones.extend_from_slice(&self.dones[steps.clone()]);
            into.masks.extend_from_slice(&self.masks[steps]);
        }
        for b in [&mut kept, &mut out] {
            b.content_hash = self.content_hash.clone();
            b.compute_stats();
        }
        *self = kept;
        out
    }

    /// Computes [`ReplayBuffer::stats`] from the contents.
    pub fn compute_stats(&mut self) {
        if self.transitions() == 0 {
            self.stats = None;
            return;
        }
        let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        let n = self.image_bytes();
        let plane = self.image_size * self.image_size;
        let images = self
            .images
            .iter()
            .map(|imgs| Stats::of_chw_images(imgs, imgs.len() / n.max(1), plane))
            .collect();
        self.stats = Some(BufferStats {
            state: Stats::of_rows(&f(&self.states), self.state_dim),
            action: Stats::of_rows(&f(&self.actions), self.action_dim),
            reward: Stats::of_rows(&f(&self.rewards), 1),
            images,
        });
    }

    /// Builds (or loads from the cache) the buffer of a catalog selection.
    pub fn from_selection(
        catalog: &Catalog,
        selection: &Selection,
        opts: &BufferOptions,
    ) -> Result<(ReplayBuffer, LoadInfo), ConvertError> {
        Self::from_selection_with_progress(catalog, selection, opts, &mut |_, _| {})
    }

    /// [`ReplayBuffer::from_selection`], calling `progress(done, total)` as each episode is
    /// decoded into it (not at all when the cache has it).
    pub fn from_selection_with_progress(
        catalog: &Catalog,
        selection: &Selection,
        opts: &BufferOptions,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<(ReplayBuffer, LoadInfo), ConvertError> {
        let started = Instant::now();
        let resolved = selection.resolve(catalog)?;
        let cache = Cache::new(&resolved.content_hash, opts);
        let note = match cache.lookup(started) {
            Ok(hit) => return Ok(hit),
            Err(note) => note,
        };
        let mut buffer: Option<ReplayBuffer> = None;
        let mut skipped = Vec::new();
        let mut truncated = Vec::new();
        let sopts = StepOptions {
            image_size: Some(opts.image_size),
            cameras: opts.cameras.clone(),
        };
        let work = |m: &Member| m.read_steps(&sopts);
        let total = resolved.members.len() as u64;
        let mut done = 0;
        in_order(&resolved.members, opts.threads, &work, &mut |m, r| {
            done += 1;
            progress(done, total);
            let ep = match r {
                Ok(ep) => ep,
                Err(e) if opts.skip_bad && e.is_bad_episode() => {
                    skipped.push((m.id.clone(), e.to_string()));
                    return Ok(());
                }
                Err(e) => return Err(e),
            };
            let b = buffer.get_or_insert_with(|| {
                let env = if opts.env_state { ep.env_dim() } else { 0 };
                ReplayBuffer::empty(
                    ep.cameras.clone(),
                    opts.image_size,
                    ep.state_dim + env,
                    ep.action_dim,
                    ep.fps,
                )
                .with_env_dim(env)
            });
            if opts.env_state && ep.env_dim() == 0 {
                return Err(ConvertError::Mismatch(format!(
                    "episode {} has no environment state (recorded before they were, or \
                     imported without one), and the model takes one (model.use_env_state)",
                    ep.id
                )));
            }
            if (b.fps - ep.fps).abs() > 1e-9 {
                return Err(ConvertError::Mismatch(format!(
                    "episode {} runs at {} Hz, the others at {} Hz",
                    ep.id, ep.fps, b.fps
                )));
            }
            if b.push_episode(&ep)? {
                truncated.push(ep.id.clone());
            }
            Ok(())
        })?;
        let mut b = buffer.ok_or_else(|| {
            ConvertError::Options(format!(
                "no episode of {selection} could be loaded ({} skipped)",
                skipped.len()
            ))
        })?;
        b.content_hash = Some(resolved.content_hash.clone());
        b.compute_stats();
        let info = cache.store(&b, skipped, truncated, note, started)?;
        Ok((b, info))
    }

    /// Builds (or loads from the cache) the buffer of a LeRobot dataset: `observation.state`,
    /// `action`, `next.reward` (0 where absent) and its `image` features as cameras (named after
    /// the part of the key behind `observation.images.`). Each episode's last row has no next
    /// observation, so it is not a transition.
    pub fn from_lerobot(
        dir: &Path,
        opts: &BufferOptions,
    ) -> Result<(ReplayBuffer, LoadInfo), ConvertError> {
        let started = Instant::now();
        let ds = Dataset::open(dir)?;
        let hash = dataset_hash(&ds)?;
        let cache = Cache::new(&hash, opts);
        let note = match cache.lookup(started) {
            Ok(hit) => return Ok(hit),
            Err(note) => note,
        };
        let all: Vec<(String, String)> = ds
            .features
            .iter()
            .filter(|f| f.dtype == "image")
            .map(|f| {
                (
                    f.name.clone(),
                    f.name
                        .strip_prefix("observation.images.")
                        .unwrap_or(&f.name)
                        .to_string(),
                )
            })
            .collect();
        let cams: Vec<(String, String)> = match &opts.cameras {
            None => all,
            Some(want) => want
                .iter()
                .map(|w| {
                    all.iter().find(|(_, c)| c == w).cloned().ok_or_else(|| {
                        ConvertError::dataset(
                            dir,
                            format!(
                                "no camera {w:?} (it has: {})",
                                all.iter()
                                    .map(|(_, c)| c.as_str())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        )
                    })
                })
                .collect::<Result<_, _>>()?,
        };
        let mut buffer: Option<ReplayBuffer> = None;
        let mut truncated = Vec::new();
        ds.for_each_episode(&mut |ep| {
            let id = format!("lerobot:{}", ep.index);
            let get = |name: &str| match ep.columns.get(name) {
                Some(Column::Float { values, dim }) => {
                    Ok((values.iter().map(|&v| v as f32).collect::<Vec<_>>(), *dim))
                }
                _ => Err(ConvertError::dataset(
                    dir,
                    format!("episode {}: no numeric {name}", ep.index),
                )),
            };
            let (states, sd) = get("observation.state")?;
            let (actions, ad) = get("action")?;
            let (env_states, env_dim) = if opts.env_state {
                get(crate::lerobot::export::ENV_KEY).map_err(|_| {
                    ConvertError::dataset(
                        dir,
                        format!(
                            "episode {}: no {}, and the model takes the environment state",
                            ep.index,
                            crate::lerobot::export::ENV_KEY
                        ),
                    )
                })?
            } else {
                (Vec::new(), 0)
            };
            let env_names: Vec<String> = match ds
                .feature(crate::lerobot::export::ENV_KEY)
                .and_then(|f| f.names.clone())
            {
                Some(n) if n.len() == env_dim => n,
                _ => (0..env_dim).map(|i| format!("env_{i}")).collect(),
            };
            let rewards = match ep.columns.get("next.reward") {
                Some(Column::Float { values, .. }) => values.iter().map(|&v| v as f32).collect(),
                _ => vec![0.0; ep.rows],
            };
            for (what, v, dim) in [
                ("observation.state", &states, sd),
                ("action", &actions, ad),
                (crate::lerobot::export::ENV_KEY, &env_states, env_dim.max(1)),
            ] {
                if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                    return Err(ConvertError::NonFinite {
                        id: id.clone(),
                        what: what.into(),
                        step: i / dim,
                        time_s: (i / dim) as f64 / ds.fps as f64,
                        value: v[i],
                    });
                }
            }
            let mut images = Vec::new();
            for (feature, cam) in &cams {
                let Some(Column::Image(cells)) = ep.columns.get(feature) else {
                    return Err(ConvertError::dataset(
                        dir,
                        format!("episode {}: {feature} holds no images", ep.index),
                    ));
                };
                let mut px =
                    Vec::with_capacity(cells.len() * 3 * opts.image_size * opts.image_size);
                for (k, cell) in cells.iter().enumerate() {
                    let img = crate::image::decode(cell)
                        .and_then(|i| crate::image::to_square(i, opts.image_size))
                        .map_err(|e| {
                            ConvertError::dataset(
                                dir,
                                format!("episode {}, camera {cam}, frame {k}: {e}", ep.index),
                            )
                        })?;
                    px.extend(img);
                }
                images.push(px);
            }
            let steps = EpisodeSteps {
                env_names,
                env_states,
                id: id.clone(),
                path: dir.to_path_buf(),
                fps: ds.fps as f64,
                cameras: cams.iter().map(|(_, c)| c.clone()).collect(),
                image_size: opts.image_size,
                state_dim: sd,
                action_dim: ad,
                observations: ep.rows,
                images,
                states,
                actions,
                successes: vec![false; ep.rows],
                rewards,
                action_times_ns: Vec::new(),
                worst_alignment_ns: 0,
            };
            let b = buffer.get_or_insert_with(|| {
                ReplayBuffer::empty(
                    steps.cameras.clone(),
                    opts.image_size,
                    sd + env_dim,
                    ad,
                    steps.fps,
                )
                .with_env_dim(env_dim)
            });
            if b.push_episode(&steps)? {
                truncated.push(id);
            }
            Ok(())
        })?;
        let mut b = buffer.ok_or_else(|| ConvertError::dataset(dir, "it holds no episodes"))?;
        b.content_hash = Some(hash);
        b.compute_stats();
        let info = cache.store(&b, Vec::new(), truncated, note, started)?;
        Ok((b, info))
    }
}

fn hwc_to_chw(src: &[u8], size: usize, out: &mut Vec<u8>) {
    let plane = size * size;
    let start = out.len();
    out.resize(start + 3 * plane, 0);
    let dst = &mut out[start..];
    for (i, p) in src.chunks_exact(3).enumerate() {
        dst[i] = p[0];
        dst[plane + i] = p[1];
        dst[2 * plane + i] = p[2];
    }
}

/// Bumped whenever the cache file layout or what goes into a buffer changes.
const CACHE_FORMAT: &str = "fowm-buffer-v2";
const MAGIC: &[u8; 8] = b"FOWMBUF1";

/// Where the buffer of some data, in some layout, is cached (if caching is on).
struct Cache {
    key: String,
    file: Option<PathBuf>,
}

impl Cache {
    fn new(content_hash: &str, opts: &BufferOptions) -> Self {
        let key = cache_key(content_hash, opts);
        let file = opts
            .cache_dir
            .as_ref()
            .map(|d| d.join(format!("{}.fowmbuf", &key[..32])));
        Cache { key, file }
    }

    /// A hit as a finished load; otherwise why a cache file there could not be used, if one was.
    fn lookup(&self, started: Instant) -> Result<(ReplayBuffer, LoadInfo), Option<String>> {
        let Some(path) = &self.file else {
            return Err(None);
        };
        match load_cache(path, &self.key) {
            Ok(Some((b, skipped))) => Ok((
                b,
                LoadInfo {
                    cache_file: self.file.clone(),
                    cache_hit: true,
                    cache_note: None,
                    skipped,
                    truncated: Vec::new(),
                    seconds: started.elapsed().as_secs_f64(),
                },
            )),
            Ok(None) => Err(None),
            Err(e) => Err(Some(format!("{e}; rebuilt it"))),
        }
    }

    /// Writes a freshly built buffer (when caching is on) and describes the load.
    fn store(
        &self,
        b: &ReplayBuffer,
        skipped: Vec<(String, String)>,
        truncated: Vec<String>,
        note: Option<String>,
        started: Instant,
    ) -> Result<LoadInfo, ConvertError> {
        if let Some(path) = &self.file {
            save_cache(path, &self.key, b, &skipped)?;
        }
        Ok(LoadInfo {
            cache_file: self.file.clone(),
            cache_hit: false,
            cache_note: note,
            skipped,
            truncated,
            seconds: started.elapsed().as_secs_f64(),
        })
    }
}

fn cache_key(content_hash: &str, opts: &BufferOptions) -> String {
    let mut h = Sha256::new();
    h.update(CACHE_FORMAT);
    h.update(b"\n");
    h.update(content_hash);
    h.update(format!(
        "\nsize={}\ncameras={:?}\nskip_bad={}\nenv_state={}\n",
        opts.image_size, opts.cameras, opts.skip_bad, opts.env_state
    ));
    hex::encode(h.finalize())
}

/// `sha256:` over a LeRobot dataset's info.json, tasks and data files (names and bytes).
fn dataset_hash(ds: &Dataset) -> Result<String, ConvertError> {
    let mut h = Sha256::new();
    let mut files = vec![
        ds.root.join("meta/info.json"),
        ds.root.join("meta/tasks.parquet"),
    ];
    files.extend(ds.data_files.iter().cloned());
    let mut buf = vec![0u8; 1 << 20];
    for f in files {
        h.update(
            f.strip_prefix(&ds.root)
                .unwrap_or(&f)
                .to_string_lossy()
                .as_bytes(),
        );
        let mut file = std::fs::File::open(&f).map_err(|e| ConvertError::io(&f, e))?;
        loop {
            let n = file.read(&mut buf).map_err(|e| ConvertError::io(&f, e))?;
            if n == 0 {
                break;
            }
            h.update(&buf[..n]);
        }
    }
    Ok(format!("sha256:{}", hex::encode(h.finalize())))
}

#[derive(Serialize, Deserialize)]
struct CacheHeader {
    key: String,
    buffer: ReplayBuffer,
    skipped: Vec<(String, String)>,
    observations: usize,
    transitions: usize,
}

fn save_cache(
    path: &Path,
    key: &str,
    b: &ReplayBuffer,
    skipped: &[(String, String)],
) -> Result<(), ConvertError> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| ConvertError::io(d, e))?;
    }
    let header = serde_json::to_vec(&CacheHeader {
        key: key.into(),
        buffer: b.clone_meta(),
        skipped: skipped.to_vec(),
        observations: b.observations(),
        transitions: b.transitions(),
    })
    .expect("header serialises");
    let tmp = path.with_extension("fowmbuf.partial");
    let f = std::fs::File::create(&tmp).map_err(|e| ConvertError::io(&tmp, e))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
    let io = |e| ConvertError::io(&tmp, e);
    w.write_all(MAGIC).map_err(io)?;
    w.write_all(&(header.len() as u64).to_le_bytes())
        .map_err(io)?;
    w.write_all(&header).map_err(io)?;
    for imgs in &b.images {
        w.write_all(imgs).map_err(io)?;
    }
    for v in [&b.states, &b.actions, &b.rewards, &b.masks] {
        for x in v.iter() {
            w.write_all(&x.to_le_bytes()).map_err(io)?;
        }
    }
    let dones: Vec<u8> = b.dones.iter().map(|&d| u8::from(d)).collect();
    w.write_all(&dones).map_err(io)?;
    let f = w
        .into_inner()
        .map_err(|e| ConvertError::io(&tmp, e.into_error()))?;
    f.sync_all().map_err(io)?;
    std::fs::rename(&tmp, path).map_err(|e| ConvertError::io(path, e))
}

impl ReplayBuffer {
    /// Everything but the bulk arrays (which the cache file stores raw).
    fn clone_meta(&self) -> ReplayBuffer {
        ReplayBuffer {
            episodes: self.episodes.clone(),
            stats: self.stats.clone(),
            content_hash: self.content_hash.clone(),
            ..self.empty_like()
        }
    }
}

/// `Ok(None)` when there is no cache file; an error when one is there but unusable.
#[allow(clippy::type_complexity)]
fn load_cache(
    path: &Path,
    key: &str,
) -> Result<Option<(ReplayBuffer, Vec<(String, String)>)>, ConvertError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(ConvertError::io(path, e)),
    };
    let bad = |why: &str| ConvertError::Cache {
        path: path.to_path_buf(),
        why: why.to_string(),
    };
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return Err(bad("not a fowm buffer cache file"));
    }
    let hl = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
    let header: CacheHeader = bytes
        .get(16..16 + hl)
        .and_then(|h| serde_json::from_slice(h).ok())
        .ok_or_else(|| bad("its header is damaged"))?;
    if header.key != key {
        return Err(bad("it was written for other data (key mismatch)"));
    }
    let mut b = header.buffer;
    let (obs, tr) = (header.observations, header.transitions);
    let img = 3 * b.image_size * b.image_size;
    let need =
        b.cameras.len() * obs * img + 4 * (obs * b.state_dim + tr * b.action_dim + 2 * tr) + tr;
    let mut rest = &bytes[16 + hl..];
    if rest.len() != need {
        return Err(bad(&format!(
            "it holds {} data bytes, its header promises {need} (cut short?)",
            rest.len()
        )));
    }
    let mut take = |n: usize| {
        let (a, r) = rest.split_at(n);
        rest = r;
        a
    };
    b.images = (0..b.cameras.len())
        .map(|_| take(obs * img).to_vec())
        .collect();
    let floats = |s: &[u8]| {
        s.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect::<Vec<_>>()
    };
    b.states = floats(take(4 * obs * b.state_dim));
    b.actions = floats(take(4 * tr * b.action_dim));
    b.rewards = floats(take(4 * tr));
    b.masks = floats(take(4 * tr));
    b.dones = take(tr).iter().map(|&d| d != 0).collect();
    Ok(Some((b, header.skipped)))
}
