//! From a rig's name on the command line (`sim`, `xarm://HOST`) and its options to a running rig:
//! the one place that knows how each kind is put together, for the recorder, the learner and
//! anything else that acts.

use std::path::PathBuf;

use crate::cli::RigArgs;
use crate::rig::real::{read_calibration, Prompt, RealRig, RealRigConfig};
use crate::rig::{Rig, RigError, SimRig, SimRigConfig};
use fowm_camera::FrameSource;
use fowm_sim::task::TaskSpec;

/// Why a rig could not be opened from its options.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// Neither `sim` nor `xarm://HOST`.
    #[error("unknown rig {0:?}: use sim or xarm://HOST")]
    UnknownRig(String),
    /// The sim's clock factor is out of range.
    #[error("--time-scale must be above 0 and at most 100")]
    TimeScale(f64),
    /// `--lockstep` asked of a real arm, whose time nobody can stop.
    #[error("--lockstep is for the sim rig only: a real arm moves in real time")]
    LockstepOnReal,
    /// `xarm://` without a host.
    #[error("--rig xarm://HOST needs the control box's address, e.g. xarm://192.168.1.222")]
    NoHost,
    /// A `--camera` argument that is not `NAME=realsense:SERIAL`.
    #[error("--camera {arg}: {why}")]
    Camera {
        /// The argument as given.
        arg: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// A real rig without camera poses.
    #[error(
        "a real rig needs --calibration FILE with each camera's pose (the success detectors map \
         pixels to the table with it)"
    )]
    NoCalibration,
    /// The calibration file lacks a camera that was named.
    #[error("{} has no pose for camera {camera}", file.display())]
    NoPose {
        /// The calibration file.
        file: PathBuf,
        /// The camera without a pose.
        camera: String,
    },
    /// RealSense cameras were asked for in a build without them.
    #[error(
        "this fowm was built without RealSense support; build it with \
         `cargo build --release --features realsense` (needs librealsense >= 2.56)"
    )]
    NoRealSense,
    /// The simulated controller or its scene did not start.
    #[error("starting the sim rig")]
    Sim(#[source] RigError),
    /// The control box did not answer, or refused the bring-up.
    #[error("connecting to the arm at {host}")]
    Connect {
        /// The control box.
        host: String,
        /// What went wrong.
        #[source]
        source: RigError,
    },
    /// Reading the calibration or opening a camera failed.
    #[error(transparent)]
    Rig(#[from] RigError),
}

/// Opens the rig `args.rig` names, set up for `spec`: the sim rig in this process, or the arm at
/// `xarm://HOST` with the RealSense cameras `args.cameras` at their poses in
/// `args.calibration` (asking the operator on the terminal to arrange each start).
pub fn open(args: &RigArgs, spec: TaskSpec) -> Result<Box<dyn Rig>, OpenError> {
    match args.rig.as_str() {
        "sim" => {
            if !(args.time_scale > 0.0 && args.time_scale <= 100.0) {
                return Err(OpenError::TimeScale(args.time_scale));
            }
            let rig = SimRig::start(SimRigConfig {
                image_size: args.size,
                time_scale: args.time_scale,
                lockstep: args.lockstep,
                ..SimRigConfig::new(spec)
            })
            .map_err(OpenError::Sim)?;
            Ok(Box::new(rig))
        }
        other => match other.strip_prefix("xarm://") {
            Some(_) if args.lockstep => Err(OpenError::LockstepOnReal),
            Some(host) => real(args, spec, host),
            None => Err(OpenError::UnknownRig(other.to_string())),
        },
    }
}

/// The cameras named on the command line: (name, serial).
fn camera_args(args: &RigArgs) -> Result<Vec<(String, String)>, OpenError> {
    args.cameras
        .iter()
        .map(|c| {
            let bad = |why| OpenError::Camera {
                arg: c.clone(),
                why,
            };
            let (name, dev) = c
                .split_once('=')
                .ok_or_else(|| bad("expected NAME=realsense:SERIAL"))?;
            let serial = dev
                .strip_prefix("realsense:")
                .ok_or_else(|| bad("only realsense:SERIAL cameras exist"))?;
            Ok((name.to_string(), serial.to_string()))
        })
        .collect()
}

fn real(args: &RigArgs, spec: TaskSpec, host: &str) -> Result<Box<dyn Rig>, OpenError> {
    if host.is_empty() {
        return Err(OpenError::NoHost);
    }
    let cams = camera_args(args)?;
    let calib_path = args.calibration.as_ref().ok_or(OpenError::NoCalibration)?;
    let calib = read_calibration(calib_path)?;
    let mut cameras = Vec::new();
    for (name, serial) in &cams {
        let pose = *calib.get(name).ok_or_else(|| OpenError::NoPose {
            file: calib_path.clone(),
            camera: name.clone(),
        })?;
        cameras.push((name.clone(), format!("realsense:{serial}"), pose));
    }
    let source = realsense_cameras(&cams, args.size)?;
    let prompt: Prompt = Box::new(|msg: &str| {
        eprintln!("{msg}");
        let mut line = String::new();
        std::io::stdin().read_line(&mut line).is_ok() && line.trim() != "q"
    });
    let rig = RealRig::connect(
        RealRigConfig {
            spec,
            host: host.to_string(),
            fps: 5.0,
            envelope: Default::default(),
            cameras,
        },
        source,
        prompt,
    )
    .map_err(|source| OpenError::Connect {
        host: host.to_string(),
        source,
    })?;
    Ok(Box::new(rig))
}

#[cfg(feature = "realsense")]
fn realsense_cameras(
    cams: &[(String, String)],
    size: usize,
) -> Result<Box<dyn FrameSource>, OpenError> {
    use fowm_camera::realsense::{RealSenseCamera, RealSenseConfig};
    let mut set: Vec<Box<dyn FrameSource>> = Vec::new();
    for (name, serial) in cams {
        let cam = RealSenseCamera::open(RealSenseConfig {
            serial: Some(serial.clone()),
            depth: true,
            ..RealSenseConfig::new(name, size)
        })
        .map_err(RigError::from)?;
        set.push(Box::new(cam));
    }
    Ok(Box::new(fowm_camera::CameraSet::new(set)))
}

#[cfg(not(feature = "realsense"))]
fn realsense_cameras(
    _cams: &[(String, String)],
    _size: usize,
) -> Result<Box<dyn FrameSource>, OpenError> {
    Err(OpenError::NoRealSense)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Args {
        #[command(flatten)]
        rig: RigArgs,
    }

    fn args(a: &[&str]) -> RigArgs {
        let mut v = vec!["t", "--task", "reach"];
        v.extend_from_slice(a);
        Args::parse_from(v).rig
    }

    #[test]
    fn bad_rig_options_are_named_before_anything_starts() {
        let spec = TaskSpec::parse("reach", "base").unwrap();
        let err = |a: &[&str]| open(&args(a), spec).err().expect("refused").to_string();
        assert_eq!(
            err(&["--rig", "robot"]),
            "unknown rig \"robot\": use sim or xarm://HOST"
        );
        assert!(err(&["--time-scale", "0"]).contains("--time-scale"));
        assert!(err(&["--rig", "xarm://"]).contains("needs the control box's address"));
        assert!(err(&["--rig", "xarm://h", "--lockstep"]).contains("sim rig only"));
        assert!(err(&["--rig", "xarm://h", "--camera", "front"]).contains("--camera front"));
        assert!(err(&["--rig", "xarm://h", "--camera", "front=usb:1"])
            .contains("only realsense:SERIAL"));
        assert!(err(&["--rig", "xarm://h"]).contains("--calibration FILE"));
    }

    #[test]
    fn the_sim_rig_opens_for_its_task() {
        let spec = TaskSpec::parse("pick", "base").unwrap();
        let rig = open(&args(&["--size", "64", "--time-scale", "20"]), spec).unwrap();
        assert_eq!(rig.spec(), spec);
    }
}
