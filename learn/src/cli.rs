//! Command-line arguments of `fowm learn`, parsed here and executed by the `fowm` binary.

use std::path::PathBuf;

use clap::builder::{PossibleValue, PossibleValuesParser};
use clap::{Args, Subcommand};
use fowm_convert::cli::SelectionArgs;
use fowm_sim::task::Variant;

/// The `--device` values, listed in `--help` (`gpu` is also taken, for `cuda`).
fn devices() -> PossibleValuesParser {
    PossibleValuesParser::new([
        PossibleValue::new("auto").help("CUDA when present, else the CPU"),
        PossibleValue::new("cpu"),
        PossibleValue::new("cuda").alias("gpu"),
    ])
}

/// `fowm learn ...`
#[derive(Debug, Args)]
#[command(about = "The FOWM learner: offline pretraining, online finetuning, evaluation")]
pub struct LearnArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: LearnCommand,
}

/// Configuration and device.
#[derive(Debug, Args, Clone)]
pub struct TrainArgs {
    /// A built-in configuration (xarm-real, xarm-sim, state, env, cpu, cpu-state, cpu-env) or a
    /// TOML file.
    #[arg(long, default_value = "cpu")]
    pub config: String,
    /// Overrides, as section.key=value (repeatable), e.g. --set planner.lambda=3.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Where tensors live.
    #[arg(long, default_value = "auto", value_parser = devices())]
    pub device: String,
}

/// What a training run learns from and where it writes.
#[derive(Debug, Args, Clone)]
pub struct RunArgs {
    /// The offline data (the run records the content hash of the episodes it selects).
    #[command(flatten)]
    pub data: SelectionArgs,
    /// The task (every selected episode must be of it).
    #[arg(long)]
    pub task: String,
    /// Configuration and device.
    #[command(flatten)]
    pub train: TrainArgs,
    /// The run directory (metrics, plots, checkpoints, config).
    #[arg(long)]
    pub out: PathBuf,
    /// The run's name in the catalog (default: the directory's name).
    #[arg(long)]
    pub name: Option<String>,
}

/// A rig to act on.
#[derive(Debug, Args, Clone)]
pub struct ActRigArgs {
    /// Real rig: a camera, as NAME=realsense:SERIAL (repeatable).
    #[arg(long = "camera", value_name = "NAME=realsense:SERIAL")]
    pub cameras: Vec<String>,
    /// Real rig: the cameras' measured poses (JSON), which the success detectors need.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Sim only: simulated seconds per wall second (fast enough that planning on a CPU keeps up
    /// with the 5 Hz control rate; higher values make steps overrun).
    #[arg(long, default_value_t = 5.0)]
    pub time_scale: f64,
    /// Sim only: run in lockstep, each control step exactly one period of simulated time however
    /// long planning took (overrides --time-scale): repeatable evaluations, as fast as the
    /// machine plans, but no test of whether planning keeps up with the control rate.
    #[arg(long)]
    pub lockstep: bool,
    /// Camera image side, pixels (the recorded size; the model's own size is in its config).
    #[arg(long, default_value_t = 224)]
    pub size: usize,
    /// Watch the episodes it records live in the Foxglove app: a Foxglove WebSocket server on
    /// ADDR (default 127.0.0.1:8765) with every channel the episode files get.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = fowm_record::live::DEFAULT_LIVE_ADDR)]
    pub live: Option<std::net::SocketAddr>,
}

