//! The world model and its maths: the TOLD networks ([`told`]), one update's losses
//! ([`losses`]) and the step that applies them ([`agent`], with Adam in [`optim`]), the
//! uncertainty-regularised planner ([`planner`]), and the stopwatch an update is timed with
//! ([`laps`]). Nothing here reads the catalog or a rig.

pub mod agent;
pub mod laps;
pub mod losses;
pub mod optim;
pub mod planner;
pub mod told;
