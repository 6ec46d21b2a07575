//! The episode page: what the catalog knows, each camera's frame at the chosen control step with
//! a slider over the steps, plots of the actions, proprioception, reward and detected success
//! with a cursor at that step, the event list, and the curation forms (relabel, tags, discard)
//! with the curation log.

use maud::{html, Markup, PreEscaped};

use fowm_catalog::{CurationEntry, EpisodeRecord, DISCARDED_TAG};
use fowm_plot::{Chart, Series};
use fowm_record::episode::timeline::StepSignal;
use fowm_record::episode::Timeline;
use fowm_schemas::LabelProvenance;

use super::layout::{page, Writing};
use super::url_encode;

/// One chart of the page, drawn with a cursor line the script moves.
fn chart(
    title: &str,
    y_label: &str,
    sig: &StepSignal,
    dims: std::ops::Range<usize>,
    names: &[String],
    last_step: usize,
) -> Option<Markup> {
    if sig.values.is_empty() {
        return None;
    }
    // Every chart spans the slider's steps and has the same legend width, so the plots line up
    // and one slider position is one step on all of them.
    let mut c = Chart::new(title, "step", y_label)
        .size(560, 220)
        .legend_width(110)
        .x_range(0.0, last_step as f64);
    for d in dims {
        if sig.values.iter().all(|v| v.get(d).is_none()) {
            continue;
        }
        let pts = sig
            .steps
            .iter()
            .zip(&sig.values)
            .map(|(&k, v)| (k as f64, v.get(d).copied().unwrap_or(f64::NAN)))
            .collect();
        let name = names.get(d).cloned().unwrap_or_else(|| format!("[{d}]"));
        c = c.with(Series::new(name, pts));
    }
    let drawn = c.svg().ok()?;
    let (top, bottom) = drawn.y_pixels;
    let x = drawn.pixel_x(drawn.x_range.0);
    let cursor = format!(
        "<line class=\"cursor\" x1=\"{x}\" y1=\"{top}\" x2=\"{x}\" y2=\"{bottom}\" stroke=\"#c00\" stroke-width=\"1.5\"/></svg>"
    );
    let svg = match drawn.svg.trim_end().strip_suffix("</svg>") {
        Some(head) => format!("{head}{cursor}"),
        None => drawn.svg.clone(),
    };
    Some(html! {
        div.chart data-x0=(drawn.x_range.0) data-x1=(drawn.x_range.1)
            data-p0=(drawn.x_pixels.0) data-p1=(drawn.x_pixels.1) data-title=(title) {
            (PreEscaped(svg))
        }
    })
}

fn names(prefix: &str, n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{prefix}{i}")).collect()
}

/// The proprioception names fowm's recorder writes (docs/episode-files.md).
fn proprio_names(dim: usize) -> Vec<String> {
    let known = [
        "x (mm)",
        "y (mm)",
        "z (mm)",
        "roll",
        "pitch",
        "yaw",
        "gripper (mm)",
        "stuck",
        "command (mm)",
    ];
    (0..dim)
        .map(|i| {
            known
                .get(i)
                .map_or_else(|| format!("[{i}]"), |s| s.to_string())
        })
        .collect()
}

fn label_text(label: &Option<LabelProvenance>) -> String {
    match label {
        None => "no label provenance".into(),
        Some(LabelProvenance::Detector { name, version }) => {
            format!("by detector {name} {version}")
        }
        Some(LabelProvenance::Human { operator, at }) => {
            let who = operator.as_deref().unwrap_or("a person");
            match at {
                Some(t) => format!("by {who} at {t}"),
                None => format!("by {who}"),
            }
        }
    }
}

