//! `fowm record ...`: recording episodes on a rig into the catalog.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context};

use fowm_record::cli::{RecordArgs, RecordCommand, RigArgs};
use fowm_record::policy;
use fowm_record::recorder::{EpisodeOptions, Recorder};
use fowm_record::rig::{Rig, SimRig, SimRigConfig, Start};
use fowm_record::sim::task::TaskSpec;
use fowm_schemas::Source;

use crate::cli::Cli;
use crate::output::Table;

pub fn run(cli: &Cli, args: &RecordArgs) -> anyhow::Result<ExitCode> {
    let home = cli.home();
    let (mut recorder, recovered) = Recorder::open(&home)
        .with_context(|| format!("opening the catalog at {}", home.catalog_path().display()))?;
    for r in &recovered {
        eprintln!(
            "recovered {}: {} messages kept, {} bytes of an unfinished chunk lost; original kept as {}",
            r.path.display(),
            r.messages,
            r.bytes_lost,
            r.original.display()
        );
    }
    let (rig_args, policy_desc, source) = match &args.command {
        RecordCommand::Recover => {
            if cli.json {
                println!("{}", serde_json::to_string_pretty(&recovered)?);
            } else if recovered.is_empty() {
                println!("nothing to recover");
            }
            return Ok(ExitCode::SUCCESS);
        }
        RecordCommand::Policy {
            rig,
            policy,
            source,
        } => {
            let source: Source = source.parse()?;
            if !matches!(source, Source::Bc | Source::Rl | Source::Scripted) {
                bail!("--source for a policy is bc, rl or scripted, not {source}");
            }
            (rig, policy.as_str(), source)
        }
        RecordCommand::Explore { rig } => (rig, "explore", Source::Scripted),
    };
    let spec = TaskSpec::parse(&rig_args.task, &rig_args.variant)?;
    let mut policy = policy::parse(policy_desc, spec)?;
    let mut rig = open_rig(rig_args, spec)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // Ctrl-C finishes the episode in progress cleanly; a second one exits at once.
        ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        })
        .context("installing the Ctrl-C handler")?;
    }
    let mut outcomes = Vec::new();
    let mut table = Table::new(&[
        "episode", "id", "start", "steps", "success", "return", "status", "save s",
    ]);
    for i in 0..rig_args.episodes {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let start = if rig_args.eval {
            Start::Eval((i % 18) as usize)
        } else {
            Start::Seed(rig_args.seed + i)
        };
        let opts = EpisodeOptions {
            source,
            operator: rig_args.operator.clone(),
            start,
            seed: rig_args.seed + i,
            max_steps: rig_args.max_steps.unwrap_or_else(|| spec.episode_steps()),
            end_on_success: !rig_args.no_end_on_success,
            run: None,
            checkpoint: None,
            trial: None,
            extra: serde_json::Map::new(),
        };
        let out = recorder
            .record(rig.as_mut(), policy.as_mut(), &opts, &stop)
            .with_context(|| format!("recording episode {} of {}", i + 1, rig_args.episodes))?;
        let m = &out.meta;
        let row = vec![
            format!("{}/{}", i + 1, rig_args.episodes),
            out.id.clone(),
            format!("{start:?}"),
            m.length.to_string(),
            m.success.map_or("-".into(), |s| s.to_string()),
            format!("{:.1}", m.return_.unwrap_or(0.0)),
            m.status.to_string(),
            format!("{:.3}", out.save_s),
        ];
        if !cli.json {
            eprintln!("{}", row.join("  "));
        }
        table.row(row);
        outcomes.push(out);
    }
    if cli.json {
        let rows: Vec<_> = outcomes
            .iter()
            .map(|o| serde_json::json!({"id": o.id, "meta": o.meta, "aborted": o.aborted, "save_s": o.save_s}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        table.print();
        let ok = outcomes
            .iter()
            .filter(|o| o.meta.success == Some(true))
            .count();
        println!(
            "recorded {} episode(s) of {} {} with {}: {ok} successful; files under {}",
            outcomes.len(),
            spec.kind,
            spec.variant.as_str(),
            policy.name(),
            home.episodes_dir().display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn open_rig(args: &RigArgs, spec: TaskSpec) -> anyhow::Result<Box<dyn Rig>> {
    match args.rig.as_str() {
        "sim" => {
            if !(args.time_scale > 0.0 && args.time_scale <= 100.0) {
                bail!("--time-scale must be above 0 and at most 100");
            }
            let rig = SimRig::start(SimRigConfig {
                image_size: args.size,
                time_scale: args.time_scale,
                ..SimRigConfig::new(spec)
            })
            .context("starting the sim rig")?;
            Ok(Box::new(rig))
        }
        other if other.starts_with("xarm://") => bail!(
            "recording on a real arm ({other}) needs its cameras and their calibration, which this \
             build does not wire up yet; the xArm client itself is ready (see README)"
        ),
        other => bail!("unknown rig {other:?}: use sim or xarm://HOST"),
    }
}
