//! Episode readers and converters: LeRobot v3 export and import, replay buffers for the learner
//! (per-camera uint8 images, state, action, reward, done, episode boundaries, with an on-disk cache
//! keyed by a subset's content hash), and dataset statistics computed for exactly the subset
//! trained on.
//!
//! This crate is still empty: it arrives with the converter issue. Its place in the workspace is
//! fixed now so the layering holds from the start.
