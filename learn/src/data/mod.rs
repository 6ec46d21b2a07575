//! What the model learns from: the held-out split it never trains on ([`holdout`]), replay with priorities, H-step windows and balanced
//! offline/online batches ([`replay`]), each update's seeded batch draw ([`trainer`]), and a rig's
//! observation turned into model inputs exactly as the converter fills buffers ([`inputs`]).

pub mod holdout;
pub mod inputs;
pub mod replay;
pub mod trainer;
