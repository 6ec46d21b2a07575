//! `fowm catalog ...`: calls `fowm_catalog` and prints what it returns.

use std::process::ExitCode;

use anyhow::{bail, Context};

use fowm_catalog::cli::{CatalogArgs, CatalogCommand, SubsetCommand};
use fowm_catalog::{
    bench, demo, Catalog, EpisodeRow, GroupKey, Home, IngestOptions, MissingFiles, Query,
};
use fowm_progress::Progress;

use crate::cli::Globals;
use crate::output::{json, num, yes_no, Table};

pub fn run(cli: &Globals, args: &CatalogArgs) -> anyhow::Result<ExitCode> {
    let home = cli.home()?;
    let open = || Catalog::open(&home);
    match &args.command {
        CatalogCommand::Init => {
            let cat = Catalog::create(&home)?;
            let v = cat.schema_version()?;
            if cli.json {
                json(
                    &serde_json::json!({"catalog": cat.location().to_string(), "schema_version": v}),
                )?;
            } else {
                outln!(
                    "catalog {} ready (schema version {v}); episodes under {}",
                    cat.location(),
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
            let mut line = Progress::new("verify", cli.quiet > 0);
            let report = cat.verify(&mut |done, total| {
                line.update(done, total, "episodes");
            })?;
            line.finish();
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
        CatalogCommand::Push {
            to,
            files,
            station,
            batch_size,
        } => push(cli, &home, to, files, station.as_deref(), *batch_size)?,
        CatalogCommand::Pull { subset, files } => {
            let cat = open()?;
            let mut line = Progress::new("pull", cli.quiet > 0);
            let report = cat
                .pull_subset(subset, files, &mut |done, total| {
                    line.update(done as u64, total as u64, "episodes");
                })
                .with_context(|| format!("pulling subset {subset} into {}", files.display()))?;
            line.finish();
            if cli.json {
                json(&report)?;
            } else {
                outln!(
                    "pulled subset {}: {} episodes, {} files copied ({} bytes), {} already there, under {}",
                    report.subset,
                    report.episodes,
                    report.files_copied,
                    report.bytes_copied,
                    report.files_already_there,
                    report.files.display()
                );
            }
        }
        CatalogCommand::Sql { statement, timeout } => sql(cli, &home, statement, *timeout)?,
        CatalogCommand::Bench {
            episodes,
            repeats,
            push_episodes,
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
            let sqlite_home = Home::new(dir.join("sqlite"));
            let mut say = |line: &str| eprintln!("{line}");
            let lab = match home.catalog() {
                fowm_catalog::Location::Postgres(_) => Some(home.clone()),
                fowm_catalog::Location::Sqlite(_) => None,
            };
            say("SQLite:");
            let sqlite = bench::run(&sqlite_home, *episodes, *repeats, &mut say)?;
            let sqlite_push = bench::push(&sqlite_home, &dir.join("sqlite-push"), *push_episodes)?;
            let postgres = match &lab {
                Some(lab) => {
                    say(&format!("PostgreSQL ({}):", lab.catalog()));
                    let r = bench::run(lab, *episodes, *repeats, &mut say)
                        .with_context(|| format!("benchmarking {}", lab.catalog()))?;
                    let p = bench::push(lab, &dir.join("postgres-push"), *push_episodes)?;
                    Some((r, p))
                }
                None => None,
            };
            if cli.json {
                json(&serde_json::json!({
                    "sqlite": {"catalog": sqlite, "push": sqlite_push},
                    "postgres": postgres.as_ref().map(|(r, p)| serde_json::json!({"catalog": r, "push": p})),
                }))?;
            } else {
                print_bench(&sqlite, &sqlite_push, postgres.as_ref());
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

/// `catalog push`: this home's catalog is the station's, `to` the lab's.
fn push(
    cli: &Globals,
    home: &Home,
    to: &str,
    files: &std::path::Path,
    station: Option<&str>,
    batch_size: usize,
) -> anyhow::Result<()> {
    let station = match station {
        Some(s) => s.to_string(),
        None => host_name().context("naming this station (give --station NAME)")?,
    };
    let local = Catalog::open(home)
        .with_context(|| format!("opening this station's catalog at {}", home.catalog()))?;
    let lab_home = home
        .clone()
        .with_location(fowm_catalog::Location::parse(to)?)
        .with_episodes(files);
    let mut lab = Catalog::open(&lab_home)
        .with_context(|| format!("opening the lab catalog {}", lab_home.catalog()))?;
    let opts = fowm_catalog::PushOptions {
        station,
        files: files.to_path_buf(),
        batch_size,
    };
    let mut line = Progress::new("push", cli.quiet > 0);
    let report = local
        .push_to(&mut lab, &opts, &mut |done, total| {
            line.update(done as u64, total as u64, "episodes");
        })
        .with_context(|| format!("pushing to {}", lab_home.catalog()))?;
    line.finish();
    if cli.json {
        json(&report)?;
    } else {
        outln!(
            "pushed {} episodes from station {} ({} files, {} bytes copied; {} files were there \
             already); {} were in the lab already",
            report.pushed.len(),
            report.station,
            report.files_copied,
            report.bytes_copied,
            report.files_already_there,
            report.already
        );
        if !report.recording.is_empty() {
            outln!(
                "{} still recording: they go with a later push",
                report.recording.len()
            );
        }
        if !report.unhashed.is_empty() {
            outln!(
                "{} left out: catalogued without a hash (missing files; see `fowm catalog verify`)",
                report.unhashed.len()
            );
        }
    }
    Ok(())
}

/// The benchmark's figures: SQLite alone, or SQLite and PostgreSQL side by side from one run.
fn print_bench(
    sqlite: &bench::BenchReport,
    sqlite_push: &bench::PushBench,
    postgres: Option<&(bench::BenchReport, bench::PushBench)>,
) {
    let mut head = vec!["measure", "SQLite", "target SQLite"];
    if postgres.is_some() {
        head.extend(["PostgreSQL", "target PostgreSQL", "PostgreSQL / SQLite"]);
    }
    let mut t = Table::new(&head);
    let mut row =
        |name: String, s: f64, s_target: &str, p: Option<f64>, p_target: &str, unit: &str| {
            let mut r = vec![name, format!("{s:.2} {unit}"), s_target.to_string()];
            if let Some(p) = p {
                r.extend([
                    format!("{p:.2} {unit}"),
                    p_target.to_string(),
                    format!("{:.2}x", p / s),
                ]);
            }
            t.row(r);
        };
    row(
        format!("ingest of {} episodes", sqlite.episodes),
        sqlite.ingest_per_s,
        ">= 50000",
        postgres.map(|(r, _)| r.ingest_per_s),
        ">= 20000",
        "/s",
    );
    for (i, q) in sqlite.queries.iter().enumerate() {
        let pq = postgres.map(|(r, _)| &r.queries[i]);
        row(
            format!("{} p50 ({})", q.name, q.example),
            q.p50_ms,
            &format!("<= {:.0}", q.target_ms),
            pq.map(|q| q.p50_ms),
            &format!("<= {:.0}", q.target_ms),
            "ms",
        );
        row(
            format!("{} p99", q.name),
            q.p99_ms,
            "",
            pq.map(|q| q.p99_ms),
            "",
            "ms",
        );
    }
    row(
        format!("push: rows of {} episodes", sqlite_push.episodes),
        sqlite_push.rows_per_s,
        "",
        postgres.map(|(_, p)| p.rows_per_s),
        ">= 5000",
        "/s",
    );
    row(
        "push: whole, file copies included".into(),
        sqlite_push.episodes as f64 / sqlite_push.push_s,
        "",
        postgres.map(|(_, p)| p.episodes as f64 / p.push_s),
        "",
        "/s",
    );
    t.print();
    outln!(
        "SQLite database {:.1} MB; the lab catalog's push went into a catalog already holding the ingested episodes",
        sqlite.db_bytes as f64 / 1e6
    );
}

/// This machine's host name.
fn host_name() -> anyhow::Result<String> {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        bail!("gethostname failed: {}", std::io::Error::last_os_error());
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = String::from_utf8_lossy(&buf[..end]).into_owned();
    if name.is_empty() {
        bail!("this machine has no host name");
    }
    Ok(name)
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
