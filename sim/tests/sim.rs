//! fowm-sim's integration tests, in one binary: the xArm client and the vendor's SDK against the simulated controller.

mod vendor_sdk;
mod xarm_client;
