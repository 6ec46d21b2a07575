//! The catalog benchmark: bulk ingest of generated episodes, then the latency of five typical
//! queries. Not a test: people run it (`fowm catalog bench`) to see what their machine does.

use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use fowm_schemas::{EpisodeMeta, EpisodeStatus, LabelProvenance, Source, Timestamp};

use crate::ingest::IngestItem;
use crate::{Catalog, GroupKey, Home, IngestOptions, Query, Result};

/// Tasks the generated catalog spreads its episodes over.
pub const TASKS: usize = 50;
/// Variants per task.
pub const VARIANTS: [&str; 6] = [
    "base",
    "distractor",
    "shape",
    "colour",
    "lighting",
    "clutter",
];
/// Days the generated start times span.
pub const DAYS: i64 = 730;

/// Timing of one query kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QueryTiming {
    /// What it stands for.
    pub name: &'static str,
    /// One of the queries run (values vary between repetitions).
    pub example: String,
    /// Mean number of episodes (or groups) returned.
    pub mean_rows: f64,
    /// Median latency in milliseconds.
    pub p50_ms: f64,
    /// 99th percentile latency in milliseconds.
    pub p99_ms: f64,
    /// The latency the issue asks for, in milliseconds.
    pub target_ms: f64,
}

/// The benchmark's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// Episodes ingested.
    pub episodes: u64,
    /// Wall time of the ingest, seconds.
    pub ingest_s: f64,
    /// Episodes per second.
    pub ingest_per_s: f64,
    /// Size of the database afterwards, bytes.
    pub db_bytes: u64,
    /// The five query kinds.
    pub queries: Vec<QueryTiming>,
}

/// Deterministic generated metadata for episode `i` of a benchmark or demo catalog.
pub fn generated_episode(rng: &mut StdRng, i: u64) -> EpisodeMeta {
    let task = format!("task-{:02}", rng.random_range(0..TASKS));
    let source = Source::ALL[rng.random_range(0..Source::ALL.len())];
    let variant = VARIANTS[rng.random_range(0..VARIANTS.len())].to_string();
    let start_us = 1_767_225_600_000_000i64 // 2026-01-01
        + rng.random_range(0..DAYS * 86_400) * 1_000_000;
    let started_at = Timestamp::from_unix_micros(start_us).expect("in range");
    let length = rng.random_range(20..300u64);
    let success = rng.random_bool(0.5);
    EpisodeMeta {
        robot: Some("xarm7".into()),
        operator: Some(format!("op-{}", rng.random_range(0..8))),
        seed: Some(i),
        started_at,
        ended_at: Timestamp::from_unix_micros(start_us + length as i64 * 100_000),
        status: EpisodeStatus::Complete,
        success: Some(success),
        return_: Some(if success {
            rng.random_range(1.0..length as f64)
        } else {
            0.0
        }),
        length,
        content_hash: Some(format!("sha256:{:064x}", i)),
        label: Some(LabelProvenance::Detector {
            name: "bench".into(),
            version: "0".into(),
        }),
        ..EpisodeMeta::new(task, source, variant, 10.0, format!("gen/{i:08}.mcap"))
    }
}

/// Builds a catalog of `episodes` generated episodes under `home` (which should be empty and
/// throw-away), then times the five typical queries `repeats` times each. `progress` receives
/// one line per phase.
pub fn run(
    home: &Home,
    episodes: u64,
    repeats: usize,
    progress: &mut dyn FnMut(&str),
) -> Result<BenchReport> {
    let mut cat = Catalog::create(home)?;
    if cat.count(&Query::all())? > 0 {
        return Err(crate::CatalogError::Value(format!(
            "the benchmark fills its catalog with generated episodes: {} is not empty",
            home.catalog()
        )));
    }
    let mut rng = StdRng::seed_from_u64(7);
    const CHUNK: u64 = 100_000;
    let mut ingest_s = 0.0;
    let mut done = 0;
    while done < episodes {
        let n = CHUNK.min(episodes - done);
        let items: Vec<IngestItem> = (done..done + n)
            .map(|i| IngestItem {
                origin: format!("generated episode {i}"),
                meta: generated_episode(&mut rng, i),
            })
            .collect();
        let t = Instant::now();
        cat.add(items, &IngestOptions::trusted())?;
        ingest_s += t.elapsed().as_secs_f64();
        done += n;
        progress(&format!(
            "ingested {done}/{episodes} episodes ({:.0}/s)",
            done as f64 / ingest_s
        ));
    }
    // Tag 1% "blurry" and 5% "checked", as curation would.
    let ids = cat.query_ids(&Query::all())?;
    let blurry: Vec<String> = ids.iter().step_by(100).cloned().collect();
    let checked: Vec<String> = ids.iter().skip(3).step_by(20).cloned().collect();
    cat.tag(&blurry, &["blurry".into()], &[])?;
    cat.tag(&checked, &["checked".into()], &[])?;
    settle(cat.conn())?;
    progress("tagged; timing queries");

    let mut queries = Vec::new();
    let mut time = |name: &'static str,
                    target_ms: f64,
                    make: &mut dyn FnMut(&mut StdRng) -> String,
                    grouped: bool|
     -> Result<()> {
        let mut lat = Vec::with_capacity(repeats);
        let mut rows = 0usize;
        let mut example = String::new();
        for _ in 0..repeats {
            let text = make(&mut rng);
            let t = Instant::now();
            let q = Query::parse(&text)?;
            rows += if grouped {
                cat.stats(&q, &GroupKey::DEFAULT)?.len()
            } else {
                cat.query_ids(&q)?.len()
            };
            lat.push(t.elapsed().as_secs_f64() * 1e3);
            example = text;
        }
        lat.sort_by(f64::total_cmp);
        let pick = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize];
        queries.push(QueryTiming {
            name,
            example: if grouped {
                format!("stats --by task,source,variant \"{example}\"")
            } else {
                example
            },
            mean_rows: rows as f64 / repeats as f64,
            p50_ms: pick(0.5),
            p99_ms: pick(0.99),
            target_ms,
        });
        Ok(())
    };
    time(
        "by task",
        20.0,
        &mut |r| format!("task=task-{:02}", r.random_range(0..TASKS)),
        false,
    )?;
    time(
        "task+source+variant",
        20.0,
        &mut |r| {
            format!(
                "task=task-{:02} source={} variant={}",
                r.random_range(0..TASKS),
                Source::ALL[r.random_range(0..5)],
                VARIANTS[r.random_range(0..VARIANTS.len())]
            )
        },
        false,
    )?;
    time("success rate by group", 500.0, &mut |_| String::new(), true)?;
    time(
        "tag",
        20.0,
        &mut |r| {
            (if r.random_bool(0.5) {
                "tag=blurry"
            } else {
                "tag=blurry success=false"
            })
            .to_string()
        },
        false,
    )?;
    time(
        "date range (one week)",
        20.0,
        &mut |r| {
            let d = 1_767_225_600i64 + r.random_range(0..DAYS - 7) * 86_400;
            let day = |s: i64| {
                Timestamp::from_unix_micros(s * 1_000_000)
                    .expect("in range")
                    .to_string()[..10]
                    .to_string()
            };
            format!("since={} until={}", day(d), day(d + 6 * 86_400))
        },
        false,
    )?;
    let db_bytes = cat
        .path()
        .and_then(|p| std::fs::metadata(p).ok())
        .map_or(0, |m| m.len());
    Ok(BenchReport {
        episodes,
        ingest_s,
        ingest_per_s: episodes as f64 / ingest_s.max(1e-9),
        db_bytes,
        queries,
    })
}

