//! `fowm catalog ...`: calls `fowm_catalog` and prints what it returns.

use std::process::ExitCode;

use anyhow::{bail, Context};

use fowm_catalog::cli::{CatalogArgs, CatalogCommand, SubsetCommand};
use fowm_catalog::{
    bench, demo, Catalog, EpisodeRow, GroupKey, Home, IngestOptions, MissingFiles, Query,
};

use crate::cli::Globals;
use crate::output::{json, num, yes_no, Table};

pub fn run(cli: &Globals, args: &CatalogArgs) -> anyhow::Result<ExitCode> {
    let home = cli.home();
    let open = || Catalog::open(&home);
    match &args.command {
        CatalogCommand::Init => {
            let cat = Catalog::create(&home)?;
            let v = cat.schema_version()?;
            if cli.json {
                json(&serde_json::json!({"catalog": cat.path(), "schema_version": v}))?;
            } else {
                outln!(
                    "catalog {} ready (schema version {v}); episodes under {}",
                    cat.path().display(),
                    cat.episodes_dir().display()
                );
            }
        }
        CatalogCommand::Add {
            meta,
            allow_missing,
            batch_size,
        } => {
            let mut cat = open()?;
            let items = fowm_catalog::metadata_file::read_metadata_files(meta)?;
            let opts = IngestOptions {
                missing: if *allow_missing {
                    MissingFiles::Allow
                } else {
                    MissingFiles::Error
                },
                batch_size: batch_size.unwrap_or(usize::MAX),
                ..IngestOptions::default()
            };
            let report = cat.add(items, &opts)?;
            if cli.json {
                json(&report)?;
            } else {
                outln!(
                    "added {} new and updated {} existing episode(s)",
                    report.inserted,
                    report.updated
                );
                if !report.external.is_empty() {
                    let shown: Vec<&str> =
                        report.external.iter().take(3).map(String::as_str).collect();
                    outln!(
                        "{} file(s) lie outside {} and are catalogued as external (never moved \
                         or rewritten by fowm): {}{}",
                        report.external.len(),
                        cat.episodes_dir().display(),
                        shown.join(", "),
                        if report.external.len() > shown.len() {
                            ", …"
                        } else {
                            ""
                        }
                    );
                }
            }
        }
        CatalogCommand::Ls { limit } => {
            let cat = open()?;
            list(cli, &cat, &Query::all(), *limit, false)?;
        }
        CatalogCommand::Query { query, limit, ids } => {
            let cat = open()?;
            let q = Query::parse(query)?;
            list(cli, &cat, &q, *limit, *ids)?;
        }
        CatalogCommand::Show { id } => {
            let cat = open()?;
            let rec = cat.get(id)?;
            if cli.json {
                json(&rec)?;
            } else {
                let v = serde_json::to_value(&rec.meta)?;
                for (k, val) in v.as_object().expect("object") {
                    let text = match val {
                        serde_json::Value::String(s) => s.clone(),
                        other => other.to_string(),
                    };
                    outln!("{k:<17} {text}");
                }
                outln!("{:<17} {}", "tags", rec.tags.join(", "));
                outln!("{:<17} {}", "subsets", rec.subsets.join(", "));
                outln!("{:<17} {}", "catalogued", rec.added_at);
                outln!(
                    "{:<17} {}",
                    "file (resolved)",
                    cat.resolve_path(&rec.meta.file).display()
                );
            }
        }
        CatalogCommand::Stats { by, query } => {
            let cat = open()?;
            let keys = if by.trim().is_empty() {
                Vec::new()
            } else {
                GroupKey::parse_list(by)?
            };
            let rows = cat.stats(&Query::parse(query)?, &keys)?;
            if cli.json {
                json(&rows)?;
            } else {
                let mut headers: Vec<&str> = keys.iter().map(|k| k.as_str()).collect();
                headers.extend(["episodes", "success", "rate", "mean return", "duration"]);
                let mut t = Table::new(&headers);
                for r in &rows {
                    let mut cells: Vec<String> = r
                        .group
                        .iter()
                        .map(|(_, v)| v.clone().unwrap_or_else(|| "-".into()))
                        .collect();
                    cells.push(r.episodes.to_string());
                    cells.push(format!("{}/{}", r.successes, r.labelled));
                    cells.push(
                        r.success_rate
                            .map_or("-".into(), |x| format!("{:.0}%", x * 100.0)),
                    );
                    cells.push(num(r.mean_return, 2));
                    cells.push(duration(r.total_duration_s));
                    t.row(cells);
                }
                t.print();
            }
        }
        CatalogCommand::Tag {
            ids,
            query,
            add,
            remove,
        } => {
            if add.is_empty() && remove.is_empty() {
                bail!("nothing to do: give --add TAG and/or --remove TAG");
            }
            let mut cat = open()?;
            let mut targets = ids.clone();
            if let Some(q) = query {
                targets.extend(cat.query_ids(&Query::parse(q)?)?);
            }
            if targets.is_empty() {
                bail!("no episodes named: give ids or --query");
            }
            let r = cat.tag(&targets, add, remove)?;
            if cli.json {
                json(&r)?;
            } else {
                outln!(
                    "{} episode(s): {} tag(s) added, {} removed",
                    r.episodes.len(),
                    r.added,
                    r.removed
                );
            }
        }
        CatalogCommand::Tags => {
            let cat = open()?;
            let tags = cat.tags()?;
            if cli.json {
                json(&tags)?;
            } else {
                let mut t = Table::new(&["tag", "episodes"]);
                for (tag, n) in tags {
                    t.row(vec![tag, n.to_string()]);
                }
                t.print();
            }
        }
        CatalogCommand::Subset { command } => subset(cli, &home, command)?,
        CatalogCommand::Runs => {
            let cat = open()?;
            let runs = cat.runs()?;
            if cli.json {
                json(&runs)?;
            } else {
                let mut t = Table::new(&[
                    "run",
                    "kind",
                    "task",
                    "subset",
                    "subset hash",
                    "parent",
                    "created",
                ]);
                for r in runs {
                    t.row(vec![
                        r.name,
                        r.kind.to_string(),
                        r.task.unwrap_or_default(),
                        r.offline_subset.unwrap_or_default(),
                        r.subset_hash.map(short_hash).unwrap_or_default(),
                        r.parent_run.unwrap_or_default(),
                        r.created_at,
                    ]);
                }
                t.print();
            }
        }
        CatalogCommand::Lineage { target } => {
            let l = open()?.lineage(target)?;
            if cli.json {
                json(&l)?;
            } else {
                print_lineage(&l);
            }
        }
        CatalogCommand::Rebuild { replace } => rebuild(cli, &home, *replace)?,
        CatalogCommand::Verify => {
            let cat = open()?;
            let report = cat.verify(&mut |done, total| {
                if total >= 1000 && done % 1000 == 0 {
                    eprint!("\rverifying {done}/{total}");
                }
            })?;
            if cli.json {
                json(&report)?;
            } else {
                for p in &report.missing {
                    outln!("missing   {}  {}", p.id, p.file.display());
                }
                for p in &report.changed {
                    outln!(
                        "changed   {}  {}  (catalogued {}, now {})",
                        p.id,
                        p.file.display(),
                        p.expected.clone().map(short_hash).unwrap_or_default(),
                        p.actual.clone().map(short_hash).unwrap_or_default()
                    );
                }
                for p in &report.unhashed {
                    outln!(
                        "unhashed  {}  {}  (no hash recorded; not checked)",
                        p.id,
                        p.file.display()
                    );
                }
                for p in &report.recording {
                    outln!(
                        "recording {}  {}  (being recorded now; not checked)",
                        p.id,
                        p.file.display()
                    );
                }
                for p in &report.stale {
                    outln!(
                        "stale     {}  {}  (left recording by a crash; run `fowm record recover`)",
                        p.id,
                        p.file.display()
                    );
                }
                for o in &report.orphans {
                    outln!("orphan    {}", o.display());
                }
                outln!(
                    "{} episode(s) checked: {} ok, {} missing, {} changed, {} unhashed, {} \
                     recording, {} stale; {} orphan file(s)",
                    report.checked,
                    report.ok,
                    report.missing.len(),
                    report.changed.len(),
                    report.unhashed.len(),
                    report.recording.len(),
                    report.stale.len(),
                    report.orphans.len()
                );
            }
            if !report.is_clean() {
                return Ok(ExitCode::from(crate::cli::EXIT_PROBLEMS));
            }
        }
        CatalogCommand::Sql { statement, timeout } => sql(cli, &home, statement, *timeout)?,
        CatalogCommand::Bench {
            episodes,
            repeats,
            keep,
        } => {
            let tmp;
            let dir = match keep {
                Some(d) => d.clone(),
                None => {
                    tmp = tempfile::tempdir().context("creating a temporary folder")?;
                    tmp.path().to_path_buf()
                }
            };
            let bench_home = Home::new(&dir);
            let report = bench::run(&bench_home, *episodes, *repeats, &mut |line| {
                eprintln!("{line}")
            })?;
            if cli.json {
                json(&report)?;
            } else {
                outln!(
                    "ingest: {} episodes in {:.2} s = {:.0} episodes/s (target >= 50000); database {:.1} MB",
                    report.episodes,
                    report.ingest_s,
                    report.ingest_per_s,
                    report.db_bytes as f64 / 1e6
                );
                let mut t = Table::new(&[
                    "query",
                    "example",
                    "rows (mean)",
                    "p50 ms",
                    "p99 ms",
                    "target p50",
                ]);
                for q in &report.queries {
                    t.row(vec![
                        q.name.to_string(),
                        q.example.clone(),
                        format!("{:.0}", q.mean_rows),
                        format!("{:.2}", q.p50_ms),
                        format!("{:.2}", q.p99_ms),
                        format!("<= {:.0} ms", q.target_ms),
                    ]);
                }
                t.print();
            }
        }
        CatalogCommand::DemoData {
            episodes,
            out,
            seed,
        } => {
            let files = demo::write_demo_data(&home, out, *episodes, *seed)?;
            if cli.json {
                json(&files)?;
            } else {
                outln!(
                    "wrote {} metadata file(s) to {} and their episode files under {}",
                    files.len(),
                    out.display(),
                    home.episodes_dir().join("demo").display()
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn subset(cli: &Globals, home: &Home, command: &SubsetCommand) -> anyhow::Result<()> {
    let mut cat = Catalog::open(home)?;
    match command {
        SubsetCommand::Create { name, query } => {
            let d = cat.create_subset(name, query)?;
            if cli.json {
                json(&d)?;
            } else {
                outln!(
                    "subset {} frozen: {} episode(s), {}",
                    d.subset.name,
                    d.subset.episode_count,
                    d.subset.content_hash
                );
            }
        }
        SubsetCommand::List => {
            let list = cat.subsets()?;
            if cli.json {
                json(&list)?;
            } else {
                let mut t = Table::new(&[
                    "subset",
                    "episodes",
                    "hash",
                    "query",
                    "created",
                    "refreshed",
                ]);
                for s in list {
                    t.row(vec![
                        s.name,
                        s.episode_count.to_string(),
                        short_hash(s.content_hash),
                        s.query,
                        s.created_at,
                        s.refreshed_at.unwrap_or_else(|| "-".into()),
                    ]);
                }
                t.print();
            }
        }
        SubsetCommand::Show { name } => {
            let d = cat.subset(name)?;
            if cli.json {
                json(&d)?;
            } else {
                outln!("subset     {}", d.subset.name);
                outln!("query      {}", d.subset.query);
                outln!("episodes   {}", d.subset.episode_count);
                outln!("hash       {}", d.subset.content_hash);
                outln!("created    {}", d.subset.created_at);
                outln!(
                    "refreshed  {}",
                    d.subset.refreshed_at.as_deref().unwrap_or("-")
                );
                if !d.missing.is_empty() {
                    outln!("missing from the catalog: {}", d.missing.join(" "));
                }
                if !d.changed.is_empty() {
                    outln!(
                        "episode files changed since frozen: {}",
                        d.changed.join(" ")
                    );
                }
                outln!("members:");
                for id in &d.members {
                    outln!("  {id}");
                }
            }
        }
        SubsetCommand::Diff { a, b } => {
            let d = cat.diff_subsets(a, b)?;
            if cli.json {
                json(&d)?;
            } else {
                for id in &d.only_a {
                    outln!("- {id}  (only in {a})");
                }
                for id in &d.only_b {
                    outln!("+ {id}  (only in {b})");
                }
                outln!(
                    "{} only in {a}, {} only in {b}, {} in both",
                    d.only_a.len(),
                    d.only_b.len(),
                    d.common
                );
            }
        }
        SubsetCommand::Refresh { name, dry_run } => {
            let r = cat.refresh_subset(name, *dry_run)?;
            if cli.json {
                json(&r)?;
            } else {
                for id in &r.added {
                    outln!("+ {id}");
                }
                for id in &r.removed {
                    outln!("- {id}");
                }
                for id in &r.changed {
                    outln!("~ {id}  (episode file changed)");
                }
                let verb = if r.applied {
                    "refreshed"
                } else if r.old_hash == r.new_hash {
                    "unchanged"
                } else {
                    "would change (dry run)"
                };
                outln!(
                    "subset {name} {verb}: {} added, {} removed, {} changed; hash {} -> {}",
                    r.added.len(),
                    r.removed.len(),
                    r.changed.len(),
                    short_hash(r.old_hash.clone()),
                    short_hash(r.new_hash.clone())
                );
            }
        }
        SubsetCommand::Delete { name } => {
            cat.delete_subset(name)?;
            if !cli.json {
                outln!("subset {name} deleted (its episodes stay in the catalog)");
            }
        }
    }
    Ok(())
}

fn list(
    cli: &Globals,
    cat: &Catalog,
    q: &Query,
    limit: usize,
    ids_only: bool,
) -> anyhow::Result<()> {
    let limit = (limit > 0).then_some(limit);
    if ids_only {
        let ids = cat.query_ids(q)?;
        for id in ids.iter().take(limit.unwrap_or(usize::MAX)) {
            outln!("{id}");
        }
        return Ok(());
    }
    let rows: Vec<EpisodeRow> = cat.query(q, limit)?;
    if cli.json {
        return json(&rows);
    }
    let mut t = Table::new(&[
        "id", "task", "source", "variant", "status", "success", "return", "length", "started",
    ]);
    for r in &rows {
        t.row(vec![
            r.id.clone(),
            r.task.clone(),
            r.source.clone(),
            r.variant.clone(),
            r.status.clone(),
            yes_no(r.success),
            num(r.return_, 2),
            r.length.to_string(),
            r.started_at[..19].to_string(),
        ]);
    }
    t.print();
    let total = cat.count(q)?;
    if (rows.len() as u64) < total {
        eprintln!(
            "showing {} of {total} episodes (--limit 0 shows all)",
            rows.len()
        );
    } else {
        eprintln!("{total} episode(s)");
    }
    Ok(())
}

fn sql(cli: &Globals, home: &Home, statement: &str, timeout: f64) -> anyhow::Result<()> {
    let limit = std::time::Duration::try_from_secs_f64(timeout)
        .ok()
        .filter(|d| !d.is_zero())
        .with_context(|| {
            format!("--timeout must be a positive number of seconds, not {timeout}")
        })?;
    let res = fowm_catalog::sql::run_read_only(home, statement, limit)?;
    if cli.json {
        let objs: Vec<serde_json::Map<String, serde_json::Value>> = res
            .rows
            .into_iter()
            .map(|cells| res.columns.iter().cloned().zip(cells).collect())
            .collect();
        return json(&objs);
    }
    let headers: Vec<&str> = res.columns.iter().map(|s| s.as_str()).collect();
    let mut t = Table::new(&headers);
    for cells in res.rows {
        t.row(
            cells
                .into_iter()
                .map(|v| match v {
                    serde_json::Value::String(s) => s,
                    serde_json::Value::Null => "NULL".into(),
                    other => other.to_string(),
                })
                .collect(),
        );
    }
    t.print();
    Ok(())
}

/// One line per link, from the episode up to the first run.
fn print_lineage(l: &fowm_catalog::Lineage) {
    if let Some(e) = &l.episode {
        let what = match (e.trial, e.eval) {
            (_, true) => "evaluation episode".to_string(),
            (Some(t), false) => format!("trial {t}"),
            (None, false) => "episode".to_string(),
        };
        outln!(
            "{:<11} {}  {what}  {} {}  source {}  success {}",
            "episode",
            e.id,
            e.task,
            e.variant,
            e.source,
            match e.success {
                Some(true) => "yes",
                Some(false) => "no",
                None => "-",
            }
        );
        match (&l.checkpoint, &e.checkpoint) {
            (Some(c), _) => outln!(
                "{:<11} {}  step {}  {}  {}",
                "checkpoint",
                c.id,
                c.step,
                c.content_hash.clone().map(short_hash).unwrap_or_default(),
                c.path
            ),
            (None, Some(id)) => outln!("{:<11} {id} (not in this catalog)", "checkpoint"),
            (None, None) => outln!("{:<11} none (not acted by a trained model)", "checkpoint"),
        }
    }
    for (i, r) in l.runs.iter().enumerate() {
        outln!(
            "{:<11} {}  {}  {}  offline {} ({})  {} checkpoints, {} trials, {} evaluation \
             episodes",
            if i == 0 { "run" } else { "parent run" },
            r.run.name,
            r.run.kind,
            r.run.task.clone().unwrap_or_default(),
            r.offline().unwrap_or_else(|| "-".into()),
            r.run
                .subset_hash
                .clone()
                .map(short_hash)
                .unwrap_or_else(|| "no hash".into()),
            r.checkpoints,
            r.trials,
            r.evaluations
        );
        if let Some(h) = &r.holdout {
            outln!(
                "{:<11} {} episodes ({:.0} % by id hash), never trained on: {}",
                "  held out",
                h.episodes.len(),
                100.0 * h.share,
                if h.episodes.is_empty() {
                    "-".to_string()
                } else {
                    h.episodes.join(" ")
                }
            );
        }
    }
}

fn short_hash(h: String) -> String {
    match h.strip_prefix("sha256:") {
        Some(hex) if hex.len() > 12 => format!("sha256:{}…", &hex[..12]),
        _ => h,
    }
}

fn duration(s: f64) -> String {
    if s >= 3600.0 {
        format!("{:.1} h", s / 3600.0)
    } else if s >= 60.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{s:.1} s")
    }
}

/// `fowm catalog rebuild`: the catalog rebuilt from the episode files (fowm_record::rebuild).
fn rebuild(cli: &Globals, home: &Home, replace: bool) -> anyhow::Result<()> {
    let r = fowm_record::rebuild::rebuild(home, replace)?;
    if cli.json {
        json(&r)?;
    } else {
        if let Some(bak) = &r.backup {
            eprintln!("kept a copy of the old catalog as {}", bak.display());
        }
        for s in &r.skipped {
            outln!("skipped   {}  ({})", s.file.display(), s.why);
        }
        outln!(
            "rebuilt {} from {} episode file(s): {} catalogued, {} skipped",
            r.catalog.display(),
            r.files,
            r.catalogued,
            r.skipped.len()
        );
    }
    Ok(())
}
