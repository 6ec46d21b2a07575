//! `fowm sim ...`

use std::process::ExitCode;

use anyhow::Context;

use fowm_record::cli::{SimArgs, SimCommand};
use fowm_record::detect::bench::{all_specs, score, Agreement, DetectorScore};
use fowm_sim::render::{render, write_png, Camera};
use fowm_sim::task::TaskSpec;
use fowm_sim::{ControllerConfig, SimController};

use crate::cli::Globals;
use crate::output::Table;

pub fn run(cli: &Globals, args: &SimArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        SimCommand::Serve {
            host,
            port,
            rich_port,
            real_port,
            ref task,
            ref variant,
            seed,
        } => {
            let task = match task {
                Some(t) => Some((TaskSpec::parse(t, variant)?, seed)),
                None => None,
            };
            let cfg = ControllerConfig {
                task,
                command_port: port,
                rich_port: Some(rich_port),
                real_port: Some(real_port),
                ..ControllerConfig::real_ports(host)
            };
            let sim = SimController::start(cfg).with_context(|| {
                format!(
                    "cannot listen on {host} ports {port}, {rich_port}, {real_port} (ports below 1024 \
                     need root or CAP_NET_BIND_SERVICE: try --port 5020; is another controller running?)"
                )
            })?;
            let addrs = serde_json::json!({
                "command": sim.command_addr().to_string(),
                "rich_report": sim.rich_addr().map(|a| a.to_string()),
                "real_report": sim.real_addr().map(|a| a.to_string()),
                "version": fowm_sim::controller::XARM7_VERSION,
                "task": task.map(|(t, seed)| format!("{} {} seed {seed}", t.kind, t.variant.as_str())),
            });
            if cli.json {
                outln!("{addrs}");
            } else {
                outln!(
                    "simulated xArm 7 ({}) serving commands on {}, reports on {} (rich) and {} (real-time); Ctrl-C stops it",
                    fowm_sim::controller::XARM7_VERSION,
                    sim.command_addr(),
                    sim.rich_addr().map(|a| a.to_string()).unwrap_or_default(),
                    sim.real_addr().map(|a| a.to_string()).unwrap_or_default(),
                );
            }
            loop {
                std::thread::sleep(std::time::Duration::from_secs(3600));
            }
        }
        SimCommand::Render {
            ref task,
            ref variant,
            seed,
            size,
            ref out,
        } => {
            let spec = TaskSpec::parse(task, variant)?;
            let scene = spec.start(seed);
            let images: Vec<_> = Camera::for_names(spec.cameras(), size)
                .iter()
                .map(|c| render(&scene, c))
                .collect();
            write_png(out, &images).with_context(|| format!("writing {}", out.display()))?;
            if !cli.json {
                outln!(
                    "wrote {} ({} camera(s): {}) for {} {} seed {seed}",
                    out.display(),
                    images.len(),
                    spec.cameras().join(", "),
                    spec.kind,
                    spec.variant.as_str()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        SimCommand::Bench {
            calls,
            seconds,
            states,
        } => {
            let b = fowm_sim::bench::run(calls, seconds)?;
            let detectors: Vec<DetectorScore> = if states == 0 {
                Vec::new()
            } else {
                all_specs()
                    .into_iter()
                    .map(|spec| score(spec, states, 1, 224))
                    .collect()
            };
            if cli.json {
                let s = &b.streaming;
                outln!(
                    "{}",
                    serde_json::json!({
                        "render": b.render.iter().map(|r| serde_json::json!({
                            "size": r.size, "frames": r.frames, "fps": r.fps,
                        })).collect::<Vec<_>>(),
                        "latency": b.latency.iter().map(|l| serde_json::json!({
                            "call": l.call, "n": l.n, "p50_us": l.p50_us, "p99_us": l.p99_us,
                        })).collect::<Vec<_>>(),
                        "streaming": {
                            "target_hz": s.target_hz, "achieved_hz": s.achieved_hz,
                            "jitter_p50_ms": s.jitter_p50_ms, "jitter_p99_ms": s.jitter_p99_ms,
                            "overruns": s.overruns,
                        },
                        "detectors": detectors.iter().map(|d| serde_json::json!({
                            "task": d.spec.kind.to_string(),
                            "variant": d.spec.variant.as_str(),
                            "detector": d.detector,
                            "states": d.states,
                            "success": agreement_json(&d.success),
                            "grasped": d.grasped.as_ref().map(agreement_json),
                            "level_agreement": d.level_right as f64 / d.states as f64,
                        })).collect::<Vec<_>>(),
                    })
                );
                return Ok(ExitCode::SUCCESS);
            }
            for r in &b.render {
                let target = if r.size >= 224 { 200 } else { 1000 };
                outln!(
                    "render {0}x{0}: {1:.0} frames/s on one core over {2} frames (target >= {target})",
                    r.size, r.fps, r.frames
                );
            }
            let mut t = Table::new(&["call", "round trips", "p50 µs", "p99 µs"]);
            for l in &b.latency {
                t.row(vec![
                    l.call.to_string(),
                    l.n.to_string(),
                    format!("{:.0}", l.p50_us),
                    format!("{:.0}", l.p99_us),
                ]);
            }
            t.print();
            let s = &b.streaming;
            outln!(
                "servo streaming: {:.1} Hz achieved of {:.0} Hz (target 100); lateness p50 {:.3} ms, p99 {:.3} ms (target p99 <= 2 ms); {} overrun(s)",
                s.achieved_hz, s.target_hz, s.jitter_p50_ms, s.jitter_p99_ms, s.overruns
            );
            if !detectors.is_empty() {
                outln!(
                    "success detectors against the sim's ground truth, {states} random states per task and variant at 224x224 (target: precision and recall >= 0.95):"
                );
                let mut t = Table::new(&[
                    "task",
                    "variant",
                    "detector",
                    "successes",
                    "precision",
                    "recall",
                    "grasp precision",
                    "grasp recall",
                    "level right",
                ]);
                for d in &detectors {
                    let (gp, gr) = d.grasped.map_or(("-".into(), "-".into()), |g| {
                        (
                            format!("{:.3}", g.precision()),
                            format!("{:.3}", g.recall()),
                        )
                    });
                    t.row(vec![
                        d.spec.kind.to_string(),
                        d.spec.variant.as_str().to_string(),
                        d.detector.clone(),
                        d.success.positives().to_string(),
                        format!("{:.3}", d.success.precision()),
                        format!("{:.3}", d.success.recall()),
                        gp,
                        gr,
                        format!("{:.1}%", 100.0 * d.level_right as f64 / d.states as f64),
                    ]);
                }
                t.print();
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn agreement_json(a: &Agreement) -> serde_json::Value {
    serde_json::json!({
        "precision": a.precision(),
        "recall": a.recall(),
        "true_pos": a.true_pos,
        "false_pos": a.false_pos,
        "false_neg": a.false_neg,
        "true_neg": a.true_neg,
    })
}
