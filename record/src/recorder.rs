//! The episode recorder: runs a policy on a rig for one episode and writes it to an MCAP file and
//! the catalog. The catalog row goes in as `recording` before the first step; a clean end finishes
//! the file, syncs it, hashes it and marks the row `complete` (or `aborted`, with the reason) in
//! one transaction. The file is locked from its creation until that row is written, so other
//! processes see the episode as live. Opening a recorder first recovers every episode a crashed
//! recorder left `recording` (and only those: see [`recovery`](crate::recovery)).

use std::sync::atomic::{AtomicBool, Ordering};

use fowm_catalog::{Catalog, CatalogError, Home, IngestItem, IngestOptions};
use fowm_schemas::{EpisodeId, EpisodeMeta, EpisodeStatus, LabelProvenance, Source, Timestamp};

use crate::episode::{now_ns, EpisodeError, EpisodeWriter};
use crate::policy::{OperatorVerdict, Policy};
use crate::recovery::{self, Recovery};
use crate::rig::{Rig, Start, Transition};

pub use crate::error::RecordError;

/// How one episode is recorded.
#[derive(Debug, Clone)]
pub struct EpisodeOptions {
    /// Where the actions come from.
    pub source: Source,
    /// Who operated the rig.
    pub operator: Option<String>,
    /// Where to start.
    pub start: Start,
    /// Seed of the policy's randomness.
    pub seed: u64,
    /// Control steps before the episode ends (time limit).
    pub max_steps: u64,
    /// End as soon as the detector reports success.
    pub end_on_success: bool,
    /// Finetuning run, checkpoint and trial index the episode belongs to.
    pub run: Option<String>,
    /// See `run`.
    pub checkpoint: Option<String>,
    /// See `run`.
    pub trial: Option<u32>,
    /// Free-form metadata additions.
    pub extra: serde_json::Map<String, serde_json::Value>,
    /// The episode's id; `None` (the default) generates a fresh one. A plan that records the
    /// same episodes again elsewhere names them with [`EpisodeId::derived`]; an id the catalog
    /// already holds is refused.
    pub id: Option<EpisodeId>,
}

impl EpisodeOptions {
    /// An episode of `source` from the seeded start `seed` (the policy seeded the same), ending
    /// at success or after `max_steps`; no operator, run or extra metadata.
    pub fn seeded(source: Source, seed: u64, max_steps: u64) -> Self {
        EpisodeOptions {
            source,
            operator: None,
            start: Start::Seed(seed),
            seed,
            max_steps,
            end_on_success: true,
            run: None,
            checkpoint: None,
            trial: None,
            extra: serde_json::Map::new(),
            id: None,
        }
    }
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeOutcome {
    /// Its id.
    pub id: String,
    /// Its metadata as catalogued.
    pub meta: EpisodeMeta,
    /// Why it stopped early, if it did.
    pub aborted: Option<String>,
    /// Seconds spent finishing the file (metadata, summary, fsync, hash, catalog).
    pub save_s: f64,
    /// The operator asked to stop recording altogether.
    pub quit: bool,
}

/// The live state of an episode, for a status line.
#[derive(Debug, Clone, PartialEq)]
pub struct StepStatus {
    /// The episode's id.
    pub id: String,
    /// Steps taken.
    pub step: u64,
    /// Seconds since the episode started.
    pub elapsed_s: f64,
    /// The detector's latest reward level.
    pub reward: f32,
    /// The detector's latest success verdict.
    pub success: bool,
    /// Camera frames dropped so far.
    pub drops: u64,
}

/// Called after every step with the episode's state.
pub type Progress = Box<dyn FnMut(&StepStatus) + Send>;

/// Records episodes into a catalog home.
pub struct Recorder {
    catalog: Catalog,
    home: Home,
    progress: Option<Progress>,
    live: Option<std::sync::Arc<crate::live::LiveView>>,
    acting_lock: Option<std::path::PathBuf>,
}

impl Recorder {
    /// Opens (creating if needed) the catalog at `home` and recovers what a crash left behind;
    /// returns the recorder and what the recovery sweep did with each `recording` row.
    pub fn open(home: &Home) -> Result<(Self, Vec<Recovery>), RecordError> {
        // A lab catalog on PostgreSQL must exist already; a home's own file is made on first use.
        let catalog = if home.catalog_path().is_none_or(|p| p.exists()) {
            Catalog::open(home)?
        } else {
            Catalog::create(home)?
        };
        let mut r = Recorder {
            catalog,
            home: home.clone(),
            progress: None,
            live: None,
            acting_lock: crate::acting::lock_path(),
        };
        let recovered = r.recover()?;
        Ok((r, recovered))
    }

