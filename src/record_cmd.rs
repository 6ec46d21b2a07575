//! `fowm record ...`: recording episodes on a rig into the catalog.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use anyhow::{bail, Context};

use fowm_progress::Progress;
use fowm_record::cli::{RecordArgs, RecordCommand, RigArgs};
use fowm_record::policy;
use fowm_record::policy::teleop::TELEOP_MAX_STEPS;
use fowm_record::recorder::Recorder;
use fowm_record::session::{record_session, Session, SessionError, SessionEvent};
use fowm_schemas::Source;
use fowm_sim::task::TaskSpec;

use crate::cli::Globals;
use crate::output::Table;

/// Loads a learned policy from what follows `checkpoint:` in `--policy` (a run, `RUN@STEP` or a
/// checkpoint file). Only the learner executable has one: it links the model.
pub type LearnedPolicy = dyn Fn(&str) -> anyhow::Result<Box<dyn policy::Policy>>;

/// Starts the live view `--live` asks for, with a channel per camera of `spec`, and hands it to
/// the recorder; says where it listens.
pub fn start_live(
    recorder: &mut Recorder,
    rig: &fowm_record::cli::RigArgs,
    spec: TaskSpec,
) -> anyhow::Result<()> {
    if let Some(addr) = rig.live {
        let live = fowm_record::live::LiveView::start(addr, spec.cameras())?;
        eprintln!(
            "live view at ws://{} (open it in the Foxglove app)",
            live.addr()
        );
        recorder.set_live(live);
    }
    Ok(())
}

