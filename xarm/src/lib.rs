//! The UFactory xArm controller protocol (docs/xarm-protocol.md), written from that description:
//! command frames on port 502, the status byte, register numbers, controller error and warning
//! codes, firmware versions and the layouts they select, and the report streams (30001–30003).
//! Everything here is pure encoding and decoding over byte slices, so the TCP client and the
//! simulated controller share one implementation and every parser can be fuzzed.

pub mod client;
pub mod code;
pub mod command;
pub mod envelope;
pub mod error;
pub mod frame;
pub mod gripper;
pub mod pacer;
pub mod register;
pub mod report;
pub mod robustness;
pub mod status;
pub mod version;

pub use command::Command;
pub use error::ProtocolError;
pub use frame::{Request, Response};
pub use status::Status;
pub use version::FirmwareVersion;