    /// Publishes every episode recorded from now on to `live` as it is written.
    pub fn set_live(&mut self, live: std::sync::Arc<crate::live::LiveView>) {
        self.live = Some(live);
    }

    /// Where a paced episode takes its claim on the machine ([`crate::acting`]); `None`: no
    /// claim. Defaults to [`crate::acting::lock_path`].
    pub fn set_acting_lock(&mut self, path: Option<std::path::PathBuf>) {
        self.acting_lock = path;
    }

    /// The catalog.
    pub fn catalog(&self) -> &Catalog {
        &self.catalog
    }

    /// The catalog, for changes beside recording (tagging what was recorded).
    pub fn catalog_mut(&mut self) -> &mut Catalog {
        &mut self.catalog
    }

    /// Calls `f` after every step (a live status line).
    pub fn set_progress(&mut self, f: Progress) {
        self.progress = Some(f);
    }

    /// Recovers every episode still marked `recording` whose recorder is gone (see
    /// [`recovery`](crate::recovery)); live recordings and files outside the home are left alone.
    pub fn recover(&mut self) -> Result<Vec<Recovery>, RecordError> {
        recovery::sweep(&mut self.catalog, &self.home)
    }

    /// Records one episode of `policy` on `rig`. `stop` ends it early and cleanly (Ctrl-C).
    /// A rig failure mid-episode (robot error, lost camera) stops the arm and ends the episode as
    /// `aborted` with the reason; its file stays valid.
    pub fn record(
        &mut self,
        rig: &mut dyn Rig,
        policy: &mut dyn Policy,
        opts: &EpisodeOptions,
        stop: &AtomicBool,
    ) -> Result<EpisodeOutcome, RecordError> {
        let spec = rig.spec();
        let id = opts.id.clone().unwrap_or_else(EpisodeId::generate);
        match self.catalog.get(id.as_str()) {
            Err(CatalogError::NoSuchEpisode(_)) => {}
            Err(e) => return Err(e.into()),
            Ok(_) => return Err(RecordError::IdTaken(id.to_string())),
        }
        let file = format!("{id}.mcap");
        let path = self.home.episodes_dir().join(&file);
        policy.reset(opts.seed);
        let mut extra = opts.extra.clone();
        if let Start::Eval(i) = opts.start {
            extra.insert("eval_start".into(), i.into());
        }
        let mut meta = EpisodeMeta {
            id: Some(id.clone()),
            robot: Some(rig.robot()),
            cameras: rig.cameras(),
            operator: opts.operator.clone(),
            policy: Some(policy.name()),
            checkpoint: opts.checkpoint.clone(),
            run: opts.run.clone(),
            trial: opts.trial,
            seed: Some(match opts.start {
                Start::Seed(s) => s,
                Start::Eval(_) => opts.seed,
            }),
            extra,
            ..EpisodeMeta::new(
                spec.kind.to_string(),
                opts.source,
                spec.variant.as_str(),
                rig.fps(),
                file.clone(),
            )
        };
        let config = serde_json::json!({
            "task": spec.kind.to_string(), "variant": spec.variant.as_str(),
            "action_dim": spec.action_dim(), "cameras": spec.cameras(),
            "fps": rig.fps(), "max_steps": opts.max_steps, "end_on_success": opts.end_on_success,
            "policy": policy.name(),
        });
        // The file exists, locked, before its row says `recording`: a recovery sweep in another
        // process that finds the row always finds the lock, and leaves the episode alone.
        let mut w =
            EpisodeWriter::create_live(&path, &meta, &meta.cameras, &config, self.live.as_deref())?;
        self.catalog.add(
            vec![IngestItem {
                origin: format!("recorder ({file})"),
                meta: meta.clone(),
            }],
            &IngestOptions::default(),
        )?;
        let mut run = Run {
            id: id.to_string(),
            started: Some(std::time::Instant::now()),
            progress: self.progress.take(),
            ..Run::default()
        };
        // A paced episode claims the machine for its length: pretraining elsewhere on it waits.
        let claim = rig
            .paced()
            .then(|| crate::acting::ActingClaim::take(self.acting_lock.as_deref()));
        let result = run.steps(&mut w, rig, policy, opts, stop);
        drop(claim);
        self.progress = run.progress.take();
        let aborted = match result {
            Ok(reason) => reason,
            Err(StepError::Episode(e)) => {
                // The file cannot be written (a full disk): stop the arm and say so. What was
                // flushed stays readable, and the row stays `recording`, so `fowm record
                // recover` salvages it once there is room again.
                rig.stop();
                return Err(e.into());
            }
            Err(StepError::Failed(reason)) => {
                rig.stop();
                Some(reason)
            }
        };
        let t = now_ns();
        if let Some(mark) = run.operator_mark {
            let what = if mark { "success" } else { "failure" };
            w.event("label", &format!("operator marked {what}"), t)?;
            run.success = mark;
        }
        match &aborted {
            Some(why) => w.event("abort", why, t)?,
            None => w.event("end", if run.success { "success" } else { "time limit" }, t)?,
        }
        let save = std::time::Instant::now();
        meta.ended_at = Some(Timestamp::now());
        meta.length = run.steps;
        meta.return_ = Some(run.return_);
        meta.success = Some(run.success);
        meta.label = if run.operator_mark.is_some() {
            Some(LabelProvenance::Human {
                operator: opts.operator.clone(),
                at: None,
            })
        } else {
            run.detector
                .map(|(name, version)| LabelProvenance::Detector {
                    name: name.to_string(),
                    version: version.to_string(),
                })
        };
        meta.status = if aborted.is_some() {
            EpisodeStatus::Aborted
        } else {
            EpisodeStatus::Complete
        };
        if let Some(why) = &aborted {
            meta.extra.insert("abort_reason".into(), why.clone().into());
        }
        meta.extra
            .insert("control_overruns".into(), run.overruns.into());
        meta.extra
            .insert("envelope_clamps".into(), run.clamps.into());
        // What a person at the rig should hear about, beside what the metadata keeps.
        let camera_drops = rig.camera_drops();
        for (camera, n) in camera_drops.iter().filter(|(_, n)| *n > 0) {
            log::warn!("episode {id}: camera {camera} dropped {n} frame(s)");
        }
        if run.overruns > 0 {
            log::warn!(
                "episode {id}: {} of {} control steps overran their slot",
                run.overruns,
                meta.length
            );
        }
        if let Some(why) = &aborted {
            log::warn!("episode {id} aborted: {why}");
        }
        let drops: serde_json::Map<String, serde_json::Value> = camera_drops
            .into_iter()
            .map(|(c, n)| (c, n.into()))
            .collect();
        meta.extra.insert("camera_drops".into(), drops.into());
        // The lock is held until the row says how the episode ended.
        let (_, lock) = w.finish_locked(&meta)?;
        let report = self.catalog.add(
            vec![IngestItem {
                origin: format!("recorder ({file})"),
                meta: meta.clone(),
            }],
            &IngestOptions::default(),
        )?;
        drop(lock);
        if run.discarded {
            self.catalog
                .tag(&report.ids, &["discarded".to_string()], &[])?;
        }
        let rec = self.catalog.get(&report.ids[0])?;
        Ok(EpisodeOutcome {
            id: report.ids[0].clone(),
            meta: rec.meta,
            aborted,
            save_s: save.elapsed().as_secs_f64(),
            quit: run.quit,
        })
    }
}

/// Why the step loop stopped early.
enum StepError {
    /// The file could not be written: the recording itself failed.
    Episode(EpisodeError),
    /// The rig or policy failed: the episode is aborted, the file kept.
    Failed(String),
}

impl From<EpisodeError> for StepError {
    fn from(e: EpisodeError) -> Self {
        StepError::Episode(e)
    }
}

#[derive(Default)]
struct Run {
    id: String,
    started: Option<std::time::Instant>,
    progress: Option<Progress>,
    operator_mark: Option<bool>,
    discarded: bool,
    quit: bool,
    steps: u64,
    return_: f64,
    success: bool,
    overruns: u64,
    clamps: u64,
    detector: Option<(&'static str, u32)>,
    calibrated: bool,
}

impl Run {
    fn observe(
        &mut self,
        w: &mut EpisodeWriter,
        step: u64,
        t: &Transition,
    ) -> Result<(), EpisodeError> {
        let now = now_ns();
        let obs = &t.observation;
        for v in &obs.views {
            if !self.calibrated {
                w.calibration(&v.name, &v.color.intrinsics, now)?;
            }
            w.image(&v.color, now)?;
        }
        self.calibrated = true;
        w.proprio(step, &obs.proprio, now)?;
        w.detection(step, &t.detection, now)?;
        if let Some(e) = &obs.environment {
            w.environment(step, e.names, &e.values, e.detector, e.version, now)?;
        }
        self.detector = Some((t.detection.detector, t.detection.version));
        self.success = t.detection.success;
        Ok(())
    }