/// The page of `rec`, with its timeline when its file could be read (else why not).
pub fn render(
    rec: &EpisodeRecord,
    timeline: Result<&Timeline, String>,
    log: &[CurationEntry],
    write: Option<&Writing>,
) -> Markup {
    let m = &rec.meta;
    let id = m.id.as_ref().map(|i| i.to_string()).unwrap_or_default();
    let discarded = rec.tags.iter().any(|t| t == DISCARDED_TAG);
    let success = match m.success {
        Some(true) => "success",
        Some(false) => "failure",
        None => "unknown",
    };
    let body = html! {
        h1 { "Episode " span #episode-id { (id) } }
        dl.meta {
            dt { "task" } dd { (m.task) " / " (m.variant) }
            dt { "source" } dd { (m.source.as_str()) @if let Some(p) = &m.policy { " (" (p) ")" } }
            dt { "status" } dd { (m.status.as_str()) @if discarded { " · " strong { "discarded" } } }
            dt { "success" } dd #success { span #success-value { (success) } " " span.provenance #label-provenance { (label_text(&m.label)) } }
            dt { "return" } dd { @if let Some(r) = m.return_ { (format!("{r:.3}")) } @else { "—" } }
            dt { "steps" } dd { (m.length) " at " (m.fps) " Hz" }
            dt { "started" } dd { (m.started_at.to_string()) }
            @if let Some(run) = &m.run {
                dt { "run" } dd {
                    a href={ "/runs/" (url_encode(run)) } { (run) }
                    @if let Some(t) = m.trial { ", trial " (t) }
                    @if let Some(c) = &m.checkpoint { ", checkpoint " (c) }
                    " · " a href={ "/lineage/" (url_encode(&id)) } { "lineage" }
                }
            }
            dt { "tags" } dd #tags { @for t in &rec.tags { span.tag { (t) } " " } }
            dt { "subsets" } dd { @for s in &rec.subsets { a href={ "/subsets/" (url_encode(s)) } { (s) } " " } }
            dt { "file" } dd { a href={ "/files/" (m.file) } { (m.file) } }
        }
        @match timeline {
            Err(why) => p.error #timeline-error { "The episode file cannot be shown: " (why) }
            Ok(t) => (timeline_view(&id, t)),
        }
        @if let Some(w) = write {
            section.curation {
                h2 { "Curation" }
                form #relabel method="post" action={ "/episodes/" (id) "/label" } {
                    (w.token_field())
                    "Success: "
                    @for (v, text) in [("true", "success"), ("false", "failure"), ("unknown", "unknown")] {
                        label { input type="radio" name="success" value=(v) checked[text == success]; (text) } " "
                    }
                    (w.curator_field())
                    button #relabel-submit type="submit" { "Relabel" }
                }
                form #tag-form method="post" action={ "/episodes/" (id) "/tags" } {
                    (w.token_field())
                    label { "add tag " input type="text" name="add" maxlength="64"; }
                    " "
                    label { "remove tag " input type="text" name="remove" maxlength="64"; }
                    (w.curator_field())
                    button type="submit" { "Apply" }
                }
                form #discard-form method="post" action={ "/episodes/" (id) "/discard" } {
                    (w.token_field())
                    input type="hidden" name="discard" value=(if discarded { "false" } else { "true" });
                    (w.curator_field())
                    button type="submit" { @if discarded { "Restore" } @else { "Discard" } }
                }
            }
        }
        @if !log.is_empty() {
            section.log {
                h2 { "Curation log" }
                table #curation-log {
                    thead { tr { th { "when" } th { "who" } th { "what" } th { "value" } } }
                    tbody { @for e in log { tr { td { (e.at) } td { (e.curator) } td { (e.action) } td { @if let Some(v) = &e.value { (v) } } } } }
                }
            }
        }
    };
    page(&format!("Episode {id}"), write, body)
}

fn timeline_view(id: &str, t: &Timeline) -> Markup {
    let steps = t.steps();
    let start = t.start().unwrap_or(0);
    let action_dim = t.actions.values.iter().map(Vec::len).max().unwrap_or(0);
    let state_dim = t.proprio.values.iter().map(Vec::len).max().unwrap_or(0);
    let pnames = proprio_names(state_dim);
    let last = steps.saturating_sub(1);
    let reward_names = ["reward".to_string(), "success".to_string()];
    let charts: Vec<Markup> = [
        chart(
            "actions",
            "action",
            &t.actions,
            0..action_dim,
            &names("a", action_dim),
            last,
        ),
        chart(
            "position",
            "mm",
            &t.proprio,
            0..state_dim.min(3),
            &pnames,
            last,
        ),
        chart(
            "orientation",
            "rad",
            &t.proprio,
            state_dim.min(3)..state_dim.min(6),
            &pnames,
            last,
        ),
        chart(
            "gripper",
            "mm",
            &t.proprio,
            state_dim.min(6)..state_dim,
            &pnames,
            last,
        ),
        chart(
            "reward and detected success",
            "",
            &t.detections,
            0..2,
            &reward_names,
            last,
        ),
    ]
    .into_iter()
    .flatten()
    .collect();
    html! {
        section.timeline data-timeline data-steps=(steps) {
            @if let Some(why) = &t.stopped { p.warning { "The file was read up to where it stops: " (why) } }
            div.frames {
                @for c in &t.cameras {
                    figure {
                        img.frame data-camera=(c.name) data-frame-base={ "/episodes/" (id) "/frame/" (url_encode(&c.name)) "/" }
                            src={ "/episodes/" (id) "/frame/" (url_encode(&c.name)) "/0" } alt={ (c.name) " camera" };
                        figcaption { (c.name) " · " (c.times.len()) " frames" }
                    }
                }
                @if t.cameras.is_empty() { p { "This episode has no camera frames." } }
            }
            @if steps > 0 {
                div.slider {
                    label { "step " output #step-label { "0" } " of " (steps - 1)
                        input #step type="range" min="0" max=(steps - 1) value="0" step="1"; }
                }
            }
            div.charts { @for c in charts { (c) } }
            h2 { "Events" }
            table #events {
                thead { tr { th { "time (s)" } th { "event" } th { "detail" } } }
                tbody {
                    @for e in &t.events {
                        tr { td.num { (format!("{:.2}", e.time.saturating_sub(start) as f64 / 1e9)) } td { (e.event) } td { (e.detail) } }
                    }
                }
            }
        }
    }
}
