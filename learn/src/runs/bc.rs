//! Behaviour cloning: the model's encoders and its policy head fitted to the data's actions by
//! least squares (the log-likelihood of the unit-variance Gaussian policy the method scores its
//! actions under, up to a constant), with the configuration's optimiser and augmentation. The
//! checkpoint has the learner's format, marked as a cloned policy, so `fowm record policy
//! --policy checkpoint:DIR` and `fowm learn eval` act with its mean action.

use std::sync::atomic::{AtomicBool, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use tch::{Kind, Tensor};

use fowm_catalog::{Catalog, Run, RunKind};
use fowm_convert::Selection;

use crate::data::inputs::Layout;
use crate::data::replay::{window_batch, Prioritized};
use crate::data::trainer::step_seed;
use crate::error::LearnError;
use crate::model::optim::Adam;
use crate::runs::checkpoint::{self, CheckpointMeta, BC_MARKER};
use crate::runs::metrics::Row;
use crate::runs::pretrain::PretrainJob;
use crate::runs::scaffold::{load_buffer, new_agent, RunDir};
use fowm_progress::ProgressBar;

/// What a cloning run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BcReport {
    /// The run.
    pub run: String,
    /// Updates.
    pub steps: u64,
    /// The last logged mean squared action error.
    pub mse: f64,
    /// The checkpoint's sidecar.
    pub checkpoint: std::path::PathBuf,
    /// Transitions imitated.
    pub transitions: usize,
}

/// Clones the policy of `job`'s data for `steps` updates (the job's `resume` is not supported:
/// cloning is quick to rerun).
pub fn clone_policy(
    job: &PretrainJob,
    steps: u64,
    catalog: &mut Catalog,
    stop: &AtomicBool,
) -> Result<BcReport, LearnError> {
    let dir = RunDir::new(&job.out);
    if !checkpoint::list(&dir.checkpoints())?.is_empty() {
        return Err(LearnError::Run(format!(
            "{} already holds a run; choose another --out",
            job.out.display()
        )));
    }
    let loaded = load_buffer(
        catalog,
        &job.selection,
        &job.task,
        &job.cfg,
        &job.buffer,
        job.quiet,
    )?;
    let mut buffer = loaded.train;
    let layout = Layout::of_buffer(
        &buffer,
        job.cfg.model.use_images,
        job.cfg.model.normalize_state,
    );
    layout.normalize_states(&mut buffer.states);
    let hash = buffer.content_hash.clone().unwrap_or_default();
    let config_text = toml::to_string(&job.cfg).expect("config serialises");
    catalog.create_run(&Run {
        name: job.name.clone(),
        kind: RunKind::Bc,
        task: Some(job.task.clone()),
        config: Some(config_text.clone()),
        offline_subset: match &job.selection {
            Selection::Subset(s) => Some(s.clone()),
            Selection::Query(_) => None,
        },
        subset_hash: Some(hash),
        parent_run: None,
        created_at: String::new(),
        notes: Some(format!("behaviour cloning of {}", job.selection)),
    })?;
    catalog.set_holdout(&job.name, &loaded.holdout)?;
    std::fs::create_dir_all(&dir.root).map_err(LearnError::io(&dir.root))?;
    std::fs::write(dir.config(), &config_text).map_err(LearnError::io(&dir.config()))?;
    let mut agent = new_agent(&job.cfg, &layout, job.device)?;
    let mut params: Vec<(String, Tensor)> = agent
        .model
        .vars
        .variables()
        .into_iter()
        .filter(|(n, _)| n.starts_with("encoder."))
        .map(|(n, t)| (format!("model.{n}"), t))
        .chain(
            agent
                .model
                .pi_vars
                .variables()
                .into_iter()
                .map(|(n, t)| (format!("pi.{n}"), t)),
        )
        .collect();
    params.sort_by(|a, b| a.0.cmp(&b.0));
    let mut opt = Adam::new(params, job.cfg.optim.lr);
    let transitions = buffer.transitions();
    let data = Prioritized::new(buffer, 0.0, 0.0);
    let metrics = dir.metrics();
    let mut bar = ProgressBar::new("bc", 0, steps, job.quiet);
    let mut mse = f64::NAN;
    for step in 1..=steps {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let mut rng = ChaCha12Rng::seed_from_u64(step_seed(job.cfg.train.seed, step));
        let draw = data.draw(job.cfg.optim.batch_size, &mut rng);
        let b = window_batch(
            &data.buffer,
            &draw,
            1,
            job.cfg.replay.augment,
            job.device,
            &mut rng,
        );
        let z = agent.model.encode(&b.images, b.state.as_ref());
        let loss = (agent.model.pi(&z) - b.action.get(0))
            .square()
            .sum_dim_intlist(-1, false, Kind::Float)
            .mean(Kind::Float);
        opt.zero_grad();
        loss.backward();
        opt.step();
        if step % 50 == 0 || step == steps {
            mse = loss.double_value(&[]);
            metrics.append(&Row {
                kind: "train",
                step,
                fields: vec![("bc_mse", mse.into())],
            })?;
            bar.update(step, &format!("mse {mse:.4}"));
        }
        agent.step = step;
    }
    bar.finish();
    let mut tensors = agent.state();
    tensors.push((BC_MARKER.into(), Tensor::from_slice(&[1i64])));
    let meta = CheckpointMeta {
        format: checkpoint::FORMAT.into(),
        run: job.name.clone(),
        step: agent.step,
        trials: 0,
        layout,
        config: config_text,
        tensors: String::new(),
        content_hash: String::new(),
        saved_at: fowm_schemas::Timestamp::now().to_string(),
    };
    let (path, meta) = checkpoint::save(&dir.checkpoints(), &meta, &tensors)?;
    catalog.add_checkpoint(
        &job.name,
        meta.step,
        &path.to_string_lossy(),
        Some(&meta.content_hash),
        None,
    )?;
    Ok(BcReport {
        run: job.name.clone(),
        steps: agent.step,
        mse,
        checkpoint: path,
        transitions,
    })
}
