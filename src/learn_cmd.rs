//! `fowm learn ...`

use std::process::ExitCode;

use fowm_learn::cli::{LearnArgs, LearnCommand};
use fowm_learn::DeviceReport;

use crate::cli::Cli;

pub fn run(cli: &Cli, args: &LearnArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        LearnCommand::Devices => {
            let r = DeviceReport::probe();
            if cli.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "cuda": r.cuda, "cuda_backend": r.cuda_backend,
                        "cuda_devices": r.cuda_devices, "cudnn": r.cudnn,
                        "cpu_threads": r.cpu_threads, "auto_device": r.auto_device,
                    })
                );
            } else {
                println!("cuda:         {} ({} device(s))", r.cuda, r.cuda_devices);
                println!(
                    "cuda backend: {}",
                    if r.cuda_backend {
                        "loaded"
                    } else {
                        "not loaded (CPU-only libtorch?)"
                    }
                );
                println!("cudnn:        {}", r.cudnn);
                println!("cpu threads:  {}", r.cpu_threads);
                println!("--device auto runs on {}", r.auto_device);
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
