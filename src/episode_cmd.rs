//! `fowm episode ...`

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Subcommand};
use fowm_catalog::Catalog;

use crate::cli::Globals;
use crate::output::Table;

/// `fowm episode ...`
#[derive(Debug, Args)]
pub struct EpisodeArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: EpisodeCommand,
}

/// The episode subcommands.
#[derive(Debug, Subcommand)]
pub enum EpisodeCommand {
    /// Print the JSON Schema of episode metadata (the record in every episode file and the input
    /// of `fowm catalog add`).
    Schema,
    /// What an episode file holds: channels and message counts, duration, drops, and the
    /// reward/success timeline. Takes a file path or a catalogued id (or unique id prefix).
    Show {
        /// Episode id (or prefix) in the catalog, or a path to an episode file.
        episode: String,
    },
    /// A contact sheet (PNG): frames from across the episode, every camera, with time and
    /// reward under each.
    Sheet {
        /// Episode id (or prefix) in the catalog, or a path to an episode file.
        episode: String,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// Moments to show.
        #[arg(long, default_value_t = 12)]
        frames: usize,
    },
}

pub fn run(cli: &Globals, args: &EpisodeArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        EpisodeCommand::Schema => {
            let schema = fowm_schemas::episode_metadata_schema();
            outln!("{}", serde_json::to_string_pretty(&schema)?);
        }
        EpisodeCommand::Show { episode } => {
            // Everything readable is shown; a damaged or cut-off file still fails the command.
            if let Some((path, why)) = show(cli, episode)? {
                eprintln!(
                    "error: episode file {} is damaged or cut off {why}",
                    path.display()
                );
                return Ok(ExitCode::from(crate::cli::EXIT_FAILED));
            }
        }
        EpisodeCommand::Sheet {
            episode,
            out,
            frames,
        } => {
            if *frames == 0 {
                anyhow::bail!("--frames must be at least 1");
            }
            let path = episode_file(cli, episode)?;
            let n = fowm_record::episode::sheet::write_sheet(&path, out, *frames)?;
            outln!(
                "wrote {} ({n} moments of {})",
                out.display(),
                path.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The file an argument names: a path that exists, else a catalogued id.
pub fn episode_file(cli: &Globals, arg: &str) -> anyhow::Result<PathBuf> {
    let p = Path::new(arg);
    if p.is_file() {
        return Ok(p.to_path_buf());
    }
    let home = cli.home()?;
    let cat = Catalog::open(&home).with_context(|| {
        format!("{arg} is not a file, and looking it up as an episode id needs the catalog")
    })?;
    let rec = cat.get(arg)?;
    Ok(cat.resolve_path(&rec.meta.file))
}

/// Prints what the file holds; returns the file and why reading stopped early, if it did.
fn show(cli: &Globals, arg: &str) -> anyhow::Result<Option<(PathBuf, String)>> {
    let path = episode_file(cli, arg)?;
    let s = fowm_record::episode::reader::read(&path)?;
    let damaged = s.stopped.clone().map(|why| (path.clone(), why));
    if cli.json {
        outln!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(damaged);
    }
    outln!("file      {}", path.display());
    match &s.meta {
        Some(m) => {
            outln!(
                "episode   {}  {} {}  source {}  status {}",
                m.id.as_ref().map(|i| i.to_string()).unwrap_or_default(),
                m.task,
                m.variant,
                m.source,
                m.status
            );
            outln!(
                "result    success {}  return {}  {} steps at {} Hz  policy {}",
                m.success.map_or("-".into(), |b| b.to_string()),
                m.return_.map_or("-".into(), |r| format!("{r:.2}")),
                m.length,
                m.fps,
                m.policy.clone().unwrap_or_default()
            );
            let extra = |k: &str| m.extra.get(k).map(|v| v.to_string()).unwrap_or("-".into());
            outln!(
                "counters  camera drops {}  control overruns {}  envelope clamps {}",
                extra("camera_drops"),
                extra("control_overruns"),
                extra("envelope_clamps")
            );
            if let Some(why) = m.extra.get("abort_reason") {
                outln!("aborted   {why}");
            }
            if let Some(r) = m.extra.get("recovery") {
                outln!("recovered {r}");
            }
        }
        None => outln!("episode   (no metadata record)"),
    }
    outln!(
        "file      {} messages over {:.2} s; {}",
        s.messages,
        s.duration_s(),
        if s.complete {
            "finished".to_string()
        } else {
            format!(
                "not finished ({})",
                s.stopped.clone().unwrap_or("no footer".into())
            )
        }
    );
    let mut t = Table::new(&["channel", "schema", "encoding", "messages"]);
    for c in &s.channels {
        t.row(vec![
            c.topic.clone(),
            c.schema.clone(),
            c.encoding.clone(),
            c.messages.to_string(),
        ]);
    }
    t.print();
    // One character per observation: . nothing, - grasped (0.5), # success level.
    let line: String = s
        .detections
        .iter()
        .map(|d| {
            if d.success {
                '#'
            } else if d.reward > 0.0 {
                '-'
            } else {
                '.'
            }
        })
        .collect();
    outln!("reward    {line}  (. 0, - partial, # success; one per step)");
    Ok(damaged)
}
