//! `fowm learn bench`: median milliseconds per update (batch and horizon of the configuration,
//! 256 × 5 at the paper's sizes) and per planning call, for the Rust learner and the project's
//! PyTorch eager implementation of the same architecture (`learn/python/bench_eager.py`) on the
//! same weights, batch, libtorch, device and thread count, in one run, with their ratio. Both
//! time compute only: one cached batch (docs/learning-algorithm.md §7). The Python side is
//! compiled into the binary, so a copied or installed `fowm` benches without a checkout.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tch::{Device, Kind, Tensor};

use crate::config::TrainConfig;
use crate::error::LearnError;
use crate::model::agent::{fuse_state, Agent};
use crate::model::losses::Batch;
use crate::model::planner::Planner;

/// The PyTorch eager side and the model it imports, written beside the saved weights at run time.
const BENCH_EAGER: &str = include_str!("../python/bench_eager.py");
const FOWM_TORCH: &str = include_str!("../python/fowm_torch.py");

/// One configuration's timings.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    /// The configuration.
    pub config: String,
    /// `faithful` (the reference's member-by-member Q ensemble) or `fused` (`model.fused_q`).
    pub variant: String,
    /// Cameras, state size, action size.
    pub shape: String,
    /// Rust, ms per update (median).
    pub update_ms: f64,
    /// PyTorch eager, ms per update (median).
    pub torch_update_ms: f64,
    /// Rust, ms per planning call (median).
    pub plan_ms: f64,
    /// PyTorch eager, ms per planning call (median).
    pub torch_plan_ms: f64,
    /// The PyTorch side's `torch.__version__`, which should name the libtorch Rust runs on.
    pub torch_version: String,
    /// Rust's achieved GFLOP/s per update (architecture FLOP count / median time).
    pub update_gflops: f64,
    /// Rust's achieved GFLOP/s per planning call.
    pub plan_gflops: f64,
}

/// The Python with torch 2.13 (the libtorch we link): `FOWM_TORCH_PYTHON`, else the venv that
/// scripts/setup links as the checkout's `.torch`.
pub fn torch_python() -> Result<PathBuf, LearnError> {
    if let Some(p) = std::env::var_os("FOWM_TORCH_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let link = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.torch");
    let missing = |why: String| {
        LearnError::Python(format!(
            "{why}: run scripts/setup, or set FOWM_TORCH_PYTHON"
        ))
    };
    let site =
        std::fs::canonicalize(&link).map_err(|e| missing(format!("{}: {e}", link.display())))?;
    let p = site.join("../../../../bin/python");
    if !p.exists() {
        return Err(missing(format!("{} not found", p.display())));
    }
    Ok(p)
}

/// The torch version `python` imports, checked against the libtorch this process runs on (the
/// comparison is only fair on the same one). Returns that version.
pub fn check_same_torch(python: &Path) -> Result<String, LearnError> {
    let out = python_output(
        python,
        &[
            "-c".as_ref(),
            "import torch; print(torch.__version__)".as_ref(),
        ],
        "importing torch",
    )?;
    let theirs = String::from_utf8_lossy(&out).trim().to_string();
    match crate::device::loaded_libtorch() {
        Some(ours) if ours.version != theirs => Err(LearnError::Python(format!(
            "{} has torch {theirs}, but fowm runs on libtorch {} ({}): the benchmark compares \
             the two on the same libtorch; pass --python with torch {}",
            python.display(),
            ours.version,
            ours.lib.display(),
            ours.version
        ))),
        _ => Ok(theirs),
    }
}

