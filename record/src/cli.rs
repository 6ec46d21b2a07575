//! Command-line arguments of `fowm sim` (and later `fowm record`), parsed here and executed by the
//! `fowm` binary.

use std::net::IpAddr;

use clap::builder::PossibleValuesParser;
use clap::{Args, Subcommand};
use fowm_sim::task::{TaskKind, Variant};

/// `fowm sim ...`
#[derive(Debug, Args)]
pub struct SimArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: SimCommand,
}

/// The sim subcommands.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Run the simulated xArm 7 controller: the command port and the 30002/30003 report streams,
    /// speaking the real protocol, until interrupted (Ctrl-C).
    Serve {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1")]
        host: IpAddr,
        /// Command port (a real arm uses 502, which needs root or CAP_NET_BIND_SERVICE).
        #[arg(long, default_value_t = 502)]
        port: u16,
        /// Rich report port (the vendor SDK only knows 30002).
        #[arg(long, default_value_t = 30002)]
        rich_port: u16,
        /// Real-time report port.
        #[arg(long, default_value_t = 30003)]
        real_port: u16,
        /// Put the arm in a task's scene.
        #[arg(long, value_parser = PossibleValuesParser::new(TaskKind::NAMES))]
        task: Option<String>,
        /// The task's variant (reach: base, distractor, shape; pick: base, distractor, colour;
        /// kitchen: base, distractor).
        #[arg(long, default_value = "base", requires = "task", value_parser = PossibleValuesParser::new(Variant::NAMES))]
        variant: String,
        /// Seed of the start state.
        #[arg(long, default_value_t = 0, requires = "task")]
        seed: u64,
    },
    /// Write what each camera of a task's start state sees, side by side, into one PNG.
    Render {
        /// The task.
        #[arg(long, value_parser = PossibleValuesParser::new(TaskKind::NAMES))]
        task: String,
        /// The task's variant.
        #[arg(long, default_value = "base", value_parser = PossibleValuesParser::new(Variant::NAMES))]
        variant: String,
        /// Seed of the start state.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Image size (square), pixels: 224 and 84 are the pipeline's sizes.
        #[arg(long, default_value_t = 224)]
        size: usize,
        /// The PNG to write.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Measure rendering frames/s at 224 and 84 pixels on one core, the client's round-trip
    /// latency per call against the simulated controller, servo streaming rate and jitter at
    /// 100 Hz, and the success detectors' precision and recall against the sim's ground truth.
    Bench {
        /// Round trips per call kind.
        #[arg(long, default_value_t = 2000)]
        calls: usize,
        /// Seconds of servo streaming.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Random states per task and variant on which the success detectors are scored
        /// against the sim's ground truth (0 skips them).
        #[arg(long, default_value_t = 500)]
        states: usize,
    },
}

/// `fowm record ...`
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// What to record.
    #[command(subcommand)]
    pub command: RecordCommand,
}

/// Where and what to record, shared by the recording subcommands.
#[derive(Debug, Clone, Args)]
pub struct RigArgs {
    /// The rig: `sim` (the simulated controller in-process, driven over TCP by the same client
    /// as a real arm, with rendered cameras) or `xarm://HOST` (a real control box).
    #[arg(long, default_value = "sim")]
    pub rig: String,
    /// Real rig: a camera, as NAME=realsense:SERIAL (repeat for each; the tasks use `front`,
    /// and kitchen also `top`).
    #[arg(long = "camera", value_name = "NAME=realsense:SERIAL")]
    pub cameras: Vec<String>,
    /// Real rig: the cameras' measured poses (JSON: {"front": {"eye": [x,y,z], "look_at":
    /// [x,y,z]}}, mm in the robot base frame), which the success detectors need.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<std::path::PathBuf>,
    /// The task.
    #[arg(long, value_parser = PossibleValuesParser::new(TaskKind::NAMES))]
    pub task: String,
    /// The task's variant (reach: base, distractor, shape; pick: base, distractor, colour;
    /// kitchen: base, distractor).
    #[arg(long, default_value = "base", value_parser = PossibleValuesParser::new(Variant::NAMES))]
    pub variant: String,
    /// Episodes to record.
    #[arg(long, default_value_t = 1)]
    pub episodes: u64,
    /// Seed of the first episode's start state (and policy noise); episode i uses seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start at the task's fixed evaluation positions instead of seeded ones: episode i takes
    /// position (seed + i) mod 18, so --seed 4 --episodes 1 is evaluation position 4.
    #[arg(long)]
    pub eval: bool,
    /// Control steps before the time limit (default: the task's).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Keep going after the detector reports success (until the time limit).
    #[arg(long)]
    pub no_end_on_success: bool,
    /// Who operates the rig.
    #[arg(long)]
    pub operator: Option<String>,
    /// Sim only: simulated seconds per wall second (faster than real time for bulk recording).
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Sim only: run in lockstep, each control step exactly one period of simulated time however
    /// long the policy and the recorder took (overrides --time-scale). The same seed then gives
    /// the same episode on any machine under any load, as fast as it can be computed; without
    /// it the sim follows the wall clock as a real arm does, and slow steps overrun.
    #[arg(long)]
    pub lockstep: bool,
    /// Camera image side, pixels.
    #[arg(long, default_value_t = 224)]
    pub size: usize,
    /// Watch the recording live in the Foxglove app: a Foxglove WebSocket server on ADDR
    /// (default 127.0.0.1:8765; open ws://ADDR in Foxglove) publishing every channel the episode
    /// file gets, with the same schemas, plus the arm's pose on /tf for the 3D panel.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::live::DEFAULT_LIVE_ADDR)]
    pub live: Option<std::net::SocketAddr>,
}

/// The record subcommands.
#[derive(Debug, Subcommand)]
pub enum RecordCommand {
    /// Keyboard teleoperation in this terminal: arrows move in x/y, w/s up/down, space opens or
    /// closes the gripper; Enter starts an episode, y/n end it as success/failure (overriding the
    /// detector), x discards it, q quits. A status line shows the episode as it runs.
    Teleop {
        /// Rig and episodes (--episodes is the most to record; q stops earlier).
        #[command(flatten)]
        rig: RigArgs,
    },
    /// Run a policy: `checkpoint:RUN_DIR[@STEP]` (a trained model), `scripted[:noise=N]` (a noisy
    /// expert for the sim tasks; the default noise
    /// gives about 50 % success) or `explore`.
    Policy {
        /// Rig and episodes.
        #[command(flatten)]
        rig: RigArgs,
        /// The policy.
        #[arg(long, default_value = "scripted")]
        policy: String,
        /// The source recorded in the metadata.
        #[arg(long, default_value = "bc", value_parser = ["bc", "rl", "scripted"])]
        source: String,
    },
    /// Scripted exploration: smooth random motion with pushes into the workspace boundary (the
    /// paper's "diverse" trajectories).
    Explore {
        /// Rig and episodes.
        #[command(flatten)]
        rig: RigArgs,
    },
    /// Salvage the episodes a crashed recorder left `recording` (also done whenever a recorder
    /// starts).
    Recover,
    /// Can this PC keep up? Two cameras at 30 fps plus state at 100 Hz into the episode writer
    /// for one episode, from sim-size frames and from 640x480 captures: drops, CPU, MB/s, save
    /// time.
    Bench {
        /// Seconds per episode.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
    },
}
