//! Converters between episode files and the formats tools train on: a catalog subset or query
//! read as aligned control steps (each action with the frames and state observed before it),
//! exported to a LeRobot v3.0 dataset with PNG image or MP4 video features (and checked against
//! the format's rules), LeRobot datasets (image or video) imported as catalogued episodes, and
//! replay buffers for the learner (per-camera uint8 images, state, action, reward, done and
//! mask, episode boundaries) cached on disk by content hash, with normalisation statistics
//! computed for exactly the data loaded.

pub mod bench;
pub mod buffer;
pub mod cli;
pub mod error;
pub mod image;
pub mod lerobot;
pub mod selection;
pub mod stats;
pub mod steps;
pub mod video;

pub use buffer::{BufferOptions, LoadInfo, ReplayBuffer};
pub use error::ConvertError;
pub use selection::{Member, Resolved, Selection};
pub use stats::Stats;
pub use steps::{read_steps, EpisodeSteps, StepOptions};