    fn reports(&mut self, w: &mut EpisodeWriter, rig: &mut dyn Rig) -> Result<(), EpisodeError> {
        for (r, at) in rig.drain_reports() {
            w.state(&r, at)?;
        }
        Ok(())
    }

    /// Runs the episode; `Ok(Some(reason))` when stopped by the operator.
    fn steps(
        &mut self,
        w: &mut EpisodeWriter,
        rig: &mut dyn Rig,
        policy: &mut dyn Policy,
        opts: &EpisodeOptions,
        stop: &AtomicBool,
    ) -> Result<Option<String>, StepError> {
        let mut t = rig
            .reset(opts.start)
            .map_err(|e| StepError::Failed(format!("reset: {e}")))?;
        w.event("start", &format!("{:?}", opts.start), now_ns())?;
        self.observe(w, 0, &t)?;
        while self.steps < opts.max_steps {
            if opts.end_on_success && t.detection.success {
                break;
            }
            if stop.load(Ordering::SeqCst) {
                return Ok(Some("interrupted by the operator".into()));
            }
            let a = policy
                .act(&t.observation)
                .map_err(|e| StepError::Failed(format!("policy: {e}")))?;
            match policy.verdict() {
                Some(OperatorVerdict::Success) => {
                    self.operator_mark = Some(true);
                    return Ok(None);
                }
                Some(OperatorVerdict::Failure) => {
                    self.operator_mark = Some(false);
                    return Ok(None);
                }
                Some(OperatorVerdict::Discard) => {
                    self.discarded = true;
                    return Ok(Some("discarded by the operator".into()));
                }
                Some(OperatorVerdict::Quit) => {
                    self.quit = true;
                    return Ok(Some("the operator quit".into()));
                }
                None => {}
            }
            let sent = now_ns();
            let next = rig.step(&a);
            self.reports(w, rig)?;
            let next = next.map_err(|e| StepError::Failed(e.to_string()))?;
            w.action(self.steps, &a, next.clamped, next.overrun, sent)?;
            self.steps += 1;
            self.overruns += u64::from(next.overrun);
            self.clamps += u64::from(next.clamped);
            self.return_ += next.detection.reward as f64;
            self.observe(w, self.steps, &next)?;
            if let Some(p) = self.progress.as_mut() {
                p(&StepStatus {
                    id: self.id.clone(),
                    step: self.steps,
                    elapsed_s: self.started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
                    reward: next.detection.reward,
                    success: next.detection.success,
                    drops: rig.dropped_frames(),
                });
            }
            t = next;
        }
        Ok(None)
    }
}