/// `python args`'s stdout, or an error naming `what` with its stderr.
fn python_output(
    python: &Path,
    args: &[&std::ffi::OsStr],
    what: &str,
) -> Result<Vec<u8>, LearnError> {
    let mut cmd = Command::new(python);
    cmd.args(args);
    // The PyTorch side runs as a PyTorch user's would: without the OpenMP settings fowm's own
    // start-up added to its environment (crate::runtime).
    for (k, _) in crate::runtime::added_env() {
        cmd.env_remove(k);
    }
    let out = cmd.output().map_err(LearnError::io(python))?;
    if !out.status.success() {
        return Err(LearnError::Python(format!(
            "{what} under {} failed: {}",
            python.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    Ok(out.stdout)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn time(n: usize, device: Device, mut f: impl FnMut()) -> f64 {
    for _ in 0..3 {
        f();
    }
    let sync = || {
        if let Device::Cuda(i) = device {
            tch::Cuda::synchronize(i as i64);
        }
    };
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        sync();
        let t = Instant::now();
        f();
        sync();
        out.push(t.elapsed().as_secs_f64() * 1e3);
    }
    median(out)
}

/// The batch shapes of the paper-size update for `cfg`: `cameras` images, a state of `state`.
fn batch(cfg: &TrainConfig, cameras: usize, state: i64, action: i64, device: Device) -> Batch {
    let (b, h, s) = (
        cfg.optim.batch_size as i64,
        cfg.optim.horizon,
        cfg.model.image_size,
    );
    let f = (Kind::Float, device);
    let img = |lead: &[i64]| {
        let mut shape = lead.to_vec();
        shape.extend([3, s, s]);
        (Tensor::rand(shape.as_slice(), f) * 255.0).round()
    };
    Batch {
        images: (0..cameras).map(|_| img(&[b])).collect(),
        state: Some(Tensor::randn([b, state], f)),
        next_images: (0..cameras).map(|_| img(&[h, b])).collect(),
        next_state: Some(Tensor::randn([h, b, state], f)),
        action: Tensor::rand([h, b, action], f) * 2.0 - 1.0,
        reward: Tensor::rand([h, b, 1], f),
        mask: Tensor::ones([h, b, 1], f),
        done: Tensor::zeros([h, b, 1], f),
        weights: Tensor::ones([b], f),
        next_ids: None,
    }
}

/// Times `config` (a built-in name or file) in Rust, faithful and fused, and with `python`'s
/// PyTorch (the faithful order): two rows against the same PyTorch timings.
pub fn bench_config(
    config: &str,
    device: Device,
    iters: usize,
    python: &Path,
) -> Result<Vec<BenchRow>, LearnError> {
    let cfg = TrainConfig::resolve(config, &[])?;
    // The paper's shapes: xArm with one camera, a 4-value state and 4 actions; state-only as
    // hopper (11 values, 3 actions).
    let (cams, state, action) = if cfg.model.use_images {
        (1, 4, 4)
    } else {
        (0, 11, 3)
    };
    tch::manual_seed(0);
    let mc = cfg.model_config(cams, Some(state), action);
    let mut agent = Agent::new(mc.clone(), cfg.agent_config(), device)?;
    let b = batch(&cfg, cams, state, action, device);
    let dir = tempfile::tempdir().map_err(LearnError::io(Path::new("a temporary directory")))?;
    let d = dir.path();
    let save = |vs: &tch::nn::VarStore, name: &str| vs.save(d.join(name));
    save(&agent.model.vars, "model.safetensors")?;
    save(&agent.model.pi_vars, "pi.safetensors")?;
    save(&agent.target.vars, "target.safetensors")?;
    let plan_image: Vec<Tensor> = b.images.iter().map(|x| x.narrow(0, 0, 1)).collect();
    let plan_state = b.state.as_ref().map(|x| x.narrow(0, 0, 1));
    let mut named: Vec<(String, Tensor)> = vec![
        ("action".into(), b.action.shallow_clone()),
        ("reward".into(), b.reward.shallow_clone()),
        ("mask".into(), b.mask.shallow_clone()),
        ("done".into(), b.done.shallow_clone()),
        ("weights".into(), b.weights.shallow_clone()),
        (
            "state".into(),
            b.state.as_ref().expect("state").shallow_clone(),
        ),
        (
            "next_state".into(),
            b.next_state.as_ref().expect("state").shallow_clone(),
        ),
    ];
    for (i, ((x, nx), px)) in b
        .images
        .iter()
        .zip(&b.next_images)
        .zip(&plan_image)
        .enumerate()
    {
        named.push((format!("image{i}"), x.shallow_clone()));
        named.push((format!("next_image{i}"), nx.shallow_clone()));
        named.push((format!("plan_image{i}"), px.shallow_clone()));
    }
    if let Some(s) = &plan_state {
        named.push(("plan_state".into(), s.shallow_clone()));
    }
    let cpu: Vec<(String, Tensor)> = named
        .into_iter()
        .map(|(n, t)| (n, t.to_device(Device::Cpu).contiguous()))
        .collect();
    Tensor::write_safetensors(&cpu, d.join("batch.safetensors"))?;
    let pc = cfg.planner;
    let l = &cfg.loss;
    let json = serde_json::json!({
        "threads": crate::runtime::ThreadSplit::current().map_or(tch::get_num_threads(), |s| s.encoder),
        "device": match device { Device::Cuda(_) => "cuda", _ => "cpu" },
        "num_q": cfg.model.num_q, "horizon": cfg.optim.horizon, "cameras": cams,
        "action_dim": action, "discount": l.discount, "rho": l.rho, "expectile": l.expectile,
        "awr_beta": l.awr_beta, "consistency_coef": l.consistency_coef,
        "reward_coef": l.reward_coef, "value_coef": l.value_coef, "iters": iters,
        "planner": {"horizon": pc.horizon, "iterations": pc.iterations, "samples": pc.samples,
            "pi_trajectories": pc.pi_trajectories(), "elites": pc.elites,
            "temperature": pc.temperature, "momentum": pc.momentum, "min_std": pc.min_std,
            "max_std": pc.max_std, "lambda": pc.lambda},
    });
    let cj = d.join("config.json");
    std::fs::write(&cj, json.to_string()).map_err(LearnError::io(&cj))?;

    // The fused agent starts from the same weights (deep copies: updates change them in place).
    let start: HashMap<String, Tensor> = agent
        .state()
        .into_iter()
        .map(|(n, t)| (n, t.copy()))
        .collect();
    let mut fused = Agent::new(mc.fused(), cfg.agent_config(), device)?;
    fused
        .load_state(&fuse_state(&start), false)
        .map_err(LearnError::Options)?;
    let mut rust = Vec::new();
    for agent in [&mut agent, &mut fused] {
        let update_ms = time(iters + iters % 2, device, || {
            agent.update(&b);
        });
        let z = tch::no_grad(|| agent.model.encode(&plan_image, plan_state.as_ref()));
        let mut planner = Planner::new(pc, cfg.loss.discount);
        let plan_ms = time(iters, device, || {
            let p = planner.plan(&agent.model, &z, true, true);
            let _ = p.action.to_device(Device::Cpu);
        });
        rust.push((update_ms, plan_ms));
    }

    let script = d.join("bench_eager.py");
    for (name, text) in [
        ("bench_eager.py", BENCH_EAGER),
        ("fowm_torch.py", FOWM_TORCH),
    ] {
        let p = d.join(name);
        std::fs::write(&p, text).map_err(LearnError::io(&p))?;
    }
    let out = python_output(
        python,
        &[script.as_os_str(), d.as_os_str()],
        "the PyTorch eager bench (learn/python/bench_eager.py)",
    )?;
    let v: serde_json::Value = serde_json::from_slice(&out).map_err(|e| {
        LearnError::Python(format!(
            "the PyTorch eager bench under {} printed no JSON ({e}): {}",
            python.display(),
            String::from_utf8_lossy(&out)
        ))
    })?;
    let get = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let torch_version = v["torch"].as_str().unwrap_or("unknown").to_string();
    let (b, h) = (cfg.optim.batch_size as i64, cfg.optim.horizon);
    let update_flop = crate::flops::update_flops(&mc, b, h);
    let plan_flop = crate::flops::plan_flops(&mc, &pc);
    Ok(["faithful", "fused"]
        .iter()
        .zip(rust)
        .map(|(variant, (update_ms, plan_ms))| BenchRow {
            config: config.to_string(),
            variant: variant.to_string(),
            shape: format!("{cams} cam, state {state}, action {action}"),
            update_ms,
            torch_update_ms: get("update_ms"),
            plan_ms,
            torch_plan_ms: get("plan_ms"),
            torch_version: torch_version.clone(),
            update_gflops: update_flop / update_ms * 1e-6,
            plan_gflops: plan_flop / plan_ms * 1e-6,
        })
        .collect())
}
