//! Command-line arguments of `fowm convert`, parsed here and executed by the `fowm` binary.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::Selection;

/// `fowm convert ...`
#[derive(Debug, Args)]
#[command(about = "Turn catalog subsets into LeRobot v3 datasets and replay buffers", long_about = None)]
pub struct ConvertArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: ConvertCommand,
}

/// Which episodes: a subset or a query (exactly one).
#[derive(Debug, Args, Clone)]
#[group(required = true, multiple = false)]
pub struct SelectionArgs {
    /// A named subset (its frozen episodes, in order).
    #[arg(long, value_name = "NAME")]
    pub subset: Option<String>,
    /// A catalog query, e.g. "task=pick source=bc success=true" (it may start with `-`).
    #[arg(long, value_name = "QUERY", allow_hyphen_values = true)]
    pub query: Option<String>,
}

impl SelectionArgs {
    /// The selection named.
    pub fn selection(&self) -> Selection {
        match (&self.subset, &self.query) {
            (Some(s), _) => Selection::Subset(s.clone()),
            (None, Some(q)) => Selection::Query(q.clone()),
            (None, None) => unreachable!("clap requires one of --subset and --query"),
        }
    }
}

/// Parses `front,top`.
fn cameras(s: &str) -> Result<Vec<String>, String> {
    let v: Vec<String> = s
        .split(',')
        .map(|c| c.trim().to_string())
        .filter(|c| !c.is_empty())
        .collect();
    if v.is_empty() {
        return Err("name at least one camera".into());
    }
    Ok(v)
}

/// The convert subcommands.
#[derive(Debug, Subcommand)]
pub enum ConvertCommand {
    /// Export a subset or query as a LeRobot v3.0 dataset (PNG image features, or MP4 video
    /// features with --video).
    ///
    /// One row per control step: the action with the latest frame of each camera and the state
    /// logged before it, and the reward, success and done of what followed. Exporting the same
    /// selection into the same folder again appends only new episodes when it can (and says
    /// why when it cannot and rewrites instead).
    Lerobot {
        /// Which episodes.
        #[command(flatten)]
        select: SelectionArgs,
        /// The dataset folder (new, empty, or an earlier export of the same selection).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Square image side (84 for the learner, 224 as recorded).
        #[arg(long, default_value_t = 84, value_name = "PX")]
        image_size: usize,
        /// Cameras to export, in order (default: every camera).
        #[arg(long, value_parser = cameras, value_name = "front,top")]
        cameras: Option<Vec<String>>,
        /// The dataset's fps; must equal the episodes' control rate (the default).
        #[arg(long, value_name = "N")]
        fps: Option<u32>,
        /// Leave out damaged episode files (listed afterwards) instead of stopping.
        #[arg(long)]
        skip_bad: bool,
        /// Episodes converted at once (default: one per core).
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Write cameras as video features (one MP4 per camera and file, as LeRobot 0.6 does
        /// by default) instead of PNG images.
        #[arg(long)]
        video: bool,
        /// The video codec (with --video): AV1 (SVT-AV1, LeRobot's default) or H.264 (x264).
        #[arg(long, value_parser = ["av1", "h264"], default_value = "av1", requires = "video")]
        codec: String,
        /// Video quality as a constant rate factor (with --video; lower is better and larger).
        /// Default: 30 for AV1, as LeRobot writes; 23 for H.264.
        #[arg(long, value_name = "N", requires = "video")]
        crf: Option<u32>,
    },
    /// Check a LeRobot v3.0 dataset against the format's rules (exit status 1 on violations).
    Check {
        /// The dataset folder (the one holding meta/).
        dir: PathBuf,
    },
    /// Catalogue the episodes of a LeRobot v3.0 dataset as episode files.
    ImportLerobot {
        /// The dataset folder (the one holding meta/).
        dir: PathBuf,
        /// Where the actions came from.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(fowm_schemas::Source::NAMES))]
        source: String,
        /// Catalog task name.
        #[arg(long)]
        task: String,
        /// Catalog variant.
        #[arg(long, default_value = "base")]
        variant: String,
        /// Who recorded them.
        #[arg(long)]
        operator: Option<String>,
    },
    /// Build (or load from the cache) the replay buffer of a subset, query or LeRobot dataset,
    /// and print its size and statistics.
    Buffer {
        /// A named subset.
        #[arg(long, value_name = "NAME", conflicts_with_all = ["query", "lerobot"])]
        subset: Option<String>,
        /// A catalog query.
        #[arg(
            long,
            value_name = "QUERY",
            conflicts_with = "lerobot",
            allow_hyphen_values = true
        )]
        query: Option<String>,
        /// A LeRobot v3.0 dataset folder.
        #[arg(long, value_name = "DIR")]
        lerobot: Option<PathBuf>,
        /// Square image side.
        #[arg(long, default_value_t = 84, value_name = "PX")]
        image_size: usize,
        /// Cameras, in order (default: every camera).
        #[arg(long, value_parser = cameras, value_name = "front,top")]
        cameras: Option<Vec<String>>,
        /// Leave out damaged episode files (listed afterwards) instead of stopping.
        #[arg(long)]
        skip_bad: bool,
        /// Do not read or write the cache (HOME/cache/buffers).
        #[arg(long)]
        no_cache: bool,
    },
    /// Frames per second into LeRobot and into buffers, against a plain pyarrow writer; with
    /// --video, the video export against LeRobot's own writer, with file sizes at equal PSNR.
    Bench {
        /// Sim episodes per task (recorded once, then reused).
        #[arg(long, default_value_t = 200)]
        episodes: usize,
        /// Runs per figure (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Output image side.
        #[arg(long, default_value_t = 84)]
        image_size: usize,
        /// Where the bench episodes are kept (default HOME/bench/convert).
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
        /// Python with pyarrow, Pillow and mcap for the baseline (default: .venv/bin/python;
        /// with --video, Python with LeRobot 0.6, default .venv-lerobot/bin/python).
        #[arg(long, value_name = "PATH")]
        python: Option<PathBuf>,
        /// Benchmark the video export (AV1) against LeRobot's own video writer instead.
        #[arg(long)]
        video: bool,
    },
}