/// `fowm record ...`; `learned` loads `checkpoint:` policies.
pub fn run(
    cli: &Globals,
    args: &RecordArgs,
    learned: Option<&LearnedPolicy>,
) -> anyhow::Result<ExitCode> {
    if let RecordCommand::Bench { seconds } = &args.command {
        return bench(cli, *seconds);
    }
    let home = cli.home()?;
    let (mut recorder, recovered) = Recorder::open(&home)
        .with_context(|| format!("opening the catalog at {}", home.catalog()))?;
    // `record recover` prints its outcomes itself; recorders report them on stderr and go on.
    if !matches!(args.command, RecordCommand::Recover) {
        for r in &recovered {
            eprintln!("{}", r.describe());
        }
    }
    let (rig_args, policy_desc, source) = match &args.command {
        RecordCommand::Bench { .. } => unreachable!("handled above"),
        RecordCommand::Recover => {
            if cli.json {
                outln!("{}", serde_json::to_string_pretty(&recovered)?);
            } else if recovered.is_empty() {
                outln!("nothing to recover");
            } else {
                for r in &recovered {
                    outln!("{}", r.describe());
                }
            }
            // A file outside the home or a failed recovery needs a person: say so in the status.
            let problems = recovered.iter().filter(|r| r.is_problem()).count();
            return Ok(if problems == 0 {
                ExitCode::SUCCESS
            } else {
                eprintln!("error: {problems} recording(s) could not be recovered (see above)");
                ExitCode::from(crate::cli::EXIT_PROBLEMS)
            });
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
        RecordCommand::Teleop { rig } => {
            if rig.lockstep {
                bail!(
                    "--lockstep is for policies: teleoperation runs at the pace of the person \
                     at the keys, in real time"
                );
            }
            start_live(
                &mut recorder,
                rig,
                TaskSpec::parse(&rig.task, &rig.variant)?,
            )?;
            return teleop(cli, &mut recorder, rig);
        }
    };
    let spec = TaskSpec::parse(&rig_args.task, &rig_args.variant)?;
    start_live(&mut recorder, rig_args, spec)?;
    let mut policy: Box<dyn policy::Policy> = match policy_desc.strip_prefix("checkpoint:") {
        // Learned policies live in the learner's crate; the recorder drives them like any other.
        Some(ck) => match learned {
            Some(load) => load(ck)?,
            None => bail!(
                "--policy checkpoint:... runs in {}",
                crate::learner::LEARNER
            ),
        },
        None => policy::parse(policy_desc, spec)?,
    };
    let mut rig = fowm_record::rig::open(rig_args, spec)?;
    let stop = crate::stop_flag()?;
    let session = Session::from_args(rig_args, source, spec.episode_steps());
    let mut line = Progress::new("record", cli.quiet > 0 || session.episodes < 2);
    let outcomes = record_session(
        &mut recorder,
        rig.as_mut(),
        policy.as_mut(),
        &session,
        &stop,
        &mut |event| {
            if let SessionEvent::Finished {
                index,
                start,
                outcome: out,
            } = event
            {
                let m = &out.meta;
                if !cli.json {
                    line.note(&format!(
                        "episode {}/{}  {}  {start:?}  {} steps  success {}  return {:.1}  {}  saved in {:.3} s",
                        index + 1,
                        session.episodes,
                        out.id,
                        m.length,
                        m.success.map_or("-".into(), |s| s.to_string()),
                        m.return_.unwrap_or(0.0),
                        m.status,
                        out.save_s
                    ));
                }
                line.update(index + 1, session.episodes, "episodes");
            }
        },
    )
    .map_err(session_failure)?;
    line.finish();
    if cli.json {
        let rows: Vec<_> = outcomes
            .iter()
            .map(|o| serde_json::json!({"id": o.id, "meta": o.meta, "aborted": o.aborted, "save_s": o.save_s}))
            .collect();
        outln!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        // Each episode's row went to stderr as it finished; here the summary.
        let ok = outcomes
            .iter()
            .filter(|o| o.meta.success == Some(true))
            .count();
        outln!(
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

fn teleop(cli: &Globals, recorder: &mut Recorder, args: &RigArgs) -> anyhow::Result<ExitCode> {
    use fowm_record::policy::teleop::{Teleop, TerminalKeys};
    let spec = TaskSpec::parse(&args.task, &args.variant)?;
    let mut rig = fowm_record::rig::open(args, spec)?;
    let keys = TerminalKeys::open().context("teleoperation needs an interactive terminal")?;
    let mut policy = Teleop::new(spec, Box::new(keys));
    recorder.set_progress(Box::new(|s| {
        eprint!(
            "\r\x1b[2K{}  {:5.1} s  step {:3}  reward {:.1}  success {}  drops {}",
            &s.id[s.id.len().saturating_sub(6)..],
            s.elapsed_s,
            s.step,
            s.reward,
            if s.success { "yes" } else { "no" },
            s.drops
        );
    }));
    // Ctrl-C reaches a raw-mode terminal as a key, not a signal: q ends the session instead.
    let never = AtomicBool::new(false);
    let session = Session::from_args(args, Source::Teleop, TELEOP_MAX_STEPS);
    let recorded = record_session(
        recorder,
        rig.as_mut(),
        &mut policy,
        &session,
        &never,
        &mut |event| match event {
            SessionEvent::Starting { index, .. } => eprint!(
                "\r\nepisode {} of at most {}: {} {}. Enter starts; then arrows x/y, w/s z, space \
                 gripper; y success, n failure, x discard, q quit\r\n",
                index + 1,
                session.episodes,
                spec.kind,
                spec.variant.as_str()
            ),
            SessionEvent::Finished { outcome: out, .. } => eprint!(
                "\r\n{}: {} steps, success {} ({}), {}\r\n",
                out.id,
                out.meta.length,
                out.meta.success.map_or("-".into(), |b| b.to_string()),
                match &out.meta.label {
                    Some(fowm_schemas::LabelProvenance::Human { .. }) => "marked by the operator",
                    _ => "by the detector",
                },
                out.aborted
                    .clone()
                    .unwrap_or_else(|| out.meta.status.to_string())
            ),
        },
    )
    .map_err(session_failure)?
    .len();
    drop(policy);
    if !cli.json {
        outln!("recorded {recorded} teleoperated episode(s)");
    }
    Ok(ExitCode::SUCCESS)
}

/// A failed session as the user reads it; a full disk says what state the arm and file are in
/// and what to run next.
/// A session's failure, with what a full disk left behind and what to do about it: the
/// episode file is named as readable only when it is still there (a file whose creation failed
/// is removed, so nothing of it is kept).
fn session_failure(e: SessionError) -> anyhow::Error {
    let full = e.source.is_disk_full();
    let file = match &e.source {
        fowm_record::error::RecordError::Episode(ep) => Some(ep.path().to_path_buf()),
        _ => None,
    };
    let e = anyhow::Error::new(e);
    if !full {
        return e;
    }
    match file {
        Some(f) if f.exists() => e.context(format!(
            "the disk is full: the arm is stopped, and the episode's file {} is readable up to \
             its last closed chunk; free some space, then run `fowm record recover`",
            f.display()
        )),
        Some(f) => e.context(format!(
            "the disk is full: the arm is stopped; the episode's file {} could not be written, \
             so nothing of that episode was kept (earlier episodes are safe); free some space \
             and record it again",
            f.display()
        )),
        None => e.context(
            "the disk is full: the arm is stopped; free some space, then run `fowm record \
             recover` to close any episode file left open",
        ),
    }
}

fn bench(cli: &Globals, seconds: f64) -> anyhow::Result<ExitCode> {
    if !seconds.is_finite() || seconds <= 0.0 {
        bail!("--seconds must be positive");
    }
    let dir = tempfile::tempdir().context("making a scratch folder")?;
    let mut rows = Vec::new();
    for capture in [false, true] {
        eprintln!(
            "recording {seconds} s of two cameras at 30 fps + state at 100 Hz ({})...",
            if capture {
                "640x480 captures"
            } else {
                "sim frames"
            }
        );
        rows.push(fowm_record::episode::bench::run(
            dir.path(),
            seconds,
            capture,
        )?);
    }
    if cli.json {
        outln!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mut t = Table::new(&[
        "input",
        "frames",
        "dropped",
        "cpu % of a core",
        "vs 50% target",
        "MB/s",
        "frame p50 ms",
        "frame p99 ms",
        "save s",
        "vs 1 s target",
    ]);
    for r in &rows {
        t.row(vec![
            r.input.clone(),
            r.frames.to_string(),
            r.dropped.to_string(),
            format!("{:.1}", r.cpu_percent),
            format!("{:.2}x", r.cpu_percent / 50.0),
            format!("{:.2}", r.mb_per_s),
            format!("{:.2}", r.frame_p50_ms),
            format!("{:.2}", r.frame_p99_ms),
            format!("{:.3}", r.save_s),
            format!("{:.3}x", r.save_s / 1.0),
        ]);
    }
    t.print();
    outln!("targets: 0 dropped, CPU <= 50% of one core, save <= 1 s (ratios below 1x meet them)");
    Ok(ExitCode::SUCCESS)
}
