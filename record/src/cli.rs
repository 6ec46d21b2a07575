//! Command-line arguments of `fowm sim` (and later `fowm record`), parsed here and executed by the
//! `fowm` binary.

use std::net::IpAddr;

use clap::{Args, Subcommand};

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
        /// Put the arm in a task's scene: reach, pick or kitchen.
        #[arg(long)]
        task: Option<String>,
        /// The task's variant (reach: base, distractor, shape; pick: base, distractor, colour;
        /// kitchen: base, distractor).
        #[arg(long, default_value = "base", requires = "task")]
        variant: String,
        /// Seed of the start state.
        #[arg(long, default_value_t = 0, requires = "task")]
        seed: u64,
    },
    /// Write what each camera of a task's start state sees, side by side, into one PNG.
    Render {
        /// reach, pick or kitchen.
        #[arg(long)]
        task: String,
        /// The task's variant.
        #[arg(long, default_value = "base")]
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