/// The learn subcommands.
#[derive(Debug, Subcommand)]
pub enum LearnCommand {
    /// Show what libtorch finds here: CUDA devices, cuDNN, CPU threads, and where --device auto runs.
    Devices,
    /// Offline pretraining from a subset or query, with periodic evaluation on a rig.
    Pretrain {
        /// Data, task, configuration, run directory.
        #[command(flatten)]
        run: RunArgs,
        /// Evaluate on this rig every train.eval_every updates: sim or xarm://HOST.
        #[arg(long)]
        eval_rig: Option<String>,
        /// Evaluation episodes (default: the config's train.eval_episodes).
        #[arg(long)]
        eval_episodes: Option<usize>,
        /// The evaluation rig's variant.
        #[arg(long, default_value = "base", value_parser = PossibleValuesParser::new(Variant::NAMES))]
        variant: String,
        /// The evaluation rig.
        #[command(flatten)]
        rig: ActRigArgs,
        /// Continue the run in --out from its latest checkpoint.
        #[arg(long)]
        resume: bool,
    },
    /// Online finetuning on a rig: trials acted by the planner with exploration noise, each
    /// recorded into the catalog (source `online`, run, checkpoint, trial) and learned from with
    /// balanced offline/online batches; evaluation at the fixed positions every K trials.
    Finetune {
        /// The pretraining run to start from: its weights (latest checkpoint), configuration and
        /// offline data.
        #[arg(long, required_unless_present_any = ["offline_query", "offline_subset", "scratch"])]
        from: Option<String>,
        /// Learn from scratch on the online trials alone: no pretrained weights, no offline
        /// data (the paper's "TD-MPC from scratch" baseline with --set train.algorithm=tdmpc).
        /// Needs --task; states are standardised by the first trial's statistics.
        #[arg(long, conflicts_with_all = ["from", "offline_query", "offline_subset"])]
        scratch: bool,
        /// The offline data as a catalog query (instead of the --from run's), e.g.
        /// "task=reach source=bc,teleop".
        #[arg(long, conflicts_with = "offline_subset", allow_hyphen_values = true)]
        offline_query: Option<String>,
        /// The offline data as a subset (instead of the --from run's).
        #[arg(long)]
        offline_subset: Option<String>,
        /// The task (default: the --from run's).
        #[arg(long)]
        task: Option<String>,
        /// sim or xarm://HOST.
        #[arg(long, default_value = "sim")]
        rig: String,
        /// Training trials.
        #[arg(long, default_value_t = 20)]
        trials: u32,
        /// The task's variant to finetune on (an unseen one: transfer).
        #[arg(long, default_value = "base", value_parser = PossibleValuesParser::new(Variant::NAMES))]
        variant: String,
        /// A built-in configuration or a TOML file (default: the --from run's, else cpu).
        #[arg(long)]
        config: Option<String>,
        /// Overrides, as section.key=value (repeatable), e.g. --set train.utd=2.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Where tensors live.
        #[arg(long, default_value = "auto", value_parser = devices())]
        device: String,
        /// The run directory (metrics, plots, checkpoints, config).
        #[arg(long)]
        out: PathBuf,
        /// The run's name in the catalog (default: the directory's name).
        #[arg(long)]
        name: Option<String>,
        /// Evaluate before the first trial and after every K trials.
        #[arg(long, value_name = "K", default_value_t = 10)]
        eval_every: u32,
        /// Episodes per evaluation (default: the config's train.eval_episodes).
        #[arg(long)]
        eval_episodes: Option<usize>,
        /// The rig.
        #[command(flatten)]
        rig_args: ActRigArgs,
        /// Continue the run in --out from its latest checkpoint.
        #[arg(long)]
        resume: bool,
        /// The operator sets the pace from the keyboard: Enter starts each trial, and during one
        /// x aborts it (it runs again), q stops, y/n mark it. On by default on a real rig with a
        /// terminal.
        #[arg(long)]
        pace: bool,
        /// Run each trial's updates on a learner thread while the next trial acts (true), or
        /// alternate exactly as the paper (false). Default: true on a real rig, where the arm is
        /// slow and the cores would idle; false on the sim, which reproduction relies on.
        #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
        learn_while_acting: Option<bool>,
    },
    /// Success rate of a run's checkpoint at the task's fixed evaluation positions; the
    /// episodes are recorded as `rl`, tagged `eval`, linked to the run and checkpoint.
    Eval {
        /// The run: its catalog name or its directory.
        #[arg(long)]
        run: String,
        /// The checkpoint's step (default: the latest).
        #[arg(long)]
        checkpoint: Option<u64>,
        /// sim or xarm://HOST.
        #[arg(long, default_value = "sim")]
        rig: String,
        /// Episodes: episode i starts at evaluation start i (the 18 fixed positions, then further
        /// seeded starts, so more than 18 never repeat one).
        #[arg(long, default_value_t = 18)]
        episodes: usize,
        /// The task's variant (an unseen one tests generalisation).
        #[arg(long, default_value = "base", value_parser = PossibleValuesParser::new(Variant::NAMES))]
        variant: String,
        /// The planner's uncertainty coefficient λ (default: the run's).
        #[arg(long)]
        lambda: Option<f64>,
        /// Act by planning (`plan`) or with the policy's mean action (`policy`); default: as the
        /// run's algorithm does (IQL and cloned policies act with π).
        #[arg(long)]
        act: Option<String>,
        /// Where tensors live.
        #[arg(long, default_value = "auto", value_parser = devices())]
        device: String,
        /// The rig.
        #[command(flatten)]
        rig_args: ActRigArgs,
    },
    /// The model report of a run's checkpoint: its reward head, values, dynamics and Q spread
    /// against the truth on the episodes the run held out of training, and its planner's
    /// expected return against what its evaluation episodes obtained. Written under the run as
    /// reports/STEP/report.md, report.json and PNG plots.
    Diagnose {
        /// RUN or RUN@STEP (the run's catalog name or its directory; default step: the latest).
        target: String,
        /// The planner's uncertainty coefficient λ for the planning figure (default: the run's).
        #[arg(long)]
        lambda: Option<f64>,
        /// Where tensors live.
        #[arg(long, default_value = "auto", value_parser = devices())]
        device: String,
    },
    /// A behaviour-cloning policy from a subset or query (for `fowm record policy --policy
    /// checkpoint:DIR`).
    Bc {
        /// The data to imitate, task, configuration (its model sizes and optimiser), run
        /// directory.
        #[command(flatten)]
        run: RunArgs,
        /// Updates (default: the config's train.offline_steps).
        #[arg(long)]
        steps: Option<u64>,
    },
    /// A table shaped like the paper's Table 1: success (%) at the fixed evaluation positions
    /// after 0, 10, 20 online trials, mean ± std over each method's runs (seeds), from the
    /// catalog's evaluation episodes of finetuning runs.
    Table {
        /// A row: LABEL=RUN[,RUN...] (repeatable), e.g. "ours=reach-ft-s1,reach-ft-s2".
        #[arg(long = "row", value_name = "LABEL=RUNS", required = true)]
        rows: Vec<String>,
        /// The columns: online trials seen.
        #[arg(long, value_delimiter = ',', default_value = "0,10,20")]
        at: Vec<u32>,
    },
    /// The paper's sim experiments (Tables 1, 2, 3 and the λ ablation) as one resumable plan:
    /// records and tags the offline data, freezes subsets, pretrains, finetunes, and writes
    /// docs/results.md with its plots from the catalog. A rerun skips what is done and resumes
    /// what a crash or Ctrl-C cut short.
    Reproduce {
        /// Which experiments: table1, lambda, table3, table2 (the paper's, the default); utd
        /// (ours and TD-MPC (+offline) finetuned with 4 updates per online step beside the
        /// paper's one) and lockstep (the utd part's runs again with the sim waiting for the
        /// model, so no step overruns): not in the paper, so only when asked for.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "table1,lambda,table3,table2"
        )]
        parts: Vec<String>,
        /// Which tasks (Table 3 and λ use reach).
        #[arg(long, value_delimiter = ',', default_value = "reach,pick,kitchen")]
        tasks: Vec<String>,
        /// Which learners' runs: scratch, tdmpc, ours, ours-env (λ and Table 2 are ours alone).
        /// The plan keeps its order; the others' steps wait for a run that asks for them.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "scratch,tdmpc,ours,ours-env"
        )]
        methods: Vec<String>,
        /// The configuration every run starts from.
        #[arg(long, default_value = "cpu")]
        config: String,
        /// Overrides for every run, as section.key=value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Offline pretraining updates.
        #[arg(long, default_value_t = 3000)]
        updates: u64,
        /// Seeds (train.seed), comma-separated: three, so that a cell pools enough episodes
        /// for its interval to separate the paper's effects.
        #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
        seeds: Vec<u64>,
        /// Online trials per finetuning run.
        #[arg(long, default_value_t = 20)]
        trials: u32,
        /// Evaluate before the first trial and after every K trials.
        #[arg(long, value_name = "K", default_value_t = 10)]
        eval_every: u32,
        /// Episodes per evaluation: the 18 fixed starts, then seeded ones (36 × 3 seeds pools
        /// 108 episodes per cell, a 95 % interval of about ±9 points at 50 %).
        #[arg(long, default_value_t = 36)]
        eval_episodes: usize,
        /// Simulated seconds per wall second while a model acts (planning must keep up with
        /// the 5 Hz control rate).
        #[arg(long, default_value_t = 2.0)]
        time_scale: f64,
        /// Multiplies every dataset's episode count (1: the paper's sizes).
        #[arg(long, default_value_t = 1.0)]
        data_scale: f64,
        /// Where run directories go (default: HOME/runs).
        #[arg(long)]
        runs: Option<PathBuf>,
        /// Where results.md and its plots go.
        #[arg(long, default_value = "docs")]
        docs: PathBuf,
        /// Where tensors live.
        #[arg(long, default_value = "auto", value_parser = devices())]
        device: String,
        /// Keep every finished run in this folder (its record, episodes' metadata, model
        /// reports, and a pretraining run's checkpoint), and take the runs it holds from it
        /// instead of training them again: how the plan carries from one machine or fresh
        /// clone to the next. This repository keeps its own in results/ledger.
        #[arg(long, value_name = "DIR")]
        ledger: Option<PathBuf>,
        /// Only rewrite the report from the catalog; train nothing. With --ledger, first record
        /// the data and restore the ledger's runs into this home.
        #[arg(long)]
        report_only: bool,
        /// Only print the plan, each step marked done, kept (in the ledger, to restore), begun
        /// (cut short, in the ledger, to resume) or to do.
        #[arg(long)]
        plan: bool,
    },
    /// Median ms per update and per planning call, Rust against the project's PyTorch eager
    /// implementation on the same libtorch and thread count.
    Bench {
        /// Configurations to time (default: xarm-sim and state, the paper's sizes).
        #[arg(long = "config")]
        configs: Vec<String>,
        /// Where tensors live.
        #[arg(long, default_value = "auto", value_parser = devices())]
        device: String,
        /// Timed calls per measurement (after warm-up).
        #[arg(long, default_value_t = 20)]
        iters: usize,
        /// The Python with torch 2.13 for the PyTorch side (default: the project's .torch venv).
        #[arg(long)]
        python: Option<PathBuf>,
        /// Busy threads competing for the cores while timing (the sim, cameras and recorder of a
        /// trial); 0 measures an idle machine.
        #[arg(long, default_value_t = 0)]
        load: usize,
    },
    /// Where the time of an update, a planning call or the pretraining loop goes, part by part,
    /// with the achieved GFLOP/s against this machine's measured float32 matmul peak.
    Profile {
        /// The configuration (a built-in name or a TOML file).
        #[arg(long, default_value = "cpu")]
        config: String,
        /// What to time.
        #[arg(long, value_enum, default_value = "update")]
        what: crate::profile::What,
        /// Where tensors live.
        #[arg(long, default_value = "auto", value_parser = devices())]
        device: String,
        /// Timed calls (after 3 warm-up calls).
        #[arg(long, default_value_t = 20)]
        iters: usize,
        /// Busy threads competing for the cores while timing; 0 measures an idle machine.
        #[arg(long, default_value_t = 0)]
        load: usize,
    },
}