/// Brings the filled catalog to the state a lab's lives in before its queries are timed. SQLite:
/// `ANALYZE`. PostgreSQL: `VACUUM ANALYZE` as well, which autovacuum does on its own within a
/// minute or two of a bulk load; only then do index-only scans skip the table. One pass may not
/// be enough: while an autovacuum worker analyses another table, the row versions the tagging
/// replaced still count as visible to someone, and their pages stay unmarked (an index-only scan
/// by task then visited the table for 14% of its rows). So it vacuums again, up to five times,
/// until 99% of the tables' pages are marked all-visible.
fn settle(db: &crate::backend::Conn) -> Result<()> {
    use crate::backend::{Db, Dialect};
    if db.dialect() == Dialect::Sqlite {
        return db.batch("ANALYZE");
    }
    for _ in 0..5 {
        db.batch("VACUUM ANALYZE")?;
        let visible: f64 = db.scalar(
            "SELECT coalesce(sum(relallvisible)::float8 / nullif(sum(relpages), 0), 1.0) \
             FROM pg_class WHERE relnamespace = 'fowm'::regnamespace AND relkind = 'r'",
            &[],
        )?;
        if visible >= 0.99 {
            break;
        }
    }
    Ok(())
}

/// The push benchmark's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PushBench {
    /// Episodes pushed.
    pub episodes: usize,
    /// Wall time of the whole push (file copies included), seconds.
    pub push_s: f64,
    /// Seconds spent writing the lab's rows.
    pub rows_s: f64,
    /// Rows written per second.
    pub rows_per_s: f64,
}

/// Pushes `episodes` generated episodes (with small real files) from a throw-away station home
/// under `scratch` into the catalog of `lab` (after [`run`], a large one, as a lab's is), with the
/// lab's storage under `scratch` too, and times the rows it writes.
pub fn push(lab: &Home, scratch: &std::path::Path, episodes: usize) -> Result<PushBench> {
    let station_home = Home::new(scratch.join("station"));
    let mut station = Catalog::create(&station_home)?;
    let mut rng = StdRng::seed_from_u64(11);
    let mut items = Vec::with_capacity(episodes);
    for i in 0..episodes as u64 {
        let mut meta = generated_episode(&mut rng, i);
        let bytes = format!("generated episode {i}");
        let path = station_home.episodes_dir().join(&meta.file);
        std::fs::create_dir_all(path.parent().expect("under episodes"))
            .map_err(|e| crate::CatalogError::io(&path, e))?;
        std::fs::write(&path, &bytes).map_err(|e| crate::CatalogError::io(&path, e))?;
        meta.content_hash = Some(crate::hash::bytes_hash(bytes.as_bytes()));
        items.push(IngestItem {
            origin: format!("generated episode {i}"),
            meta,
        });
    }
    station.add(items, &IngestOptions::trusted())?;
    let mut lab_cat = Catalog::create(lab)?;
    let opts = crate::PushOptions {
        station: "bench".into(),
        files: scratch.join("storage"),
        batch_size: crate::push::DEFAULT_BATCH,
    };
    let t = Instant::now();
    let r = station.push_to(&mut lab_cat, &opts, &mut |_, _| {})?;
    Ok(PushBench {
        episodes: r.pushed.len(),
        push_s: t.elapsed().as_secs_f64(),
        rows_s: r.rows_s,
        rows_per_s: r.pushed.len() as f64 / r.rows_s.max(1e-9),
    })
}
