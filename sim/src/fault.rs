//! Fault injection for tests: what a real controller or network can do to a client.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};

/// Switches a test flips to make the simulated controller misbehave. All default to off.
#[derive(Debug, Default)]
pub struct Faults {
    /// Swallow requests without replying.
    pub no_reply: AtomicBool,
    /// Delay every reply by this many milliseconds.
    pub reply_delay_ms: AtomicU64,
    /// Bumped to close every command connection open at that moment.
    pub command_epoch: AtomicU64,
    /// Bumped to close every report connection open at that moment.
    pub report_epoch: AtomicU64,
    /// Raise this controller error on the next motion command (0 = none): 21 kinematic, 23 joint
    /// limit, 31 collision.
    pub error_on_motion: AtomicU8,
    /// Report this gripper error code (0 = none).
    pub gripper_error: AtomicU8,
    /// The sim cameras stop delivering (as an unplugged camera does).
    pub cameras_dead: AtomicBool,
}

impl Faults {
    /// Closes every command connection now (the client sees the peer hang up).
    pub fn drop_command_connections(&self) {
        self.command_epoch.fetch_add(1, Ordering::SeqCst);
    }

    /// Closes every report connection now.
    pub fn drop_report_connections(&self) {
        self.report_epoch.fetch_add(1, Ordering::SeqCst);
    }

    /// Clears every fault.
    pub fn clear(&self) {
        self.no_reply.store(false, Ordering::SeqCst);
        self.reply_delay_ms.store(0, Ordering::SeqCst);
        self.error_on_motion.store(0, Ordering::SeqCst);
        self.gripper_error.store(0, Ordering::SeqCst);
        self.cameras_dead.store(false, Ordering::SeqCst);
    }
}
