//! The reproduction's ledger: what each finished run of the plan left behind that later steps
//! and the results page read — its catalog record and held-out split, its episodes' metadata
//! (the evaluations the tables count), its model reports, and for a pretraining run the final
//! checkpoint its finetuning runs start from — as small files in a folder kept with the code
//! (`results/ledger/` in this repository).
//!
//! The plan is longer than any one session on a 2-core machine, and a session's machine keeps
//! nothing: each one starts from a fresh clone. So `fowm learn reproduce --ledger DIR` writes a
//! run into the ledger as soon as it finishes, and a later call in a fresh home records the
//! episodes again (same seeds, same derived ids), then takes every run the ledger holds from it
//! instead of training it again. A restored run says so in its catalog notes; its episodes are
//! catalogued without their files (those stay in the home that recorded them, and `catalog
//! verify` lists them as missing). A pretraining run is only restored onto the same data: the
//! home's subset must hold the same episodes (ids, lengths, returns, successes) as the one it
//! trained on, or the restore is refused and names the first difference. See docs/results.md.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use fowm_catalog::{Catalog, Holdout, IngestItem, IngestOptions, MissingFiles, Run, RunKind};
use fowm_schemas::EpisodeMeta;

use crate::error::LearnError;
use crate::experiments::plan::{Profile, Step};
use crate::experiments::reproduce::same_settings;
use crate::runs::checkpoint;

/// The ledger's format tag.
pub const FORMAT: &str = "fowm-ledger/1";

/// A ledger folder.
#[derive(Debug, Clone)]
pub struct Ledger {
    dir: PathBuf,
}

/// One run's entry (`runs/NAME/run.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunEntry {
    format: String,
    run: Run,
    holdout: Option<HeldOut>,
    /// The sidecar of the carried checkpoint, in `checkpoint/` (pretraining runs).
    checkpoint: Option<String>,
    /// The offline data it trained on, episode by episode (pretraining runs).
    data: Option<Vec<Member>>,
    /// A pretraining run a stop cut short: `checkpoint` is where it got to, and the plan
    /// resumes it from there.
    #[serde(default)]
    partial: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct HeldOut {
    share: f64,
    episodes: Vec<String>,
}

/// What identifies a recorded episode across homes: its derived id and what the sim gave it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Member {
    id: String,
    length: u64,
    #[serde(rename = "return")]
    return_: Option<f64>,
    success: Option<bool>,
}

/// One episode's line in `runs/NAME/episodes.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EpisodeLine {
    meta: EpisodeMeta,
    tags: Vec<String>,
}

/// The run a step makes, if it makes one.
pub fn run_of(step: &Step) -> Option<&str> {
    match step {
        Step::Pretrain { name, .. } | Step::Finetune { name, .. } => Some(name),
        _ => None,
    }
}

impl Ledger {
    /// The ledger in `dir` for `profile`: created when new; refused when it was kept with other
    /// settings (seeds aside), since its runs would mix into tables with another budget.
    pub fn open(dir: &Path, profile: &Profile) -> Result<Ledger, LearnError> {
        std::fs::create_dir_all(dir.join("runs")).map_err(LearnError::io(dir))?;
        Self::check(dir, profile, true)
    }

    /// The ledger in `dir` as it stands, written to nothing (for `--plan`); refused, as by
    /// [`Ledger::open`], when it was kept with other settings.
    pub fn read(dir: &Path, profile: &Profile) -> Result<Ledger, LearnError> {
        Self::check(dir, profile, false)
    }

    fn check(dir: &Path, profile: &Profile, record: bool) -> Result<Ledger, LearnError> {
        same_settings(&dir.join("profile.json"), profile, record, |d| {
            format!(
                "the ledger {} was kept with other settings ({d}); pass the same settings, or \
                 use another --ledger",
                dir.display()
            )
        })?;
        Ok(Ledger {
            dir: dir.to_path_buf(),
        })
    }

