//! `fowm learn ...`

use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{bail, Context};

use fowm_catalog::Catalog;
use fowm_convert::{BufferOptions, Selection};
use fowm_learn::cli::{ActRigArgs, LearnArgs, LearnCommand, RunArgs};
use fowm_learn::config::TrainConfig;
use fowm_learn::runs::actor::Actor;
use fowm_learn::runs::checkpoint;
use fowm_learn::runs::diagnose;
use fowm_learn::runs::evaluate::{evaluate, EvalOptions};
use fowm_learn::runs::finetune::{FinetuneJob, FinetuneSettings, OfflineData};
use fowm_learn::runs::pretrain::{pretrain, Evaluation, PretrainJob};
use fowm_learn::{DeviceChoice, DeviceReport};
use fowm_record::cli::RigArgs;
use fowm_record::recorder::Recorder;
use fowm_sim::task::TaskSpec;

use fowm_cli::cli::Globals;
use fowm_cli::{out, outln};
use fowm_record::rig::open as open_rig;

pub fn run(cli: &Globals, args: &LearnArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        LearnCommand::Devices => devices(cli),
        LearnCommand::Pretrain {
            run: ra,
            eval_rig,
            eval_episodes,
            variant,
            rig,
            resume,
        } => {
            let (job, mut catalog) = job(cli, ra, *resume)?;
            let (cfg, task, home) = (&job.cfg, &ra.task, cli.home()?);
            let stop = fowm_cli::stop_flag()?;
            let mut eval_parts = match eval_rig {
                Some(r) => {
                    let spec = TaskSpec::parse(task, variant)?;
                    let eval_rig_args = rig_args(r, task, variant, rig);
                    let rig = open_rig(&eval_rig_args, spec)?;
                    let (mut recorder, _) = Recorder::open(&home)?;
                    fowm_cli::record_cmd::start_live(&mut recorder, &eval_rig_args, spec)?;
                    Some((recorder, rig))
                }
                None => None,
            };
            let eval = eval_parts.as_mut().map(|(recorder, rig)| Evaluation {
                recorder,
                rig: rig.as_mut(),
                episodes: eval_episodes.unwrap_or(cfg.train.eval_episodes),
            });
            if !cli.json {
                eprintln!(
                    "pretraining {} on {} ({} updates, {} config, {:?})",
                    job.name, job.selection, cfg.train.offline_steps, ra.train.config, job.device
                );
            }
            let report = pretrain(&job, &mut catalog, eval, &stop)
                .with_context(|| format!("pretraining run {}", job.name))?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                outln!(
                    "{} {}: {} updates ({} now, {:.1}/s) on {} transitions; checkpoint {}",
                    if report.stopped {
                        "stopped"
                    } else {
                        "pretrained"
                    },
                    report.run,
                    report.steps,
                    report.steps_now,
                    report.updates_per_s,
                    report.transitions,
                    report.checkpoint.display()
                );
                for (step, s) in &report.evaluations {
                    outln!(
                        "  eval at {step:>6}: {:>3.0} % ({}/{})",
                        s.success_rate,
                        s.successes,
                        s.episodes
                    );
                }
                outln!("metrics and plots in {}", ra.out.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Eval {
            run,
            checkpoint: step,
            rig,
            episodes,
            variant,
            lambda,
            act,
            device: dev,
            rig_args: ra,
        } => {
            let plan = match act.as_deref() {
                None => None,
                Some("plan") => Some(true),
                Some("policy" | "pi") => Some(false),
                Some(other) => bail!("--act {other}: expected plan or policy"),
            };
            let home = cli.home()?;
            let catalog = Catalog::open(&home)
                .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
            let path = checkpoint::lookup(&catalog, run, *step)?;
            let device = device(dev)?;
            let mut actor = Actor::from_checkpoint_acting(&path, device, *lambda, plan, true)?;
            // The actor has the weights; the run, step and λ are in the sidecar.
            let (meta, config) = checkpoint::sidecar(&path)?;
            let run_name = meta.run.clone();
            let task = catalog
                .run(&run_name)
                .ok()
                .and_then(|r| r.task)
                .context("the checkpoint's run is not in this catalog (or names no task)")?;
            let spec = TaskSpec::parse(&task, variant)?;
            let rig_name = rig;
            let eval_rig_args = rig_args(rig, &task, variant, ra);
            let mut rig = open_rig(&eval_rig_args, spec)?;
            let (mut recorder, _) = Recorder::open(&home)?;
            fowm_cli::record_cmd::start_live(&mut recorder, &eval_rig_args, spec)?;
            let stop = fowm_cli::stop_flag()?;
            let mut extra = serde_json::Map::new();
            let lam = lambda.unwrap_or(config.planner.lambda);
            extra.insert("lambda".into(), lam.into());
            let ck = format!("{run_name}@{}", meta.step);
            if !cli.json {
                eprintln!(
                    "evaluating {ck} on {rig_name} {task} {variant}, {episodes} episodes, λ {lam}"
                );
            }
            let s = evaluate(
                &mut recorder,
                rig.as_mut(),
                &mut actor,
                &EvalOptions::of_checkpoint(&run_name, &ck, *episodes, 0, extra),
                &stop,
            )?;
            // The model report on this evaluation's episodes; a report that cannot be made is
            // said, and the evaluation stands.
            let report = diagnose::report_on(&catalog, &actor, &path, Some(&s.ids));
            if cli.json {
                let mut v = serde_json::to_value(&s)?;
                if let Ok((r, _)) = &report {
                    v["report"] = serde_json::to_value(r)?;
                }
                outln!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                outln!(
                    "{ck} on {task} {variant}: {}/{} successful ({:.1} %), mean return {:.2}; \
                     episodes tagged eval, run={run_name}",
                    s.successes,
                    s.episodes,
                    s.success_rate,
                    s.mean_return
                );
                match &report {
                    Ok((r, out)) => outln!("{} ({})", r.summary(), out.join("report.md").display()),
                    Err(e) => outln!("no model report: {e}"),
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Finetune {
            from,
            scratch,
            offline_query,
            offline_subset,
            task,
            rig,
            trials,
            variant,
            config,
            set,
            device: dev,
            out,
            name,
            eval_every,
            eval_episodes,
            rig_args: ra,
            resume,
            pace,
            learn_while_acting,
        } => {
            let home = cli.home()?;
            let mut catalog = Catalog::open(&home)
                .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
            let settings = FinetuneSettings {
                name: run_name(name, out)?,
                out: out.clone(),
                variant: variant.clone(),
                device: device(dev)?,
                resume: *resume,
                buffer: BufferOptions::new(Some(home.root().join("cache/buffers"))),
                quiet: cli.json,
                trials: *trials,
                eval_every: *eval_every,
                eval_episodes: *eval_episodes,
                learn_while_acting: learn_while_acting.unwrap_or(rig.starts_with("xarm://")),
            };
            let given = match (offline_subset, offline_query) {
                (Some(s), _) => Some(Selection::Subset(s.clone())),
                (None, Some(q)) => Some(Selection::Query(q.clone())),
                (None, None) => None,
            };
            // The parent run gives defaults for the data, task and configuration.
            let job = match from {
                Some(run) => FinetuneJob::from_parent(
                    &catalog,
                    run,
                    match given {
                        _ if *scratch => OfflineData::Nothing,
                        Some(s) => OfflineData::Other(s),
                        None => OfflineData::Parent,
                    },
                    task.clone(),
                    config.as_deref(),
                    set,
                    settings,
                )
                .with_context(|| format!("finetuning from run {run}"))?,
                None => {
                    let selection = match given {
                        _ if *scratch => None,
                        Some(s) => Some(s),
                        None => {
                            bail!("give --from RUN, --offline-query, --offline-subset or --scratch")
                        }
                    };
                    let Some(task) = task.clone() else {
                        bail!("--task is needed without --from");
                    };
                    let cfg = TrainConfig::resolve(config.as_deref().unwrap_or("cpu"), set)?;
                    FinetuneJob::without_parent(selection, task, cfg, settings)
                }
            };
            let task = job.task.clone();
            if !cli.json {
                eprintln!(
                    "finetuning {} on {rig} {task} {variant}: {} trials, offline {}, evaluating \
                     every {} trials",
                    job.settings.name,
                    job.settings.trials,
                    job.selection
                        .as_ref()
                        .map_or("none (from scratch)".to_string(), |s| s.to_string()),
                    job.settings.eval_every
                );
            }
            let spec = TaskSpec::parse(&task, variant)?;
            let real = rig.starts_with("xarm://");
            let rig_args = rig_args(rig, &task, variant, ra);
            let mut rig = open_rig(&rig_args, spec)?;
            let (mut recorder, _) = Recorder::open(&home)?;
            fowm_cli::record_cmd::start_live(&mut recorder, &rig_args, spec)?;
            let stop = fowm_cli::stop_flag()?;
            let paced = *pace || (real && std::io::stdin().is_terminal());
            let open_keys =
                || -> std::io::Result<Box<dyn fowm_record::policy::teleop::KeySource>> {
                    Ok(Box::new(fowm_record::policy::teleop::TerminalKeys::open()?))
                };
            let r = fowm_learn::runs::finetune::finetune(
                &job,
                &mut catalog,
                &mut recorder,
                rig.as_mut(),
                paced.then_some(&open_keys as &fowm_learn::runs::finetune::OperatorKeys),
                &stop,
            )
            .with_context(|| format!("finetuning run {}", job.settings.name))?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!(
                    "{} {}: {} trials ({} now, {} successful in all), {} updates; checkpoint {}",
                    if r.stopped { "stopped" } else { "finetuned" },
                    r.run,
                    r.trials,
                    r.trials_now,
                    r.trial_successes,
                    r.steps,
                    r.checkpoint.display()
                );
                for (t, s) in &r.evaluations {
                    outln!(
                        "  eval after {t:>3} trials: {:>3.0} % ({}/{})",
                        s.success_rate,
                        s.successes,
                        s.episodes
                    );
                }
                outln!(
                    "metrics and plots in {}; trials: fowm catalog query \"run={}\"",
                    out.display(),
                    r.run
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Table { rows, at } => {
            let home = cli.home()?;
            let catalog = Catalog::open(&home)
                .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
            let mut parsed = Vec::new();
            for r in rows {
                let Some((label, runs)) = r.split_once('=') else {
                    bail!("--row {r}: expected LABEL=RUN[,RUN...]");
                };
                let runs: Vec<String> = runs
                    .split(',')
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty())
                    .collect();
                if runs.is_empty() {
                    bail!("--row {r}: no runs after {label}=");
                }
                parsed.push((label.to_string(), runs));
            }
            let table = fowm_learn::experiments::table::success_table(&catalog, &parsed, at)?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&table)?);
            } else {
                out!("{}", fowm_learn::experiments::table::render(&table, at));
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Reproduce {
            parts,
            tasks,
            methods,
            config,
            set,
            updates,
            seeds,
            trials,
            eval_every,
            eval_episodes,
            time_scale,
            data_scale,
            runs,
            docs,
            device: dev,
            ledger,
            report_only,
            plan,
        } => {
            use fowm_learn::experiments::ledger::{self, Ledger};
            use fowm_learn::experiments::plan::{Method, Part, Profile, ReproduceJob};
            use fowm_learn::experiments::{plan as reproduce_plan, reproduce};
            let home = cli.home()?;
            for t in tasks {
                TaskSpec::parse(t, "base")?;
            }
            if !(*time_scale > 0.0 && *time_scale <= 100.0) {
                bail!("--time-scale must be above 0 and at most 100");
            }
            if !data_scale.is_finite() || *data_scale <= 0.0 || seeds.is_empty() {
                bail!("--data-scale must be above 0 and --seeds name at least one seed");
            }
            let job = ReproduceJob {
                runs: runs.clone().unwrap_or_else(|| home.root().join("runs")),
                docs: docs.clone(),
                profile: Profile {
                    config: config.clone(),
                    set: set.clone(),
                    updates: *updates,
                    seeds: seeds.clone(),
                    trials: *trials,
                    eval_every: *eval_every,
                    eval_episodes: *eval_episodes,
                    time_scale: *time_scale,
                    data_scale: *data_scale,
                },
                parts: parts
                    .iter()
                    .map(|p| Part::parse(p))
                    .collect::<Result<_, _>>()?,
                tasks: tasks.clone(),
                methods: methods
                    .iter()
                    .map(|m| Method::parse(m))
                    .collect::<Result<_, _>>()?,
                device: device(dev)?,
                quiet: cli.json,
                home: home.clone(),
                ledger: ledger.clone(),
                restore_only: *report_only,
            };
            // The configuration and overrides must parse before hours of work start.
            TrainConfig::resolve(config, set)?;
            if *plan || (*report_only && ledger.is_none()) {
                reproduce::check_profile(&job, false)?;
                // A home the plan has not started in yet has done nothing.
                let fresh =
                    *plan && !*report_only && home.catalog_path().is_some_and(|p| !p.exists());
                let catalog =
                    if fresh {
                        None
                    } else {
                        Some(Catalog::open(&home).with_context(|| {
                            format!("opening the catalog at {}", home.catalog())
                        })?)
                    };
                if *plan {
                    let kept = ledger
                        .as_deref()
                        .map(|d| Ledger::read(d, &job.profile))
                        .transpose()?;
                    for (i, step) in reproduce_plan::plan(&job).iter().enumerate() {
                        let run = ledger::run_of(step);
                        let done = match &catalog {
                            Some(c) => reproduce::is_done(&job, c, step)?,
                            None => false,
                        };
                        let status = if done {
                            "done"
                        } else if kept.as_ref().zip(run).is_some_and(|(l, r)| l.has(r)) {
                            "kept"
                        } else if kept
                            .as_ref()
                            .zip(run)
                            .is_some_and(|(l, r)| l.has_partial(r))
                        {
                            "begun"
                        } else {
                            "to do"
                        };
                        outln!("{:>3} {:<5} {}", i + 1, status, step.describe());
                    }
                }
                if let (true, Some(catalog)) = (*report_only, &catalog) {
                    fowm_learn::experiments::results::write(&job, catalog)?;
                    outln!("wrote {}", job.docs.join("results.md").display());
                }
                return Ok(ExitCode::SUCCESS);
            }
            let stop = fowm_cli::stop_flag()?;
            let r = reproduce::reproduce(&job, &stop).context("reproducing the paper's tables")?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!(
                    "{} {} of {} steps ({} were done before, {} restored from the ledger, {} \
                     left); report in {}",
                    if r.stopped { "stopped after" } else { "ran" },
                    r.ran,
                    r.planned,
                    r.already_done,
                    r.restored,
                    r.left,
                    r.results.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Diagnose {
            target,
            lambda,
            device: dev,
        } => {
            let home = cli.home()?;
            let catalog = Catalog::open(&home)
                .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
            let (run, step) = match target.rsplit_once('@') {
                Some((r, s)) => (
                    r,
                    Some(s.parse::<u64>().with_context(|| {
                        format!("{target}: expected RUN or RUN@STEP, STEP a number of updates")
                    })?),
                ),
                None => (target.as_str(), None),
            };
            let path = checkpoint::lookup(&catalog, run, step)?;
            let (report, out) =
                diagnose::diagnose_checkpoint(&catalog, &path, device(dev)?, *lambda)?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                outln!("{}", report.summary());
                outln!("report in {}", out.join("report.md").display());
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Bc { run: ra, steps } => {
            let (job, mut catalog) = job(cli, ra, false)?;
            let stop = fowm_cli::stop_flag()?;
            let r = fowm_learn::runs::bc::clone_policy(
                &job,
                steps.unwrap_or(job.cfg.train.offline_steps),
                &mut catalog,
                &stop,
            )
            .with_context(|| format!("behaviour cloning run {}", job.name))?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!(
                    "cloned {} from {} transitions: {} updates, action mse {:.4}; use it with \
                     `fowm record policy --policy checkpoint:{}`",
                    r.run,
                    r.transitions,
                    r.steps,
                    r.mse,
                    ra.out.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Profile {
            config,
            what,
            device: dev,
            iters,
            load,
        } => {
            let device = device(dev)?;
            let p = fowm_learn::profile::profile(config, *what, device, *iters, *load)?;
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&p)?);
                return Ok(ExitCode::SUCCESS);
            }
            let what = match p.what {
                fowm_learn::profile::What::Update => "update (one cached batch)",
                fowm_learn::profile::What::Plan => "planning call",
                fowm_learn::profile::What::PretrainLoop => "pretraining-loop update",
            };
            outln!(
                "{} {what} on {device:?}, {} threads for the encoders and {} for the rest, {} busy \
                 threads beside it: median {:.2} ms over {} calls ({:.1} per second)",
                p.config,
                p.threads,
                p.head_threads,
                p.load,
                p.median_ms,
                p.calls,
                1e3 / p.median_ms
            );
            if !p.parts.is_empty() {
                let total: f64 = p.parts.iter().map(|(_, t)| t).sum();
                outln!("{:<36} {:>9} {:>7}", "part", "ms/call", "share");
                for (name, ms) in &p.parts {
                    outln!("{name:<36} {ms:>9.2} {:>6.1}%", 100.0 * ms / total);
                }
                outln!("{:<36} {total:>9.2}", "sum of parts (mean)");
            }
            outln!(
                "work {:.2} GFLOP per call (architecture count), achieved {:.1} GFLOP/s; this \
                 machine's float32 matmul peak measured in this run: {:.1} GFLOP/s ({:.0} %)",
                p.flop / 1e9,
                p.achieved_gflops(),
                p.matmul_peak_gflops,
                100.0 * p.achieved_gflops() / p.matmul_peak_gflops
            );
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Bench {
            configs,
            device: dev,
            iters,
            python,
            load,
        } => {
            let device = device(dev)?;
            let python = match python {
                Some(p) => p.clone(),
                None => fowm_learn::bench::torch_python()?,
            };
            fowm_learn::bench::check_same_torch(&python)?;
            let configs = if configs.is_empty() {
                vec![
                    "xarm-sim".to_string(),
                    "state".to_string(),
                    "cpu".to_string(),
                ]
            } else {
                configs.clone()
            };
            let _load = fowm_learn::profile::Load::spawn(*load);
            let peak = fowm_learn::flops::matmul_peak(device);
            let mut loops = Vec::new();
            let mut rows = Vec::new();
            for c in &configs {
                if !cli.json {
                    eprintln!("timing {c} on {device:?} ({} threads)...", tch_threads());
                }
                rows.extend(fowm_learn::bench::bench_config(
                    c,
                    device,
                    (*iters).max(1),
                    &python,
                )?);
                // The pretraining loop: draw, assemble and update, on synthetic episodes.
                loops.push(fowm_learn::profile::profile(
                    c,
                    fowm_learn::profile::What::PretrainLoop,
                    device,
                    (*iters).max(1),
                    0,
                )?);
            }
            if cli.json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({
                        "rows": rows, "pretrain_loop": loops, "matmul_peak_gflops": peak,
                        "load": load,
                    }))?
                );
            } else {
                outln!(
                    "{:<10} {:<9} {:<26} {:>10} {:>10} {:>7} {:>7}   {:>10} {:>10} {:>7} {:>7}",
                    "config",
                    "variant",
                    "inputs",
                    "update ms",
                    "torch ms",
                    "ratio",
                    "GFLOP/s",
                    "plan ms",
                    "torch ms",
                    "ratio",
                    "GFLOP/s"
                );
                for r in &rows {
                    outln!(
                        "{:<10} {:<9} {:<26} {:>10.2} {:>10.2} {:>6.2}x {:>7.1}   {:>10.2} {:>10.2} {:>6.2}x {:>7.1}",
                        r.config,
                        r.variant,
                        r.shape,
                        r.update_ms,
                        r.torch_update_ms,
                        r.update_ms / r.torch_update_ms,
                        r.update_gflops,
                        r.plan_ms,
                        r.torch_plan_ms,
                        r.plan_ms / r.torch_plan_ms,
                        r.plan_gflops
                    );
                }
                for p in &loops {
                    outln!(
                        "{:<10} {:<9} {:<26} {:>10.2} {:>10} {:>7} {:>7.1}   ({:.1} updates/s: replay draw, batch assembly and update)",
                        p.config,
                        "loop",
                        "pretraining loop",
                        p.median_ms,
                        "-",
                        "-",
                        p.achieved_gflops(),
                        1e3 / p.median_ms
                    );
                }
                outln!(
                    "this machine's float32 matmul peak, measured in this run: {peak:.1} GFLOP/s \
                     ({} threads{})",
                    tch_threads(),
                    if *load > 0 {
                        format!(", {load} busy threads beside every measurement")
                    } else {
                        String::new()
                    }
                );
                outln!(
                    "medians of {iters} calls after 3 warm-up calls; ratio = Rust / PyTorch eager \
                     (the reference's member-by-member order); fused = model.fused_q \
                     (targets: update <= 0.8x, plan <= 0.5x)"
                );
                if let Some(r) = rows.first() {
                    outln!(
                        "PyTorch side: torch {} ({}), {} threads, device {device:?}",
                        r.torch_version,
                        python.display(),
                        tch_threads()
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The training job `a` describes, and the catalog it runs against.
fn job(cli: &Globals, a: &RunArgs, resume: bool) -> anyhow::Result<(PretrainJob, Catalog)> {
    let cfg = TrainConfig::resolve(&a.train.config, &a.train.set)?;
    let home = cli.home()?;
    let catalog = Catalog::open(&home)
        .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
    let job = PretrainJob {
        name: run_name(&a.name, &a.out)?,
        out: a.out.clone(),
        task: a.task.clone(),
        selection: a.data.selection(),
        cfg,
        device: device(&a.train.device)?,
        resume,
        buffer: BufferOptions::new(Some(home.root().join("cache/buffers"))),
        quiet: cli.json,
    };
    Ok((job, catalog))
}

fn devices(cli: &Globals) -> anyhow::Result<ExitCode> {
    let r = DeviceReport::probe();
    if cli.json {
        outln!(
            "{}",
            serde_json::json!({
                "cuda": r.cuda, "cuda_backend": r.cuda_backend,
                "cuda_devices": r.cuda_devices, "cudnn": r.cudnn,
                "cpu_threads": r.cpu_threads, "auto_device": r.auto_device,
                "libtorch": r.libtorch.as_ref().map(|l| &l.version),
                "libtorch_lib": r.libtorch.as_ref().map(|l| l.lib.display().to_string()),
                "runtime": r.runtime,
            })
        );
    } else {
        match &r.libtorch {
            Some(l) => outln!("libtorch:     {} ({})", l.version, l.lib.display()),
            None => outln!("libtorch:     version unknown"),
        }
        outln!("cuda:         {} ({} device(s))", r.cuda, r.cuda_devices);
        outln!(
            "cuda backend: {}",
            if r.cuda_backend {
                "loaded"
            } else {
                "not loaded (CPU-only libtorch?)"
            }
        );
        outln!("cudnn:        {}", r.cudnn);
        outln!("cpu threads:  {}", r.cpu_threads);
        let rt = &r.runtime;
        match rt.threads {
            Some((enc, rest)) => {
                outln!("thread split: {enc} for the encoders, {rest} for the rest")
            }
            None => outln!("thread split: none"),
        }
        outln!(
            "allocator:    {}",
            if rt.allocator.is_empty() {
                "glibc's defaults (or the MALLOC_* variables set)".to_string()
            } else {
                rt.allocator.join(", ")
            }
        );
        outln!(
            "openmp:       {}",
            if rt.openmp.is_empty() {
                "libgomp's defaults".to_string()
            } else {
                rt.openmp.join(" ")
            }
        );
        if !rt.tuned {
            outln!("(FOWM_RUNTIME=plain: no runtime settings made)");
        }
        outln!("--device auto runs on {}", r.auto_device);
    }
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn device(s: &str) -> anyhow::Result<fowm_learn::Device> {
    let c: DeviceChoice = s.parse()?;
    Ok(c.resolve()?)
}

pub(crate) fn run_name(name: &Option<String>, out: &Path) -> anyhow::Result<String> {
    match name {
        Some(n) => Ok(n.clone()),
        None => out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty() && n != "." && n != "..")
            .with_context(|| {
                format!(
                    "name the run with --name ({} has no last component)",
                    out.display()
                )
            }),
    }
}

pub(crate) fn rig_args(rig: &str, task: &str, variant: &str, a: &ActRigArgs) -> RigArgs {
    RigArgs {
        rig: rig.to_string(),
        cameras: a.cameras.clone(),
        calibration: a.calibration.clone(),
        task: task.to_string(),
        variant: variant.to_string(),
        episodes: 1,
        seed: 0,
        eval: true,
        max_steps: None,
        no_end_on_success: false,
        operator: None,
        time_scale: a.time_scale,
        lockstep: a.lockstep,
        size: a.size,
        live: a.live,
    }
}

fn tch_threads() -> i32 {
    DeviceReport::probe().cpu_threads
}

/// A recorder policy from `checkpoint:SPEC` (a run, `RUN@STEP` or a checkpoint file): the trained
/// model planning, on the best device there is.
pub fn checkpoint_policy(spec: &str) -> anyhow::Result<Box<dyn fowm_record::policy::Policy>> {
    let path = checkpoint::resolve(spec)?;
    Ok(Box::new(Actor::from_checkpoint(
        &path,
        DeviceChoice::Auto.resolve()?,
        None,
        true,
    )?))
}
