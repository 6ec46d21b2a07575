//! Shared by the converter tests: sim episodes recorded the way a user records them, and what an
//! export should hold, computed from the episode files. (The Python readers are in
//! `fowm-testkit`.)
#![allow(dead_code)]

use std::sync::atomic::AtomicBool;

use sha2::{Digest, Sha256};

use fowm_catalog::{Catalog, Home};
use fowm_convert::{read_steps, Selection, StepOptions};
use fowm_record::policy::explore::Explore;
use fowm_record::policy::scripted::{default_noise, NoisyExpert};
use fowm_record::policy::Policy;
use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::sim::{SimRig, SimRigConfig};
use fowm_schemas::Source;
use fowm_sim::task::TaskSpec;

/// Records `n` episodes of `task`/`variant` on the sim rig (at most `max_steps` steps each),
/// scripted unless `explore`; returns their ids. The rig runs 20 times faster than real time.
pub fn record(
    home: &Home,
    task: &str,
    variant: &str,
    n: u64,
    max_steps: u64,
    seed: u64,
    explore: bool,
) -> Vec<String> {
    record_at(home, task, variant, n, max_steps, seed, explore, 20.0)
}

/// [`record`] with the rig's clock at `time_scale` times real time. Tests that check wall-clock
/// pairings use 1: at 20, a scheduling delay of 10 ms on a busy machine is 200 ms of rig time.
#[allow(clippy::too_many_arguments)]
pub fn record_at(
    home: &Home,
    task: &str,
    variant: &str,
    n: u64,
    max_steps: u64,
    seed: u64,
    explore: bool,
    time_scale: f64,
) -> Vec<String> {
    let (mut recorder, _) = Recorder::open(home).unwrap();
    let spec = TaskSpec::parse(task, variant).unwrap();
    let mut rig = SimRig::start(SimRigConfig {
        time_scale,
        ..SimRigConfig::new(spec)
    })
    .unwrap();
    let mut policy: Box<dyn Policy> = if explore {
        Box::new(Explore::new(spec))
    } else {
        Box::new(NoisyExpert::new(spec, default_noise(spec.kind)))
    };
    let stop = AtomicBool::new(false);
    (0..n)
        .map(|i| {
            let source = if explore {
                Source::Scripted
            } else {
                Source::Bc
            };
            let opts = EpisodeOptions {
                operator: Some("test".into()),
                ..EpisodeOptions::seeded(source, seed + i, max_steps)
            };
            recorder
                .record(&mut rig, policy.as_mut(), &opts, &stop)
                .unwrap()
                .id
        })
        .collect()
}

/// What an export of `sel` at `size` must hold, from the episode files themselves: rows with
/// state, action, reward, done, success and a hash of every image's pixels.
pub fn expected(catalog: &Catalog, sel: &Selection, size: usize) -> serde_json::Value {
    let resolved = sel.resolve(catalog).unwrap();
    let mut rows = Vec::new();
    let mut episodes = Vec::new();
    let mut tasks: Vec<String> = Vec::new();
    let mut cameras = Vec::new();
    let mut fps = 0.0;
    for (e, m) in resolved.members.iter().enumerate() {
        let s = read_steps(
            &m.id,
            &m.path,
            m.meta.fps,
            &StepOptions {
                image_size: Some(size),
                cameras: None,
            },
        )
        .unwrap();
        cameras = s
            .cameras
            .iter()
            .map(|c| format!("observation.images.{c}"))
            .collect();
        fps = m.meta.fps;
        let task = m
            .meta
            .extra
            .get("lerobot_task")
            .and_then(|v| v.as_str())
            .map(String::from)
            .unwrap_or_else(|| format!("{}:{}", m.meta.task, m.meta.variant));
        if !tasks.contains(&task) {
            tasks.push(task.clone());
        }
        episodes.push(serde_json::json!({"index": e, "from": rows.len(), "length": s.steps(), "task": task, "id": m.id}));
        for k in 0..s.steps() {
            let mut images = serde_json::Map::new();
            for (c, name) in cameras.iter().enumerate() {
                images.insert(
                    name.clone(),
                    hex::encode(Sha256::digest(s.image(c, k))).into(),
                );
            }
            let mut row = serde_json::json!({
                "observation.state": s.state(k), "action": s.action(k), "next.reward": s.rewards[k],
                "next.done": k + 1 == s.steps(), "next.success": s.successes[k], "images": images,
            });
            if s.env_dim() > 0 {
                row["observation.environment_state"] = serde_json::json!(s.env_state(k));
            }
            rows.push(row);
        }
    }
    serde_json::json!({"fps": fps as u32, "image_size": size, "cameras": cameras, "tasks": tasks, "episodes": episodes, "rows": rows})
}

/// Copies the folder `from` to `to`, recursively (broken copies of a dataset start here).
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}