    /// The ledger's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn run_dir(&self, run: &str) -> PathBuf {
        self.dir.join("runs").join(run)
    }

    /// Whether the ledger holds `run` finished.
    pub fn has(&self, run: &str) -> bool {
        self.entry(run).is_ok_and(|e| e.is_some_and(|e| !e.partial))
    }

    /// Whether the ledger holds `run` cut short (a pretraining run to resume).
    pub fn has_partial(&self, run: &str) -> bool {
        self.entry(run).is_ok_and(|e| e.is_some_and(|e| e.partial))
    }

    fn entry(&self, run: &str) -> Result<Option<RunEntry>, LearnError> {
        let path = self.run_dir(run).join("run.json");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(LearnError::io(&path)(e)),
        };
        let entry: RunEntry = serde_json::from_str(&text).map_err(|e| {
            LearnError::Run(format!("{} is not a ledger entry: {e}", path.display()))
        })?;
        if entry.format != FORMAT {
            return Err(LearnError::Run(format!(
                "{}: format {:?}, this fowm reads {FORMAT:?}",
                path.display(),
                entry.format
            )));
        }
        if entry.run.name != run {
            return Err(LearnError::Run(format!(
                "{} describes run {}, not {run}",
                path.display(),
                entry.run.name
            )));
        }
        Ok(Some(entry))
    }

    /// Writes the run `run` (whose files are in `run_dir`) into the ledger, replacing any entry
    /// it had: finished, or (`partial`, pretraining runs) cut short at its latest checkpoint.
    /// The entry appears whole or not at all (written aside, then renamed).
    pub fn keep(
        &self,
        catalog: &Catalog,
        run: &str,
        run_dir: &Path,
        partial: bool,
    ) -> Result<(), LearnError> {
        let r = catalog.run(run)?;
        if partial && r.kind != RunKind::Pretrain {
            return Err(LearnError::Run(format!(
                "run {run} is a {} run: only pretraining resumes from a ledger",
                r.kind
            )));
        }
        let tmp = self.dir.join("runs").join(format!(".{run}.tmp"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(LearnError::io(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(LearnError::io(&tmp))?;
        let mut lines = String::new();
        let q = fowm_catalog::Query::parse(&format!("run={run}"))?;
        for id in catalog.query_ids(&q)? {
            let rec = catalog.get(&id)?;
            let line = EpisodeLine {
                meta: rec.meta,
                tags: rec.tags,
            };
            lines.push_str(&serde_json::to_string(&line).expect("json"));
            lines.push('\n');
        }
        write(&tmp.join("episodes.jsonl"), lines.as_bytes())?;
        copy_reports(&run_dir.join("reports"), &tmp.join("reports"))?;
        let (checkpoint, data) = if r.kind == RunKind::Pretrain {
            let (_, side) = checkpoint::list(&run_dir.join("checkpoints"))?
                .pop()
                .ok_or_else(|| LearnError::Run(format!("run {run} has no checkpoint to keep")))?;
            let (meta, _) = checkpoint::sidecar(&side)?;
            let to = tmp.join("checkpoint");
            std::fs::create_dir_all(&to).map_err(LearnError::io(&to))?;
            let from = side.parent().unwrap_or(Path::new("."));
            let side_name = file_name(&side);
            copy(&side, &to.join(&side_name))?;
            copy(&from.join(&meta.tensors), &to.join(&meta.tensors))?;
            let subset = r.offline_subset.as_deref().ok_or_else(|| {
                LearnError::Run(format!("run {run} names no offline subset to keep"))
            })?;
            (Some(side_name), Some(members(catalog, subset)?))
        } else {
            (None, None)
        };
        let entry = RunEntry {
            format: FORMAT.into(),
            holdout: catalog.holdout(run)?.map(|h| HeldOut {
                share: h.share,
                episodes: h.episodes,
            }),
            run: r,
            checkpoint,
            data,
            partial,
        };
        let text = serde_json::to_string_pretty(&entry).expect("json") + "\n";
        write(&tmp.join("run.json"), text.as_bytes())?;
        let dest = self.run_dir(run);
        if dest.exists() {
            std::fs::remove_dir_all(&dest).map_err(LearnError::io(&dest))?;
        }
        std::fs::rename(&tmp, &dest).map_err(LearnError::io(&dest))
    }

    /// Restores `run` from the ledger into the catalog and `run_dir`: its record (its parent and
    /// offline subset must be here already, as the plan's order makes them), held-out split,
    /// episodes' metadata, model reports and carried checkpoint. A partial run is then resumed
    /// by the plan from that checkpoint. `replaced` is where this home's own unfinished run of
    /// that name was moved aside, if it had one; the restored record's notes say so.
    pub fn restore(
        &self,
        catalog: &mut Catalog,
        run: &str,
        run_dir: &Path,
        replaced: Option<&Path>,
    ) -> Result<(), LearnError> {
        let dir = self.run_dir(run);
        let entry = self
            .entry(run)?
            .ok_or_else(|| LearnError::Run(format!("the ledger holds no run {run}")))?;
        if let Some(p) = &entry.run.parent_run {
            catalog.run(p)?;
        }
        // The data must be the episodes the run trained on, recorded again here.
        if let (Some(want), Some(subset)) = (&entry.data, &entry.run.offline_subset) {
            let have = members(catalog, subset)?;
            if let Some(why) = difference(want, &have) {
                return Err(LearnError::Data(format!(
                    "the ledger's run {run} trained on other episodes than subset {subset} holds \
                     here ({why}); it cannot be restored onto this data"
                )));
            }
        }
        let mut record = entry.run.clone();
        let note = format!(
            "restored from the ledger {}: {} in another home, created there at {}{}",
            self.dir.display(),
            if entry.partial {
                "trained in part (resumed here)"
            } else {
                "trained"
            },
            entry.run.created_at,
            entry
                .run
                .subset_hash
                .as_deref()
                .map(|h| format!(", where its subset's files hashed to {h}"))
                .unwrap_or_default()
        );
        let note = match replaced {
            Some(p) => format!(
                "{note}; it replaced this home's unfinished run of the same name, whose files \
                 are kept in {}",
                p.display()
            ),
            None => note,
        };
        record.notes = Some(match &entry.run.notes {
            Some(n) => format!("{n}; {note}"),
            None => note,
        });
        // The subset's hash is over its files, which differ from home to home (their timestamps);
        // the members were compared above, so the run is bound to this home's hash.
        record.subset_hash = None;
        catalog.create_run(&record)?;
        if let Some(h) = &entry.holdout {
            catalog.set_holdout(
                run,
                &Holdout {
                    share: h.share,
                    episodes: h.episodes.clone(),
                },
            )?;
        }
        if let Some(side) = &entry.checkpoint {
            let from = dir.join("checkpoint");
            let to = run_dir.join("checkpoints");
            std::fs::create_dir_all(&to).map_err(LearnError::io(&to))?;
            let (meta, _) = checkpoint::sidecar(&from.join(side))?;
            copy(&from.join(&meta.tensors), &to.join(&meta.tensors))?;
            copy(&from.join(side), &to.join(side))?;
            // Loading checks the tensors against the sidecar's hash.
            checkpoint::load(&to.join(side))?;
            catalog.add_checkpoint(
                run,
                meta.step,
                &to.join(side).to_string_lossy(),
                Some(&meta.content_hash),
                None,
            )?;
        }
        let path = dir.join("episodes.jsonl");
        let text = std::fs::read_to_string(&path).map_err(LearnError::io(&path))?;
        let mut items = Vec::new();
        let mut tags = Vec::new();
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let e: EpisodeLine = serde_json::from_str(line).map_err(|e| {
                LearnError::Run(format!(
                    "{}:{}: not an episode line: {e}",
                    path.display(),
                    i + 1
                ))
            })?;
            tags.push(e.tags);
            items.push(IngestItem {
                origin: format!("{}:{}", path.display(), i + 1),
                meta: e.meta,
            });
        }
        let added = catalog.add(
            items,
            &IngestOptions {
                missing: MissingFiles::Allow,
                ..IngestOptions::default()
            },
        )?;
        for (id, t) in added.ids.iter().zip(tags) {
            if !t.is_empty() {
                catalog.tag(std::slice::from_ref(id), &t, &[])?;
            }
        }
        copy_reports(&dir.join("reports"), &run_dir.join("reports"))
    }
}

/// A subset's members as the ledger identifies them.
fn members(catalog: &Catalog, subset: &str) -> Result<Vec<Member>, LearnError> {
    let detail = catalog.subset(subset)?;
    detail
        .members
        .iter()
        .map(|id| {
            let m = catalog.get(id)?.meta;
            Ok(Member {
                id: id.clone(),
                length: m.length,
                return_: m.return_,
                success: m.success,
            })
        })
        .collect()
}

/// Where `have` first differs from `want`, if anywhere. Returns are compared to 1e-6: the sim is
/// deterministic, so the same seeds give the same episodes.
fn difference(want: &[Member], have: &[Member]) -> Option<String> {
    if want.len() != have.len() {
        return Some(format!(
            "{} episodes there, {} here",
            want.len(),
            have.len()
        ));
    }
    for (w, h) in want.iter().zip(have) {
        let same_return = match (w.return_, h.return_) {
            (Some(a), Some(b)) => (a - b).abs() <= 1e-6 * a.abs().max(1.0),
            (a, b) => a.is_none() && b.is_none(),
        };
        if w.id != h.id || w.length != h.length || w.success != h.success || !same_return {
            return Some(format!(
                "there {} ({} steps, return {:?}, success {:?}), here {} ({} steps, return {:?}, \
                 success {:?})",
                w.id, w.length, w.return_, w.success, h.id, h.length, h.return_, h.success
            ));
        }
    }
    None
}

/// Copies each report's `report.json` and `report.md` (not its plots: the page reads the JSON,
/// and the plots are redrawn by `fowm learn diagnose`).
fn copy_reports(from: &Path, to: &Path) -> Result<(), LearnError> {
    let rd = match std::fs::read_dir(from) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(LearnError::io(from)(e)),
    };
    for e in rd {
        let e = e.map_err(LearnError::io(from))?;
        if !e.path().is_dir() {
            continue;
        }
        let dest = to.join(e.file_name());
        std::fs::create_dir_all(&dest).map_err(LearnError::io(&dest))?;
        for f in ["report.json", "report.md"] {
            let src = e.path().join(f);
            if src.is_file() {
                copy(&src, &dest.join(f))?;
            }
        }
    }
    Ok(())
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn copy(from: &Path, to: &Path) -> Result<(), LearnError> {
    std::fs::copy(from, to).map_err(LearnError::io(from))?;
    Ok(())
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    std::fs::write(path, bytes).map_err(LearnError::io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(id: &str, ret: f64) -> Member {
        Member {
            id: id.into(),
            length: 50,
            return_: Some(ret),
            success: Some(ret > 10.0),
        }
    }

    #[test]
    fn data_is_the_same_only_when_every_episode_is() {
        let want = vec![m("a", 3.0), m("b", 12.5)];
        assert_eq!(difference(&want, &want.clone()), None);
        assert!(difference(&want, &want[..1])
            .unwrap()
            .contains("2 episodes there, 1 here"));
        let other = vec![m("a", 3.0), m("b", 12.25)];
        let why = difference(&want, &other).unwrap();
        assert!(
            why.contains("return Some(12.5)") && why.contains("Some(12.25)"),
            "{why}"
        );
        let renamed = vec![m("a", 3.0), m("c", 12.5)];
        assert!(difference(&want, &renamed).is_some());
    }

    #[test]
    fn a_ledger_kept_with_other_settings_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = Profile::cpu();
        Ledger::open(dir.path(), &p).unwrap();
        let more_seeds = Profile {
            seeds: vec![1, 2, 3, 4],
            ..p.clone()
        };
        Ledger::open(dir.path(), &more_seeds).expect("seeds may be added");
        let other = Profile {
            updates: p.updates * 2,
            ..p
        };
        let e = Ledger::open(dir.path(), &other).unwrap_err().to_string();
        assert!(
            e.contains("kept with")
                && e.contains("--ledger")
                && e.contains("updates: 3000 there, 6000 here"),
            "{e}"
        );
        // A different configuration behind the same name is caught by the setting it changes.
        let augmented = Profile {
            set: vec!["replay.augment=true".into()],
            ..Profile::cpu()
        };
        let e = Ledger::open(dir.path(), &augmented)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("configuration.replay.augment: false there, true here"),
            "{e}"
        );
        // Overrides that restate what the file says are the same experiment.
        let restated = Profile {
            set: vec![
                "replay.augment=false".into(),
                "loss.absorbing_success=true".into(),
            ],
            ..Profile::cpu()
        };
        Ledger::open(dir.path(), &restated).expect("the same configuration, spelt out");
    }
}
