//! Command-line arguments of `fowm catalog`, parsed here and executed by the `fowm` binary.

use std::path::PathBuf;

use clap::{Args, Subcommand};

/// `fowm catalog ...`
#[derive(Debug, Args)]
#[command(about = "Curate episodes: add, list, query, tag, subsets, stats, verify", long_about = None)]
pub struct CatalogArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: CatalogCommand,
}

/// The catalog subcommands.
#[derive(Debug, Subcommand)]
pub enum CatalogCommand {
    /// Create the catalog (and the home and episodes folders); harmless if it exists.
    Init,
    /// Insert or update episodes from metadata JSON files (an object, an array, or JSON lines).
    ///
    /// Relative `file` paths are read relative to the metadata file's folder. Each episode file
    /// is hashed; a file whose hash differs from the metadata's `content_hash` is refused. All
    /// metadata is checked before anything is written.
    Add {
        /// Metadata files (.json: object or array; .jsonl: one object per line).
        #[arg(long = "meta", value_name = "FILE.json", num_args = 1.., required = true)]
        meta: Vec<PathBuf>,
        /// Catalogue rows whose episode file does not exist (verify will report them missing).
        #[arg(long)]
        allow_missing: bool,
        /// Rows per transaction (default: all in one, so the add is all-or-nothing).
        #[arg(long, value_name = "N")]
        batch_size: Option<usize>,
    },
    /// List episodes, oldest first.
    Ls {
        /// Show at most N (0 for all).
        #[arg(long, default_value_t = 50)]
        limit: usize,
    },
    /// Everything the catalog knows about one episode (id or unique id prefix).
    Show {
        /// Episode id or unique prefix.
        id: String,
    },
    /// Episodes matching a query, e.g. "task=reach source=bc,teleop success=true since=2026-01-01".
    #[command(long_about = QUERY_HELP)]
    Query {
        /// The query (quote it as one shell argument; it may start with `-`, as `-source=teleop`).
        #[arg(allow_hyphen_values = true)]
        query: String,
        /// Show at most N (0 for all).
        #[arg(long, default_value_t = 0)]
        limit: usize,
        /// Print only episode ids, one per line.
        #[arg(long)]
        ids: bool,
    },
    /// Counts, success rate, mean return and total duration by group.
    Stats {
        /// Grouping keys, comma-separated (task, source, variant, status, operator, robot, run, success).
        #[arg(long, default_value = "task,source,variant")]
        by: String,
        /// Only episodes matching this query.
        #[arg(long, default_value = "", allow_hyphen_values = true)]
        query: String,
    },
    /// Add or remove tags on episodes.
    Tag {
        /// Episode ids or unique prefixes.
        ids: Vec<String>,
        /// Tag every episode matching this query (instead of, or as well as, listed ids).
        #[arg(long, allow_hyphen_values = true)]
        query: Option<String>,
        /// Tag to add (repeatable).
        #[arg(long = "add", value_name = "TAG")]
        add: Vec<String>,
        /// Tag to remove (repeatable).
        #[arg(long = "remove", value_name = "TAG")]
        remove: Vec<String>,
    },
    /// Tags in use, with counts.
    Tags,
    /// Named, frozen subsets of episodes ("base", "diverse").
    Subset {
        /// What to do.
        #[command(subcommand)]
        command: SubsetCommand,
    },
    /// Training runs recorded in the catalog.
    Runs,
    /// Where an episode or run came from: trial → checkpoint → run → offline data (subset or
    /// query, with its content hash) → parent run, and so on back.
    Lineage {
        /// An episode id (or unique prefix), or a run's name.
        target: String,
    },
    /// Check that every row's file exists with its recorded hash and list orphan files; exit
    /// status 0 only when all is well.
    Verify,
    /// Re-create the catalog from the episode files' metadata records (the files are the source
    /// of truth). An existing catalog is kept as CATALOG.bak-TIME when --replace is given, and
    /// left alone otherwise.
    Rebuild {
        /// Replace an existing catalog (it is renamed, not deleted).
        #[arg(long)]
        replace: bool,
    },
    /// Send this home's episodes that the lab catalog lacks to the lab: each file is copied,
    /// verified, into the lab's storage under STATION/, then catalogued in the lab with its tags
    /// and station. Episodes still recording wait for a later push. Safe to cut at any point and
    /// run again: nothing is duplicated or lost. An id the lab holds with other bytes is refused
    /// before anything is copied.
    Push {
        /// The lab catalog: postgres://USER@HOST/DB (or a SQLite file).
        #[arg(long, value_name = "CATALOG")]
        to: String,
        /// The lab's storage folder (mounted here), where the files go.
        #[arg(long, value_name = "DEST")]
        files: PathBuf,
        /// This station's name, recorded with its episodes (default: the host name).
        #[arg(long)]
        station: Option<String>,
        /// Episodes written to the lab per transaction.
        #[arg(long, value_name = "N", default_value_t = crate::push::DEFAULT_BATCH)]
        batch_size: usize,
    },
    /// Copy a subset's episode files from the catalog's storage (--episodes-dir) to this machine,
    /// checking every file against the hash the subset froze. Files already there are kept; run
    /// it again to finish one that was cut. Point --episodes-dir at DIR afterwards to read the copies.
    Pull {
        /// The subset.
        #[arg(long)]
        subset: String,
        /// Where the copies go (same relative layout as the storage).
        #[arg(long, value_name = "DIR")]
        files: PathBuf,
    },
    /// Run one read-only SQL statement against the catalog.
    Sql {
        /// The statement, e.g. "SELECT task, count(*) FROM episodes GROUP BY task".
        statement: String,
        /// Seconds the statement may run before it is stopped.
        #[arg(long, default_value_t = crate::sql::DEFAULT_TIMEOUT.as_secs_f64())]
        timeout: f64,
    },
    /// Measure ingest rate, query latency and push rate on a throw-away catalog of generated
    /// episodes. With --catalog postgres://… (an empty database) it measures SQLite and that
    /// database side by side in one run.
    Bench {
        /// Episodes to generate.
        #[arg(long, default_value_t = 1_000_000)]
        episodes: u64,
        /// Repetitions of each query.
        #[arg(long, default_value_t = 50)]
        repeats: usize,
        /// Episodes the push benchmark sends from a station into the filled catalog.
        #[arg(long, default_value_t = 10_000)]
        push_episodes: usize,
        /// Build the throw-away catalog here instead of a temporary folder (kept afterwards).
        #[arg(long)]
        keep: Option<PathBuf>,
    },
    /// Write generated episode metadata and placeholder episode files for a walk-through.
    DemoData {
        /// Episodes to generate.
        #[arg(long, default_value_t = 200)]
        episodes: u64,
        /// Folder for the metadata files (episode files go under the home's episodes folder).
        #[arg(long)]
        out: PathBuf,
        /// Seed of the generator.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// `fowm catalog subset ...`
#[derive(Debug, Subcommand)]
pub enum SubsetCommand {
    /// Freeze the episodes matching a query under a name.
    Create {
        /// Subset name, e.g. base or diverse.
        name: String,
        /// The query, e.g. "task=reach source=bc".
        #[arg(long, allow_hyphen_values = true)]
        query: String,
    },
    /// Every subset with its size and hash.
    List,
    /// A subset's query, hash and members, and which members changed since it was frozen.
    Show {
        /// Subset name.
        name: String,
    },
    /// Episodes in one subset but not the other.
    Diff {
        /// First subset.
        a: String,
        /// Second subset.
        b: String,
    },
    /// Re-run a subset's query and report (and apply) what changed.
    Refresh {
        /// Subset name.
        name: String,
        /// Only report; leave the subset as it is.
        #[arg(long)]
        dry_run: bool,
    },
    /// Delete a subset (its episodes stay).
    Delete {
        /// Subset name.
        name: String,
    },
}

/// The query language, for `--help`.
pub const QUERY_HELP: &str = "\
Episodes matching a query.

A query is space-separated terms, all of which must hold:
  key=v1,v2        any of the values            task=reach source=bc,teleop
  key!=v, -key=v   none of them (unknown counts as 'not v')
  key>=x key>x key<=x key<x   numbers and times  length>=50 return>0.5
  since=DATE until=DATE       start-time bounds (until includes that day)
  tag=T            has tag T (tag=a tag=b: both)
  subset=NAME      member of a subset
Keys: task source variant status success operator robot run checkpoint tag
      subset id length return duration trial started since until
Values with spaces or commas go in quotes: operator=\"Ann Lee\".";
