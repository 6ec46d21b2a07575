//! A fixed-rate schedule for servo streaming: each step starts at its slot, not "10 ms after the
//! last one finished", so the rate does not drift with call latency. A plain sleep wakes up late
//! by the OS's timer slack (milliseconds on a busy machine), so the pacer sleeps to just before the
//! slot and yields the rest of the way.

use std::time::{Duration, Instant};

/// How long before a slot the pacer stops sleeping and starts yielding.
const SPIN: Duration = Duration::from_micros(1500);

/// Slots every `period` from a start instant.
#[derive(Debug, Clone)]
pub struct Pacer {
    start: Instant,
    period: Duration,
    step: u64,
}

/// When a step started relative to its slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// The step's index.
    pub step: u64,
    /// How late it started, ms (0 when on time).
    pub late_ms: f64,
    /// Whether it started after the next slot had begun (the previous step overran).
    pub overrun: bool,
}

impl Pacer {
    /// A schedule at `hz` starting now.
    pub fn new(hz: f64) -> Self {
        Pacer {
            start: Instant::now(),
            period: Duration::from_secs_f64(1.0 / hz),
            step: 0,
        }
    }

    /// Waits for the next slot and says how late it was reached. A step that is already past
    /// its slot returns at once (no catching up by bursts: the next slot stays on the grid).
    pub fn wait(&mut self) -> Slot {
        let slot = self.start + self.period.mul_f64(self.step as f64);
        loop {
            let now = Instant::now();
            if now >= slot {
                break;
            }
            let left = slot - now;
            if left > SPIN {
                std::thread::sleep(left - SPIN);
            } else {
                std::thread::yield_now();
            }
        }
        let late = Instant::now().duration_since(slot);
        let s = Slot {
            step: self.step,
            late_ms: late.as_secs_f64() * 1e3,
            overrun: late >= self.period,
        };
        // Skip slots that are already gone, so a stall does not become a burst.
        let behind = (late.as_nanos() / self.period.as_nanos().max(1)) as u64;
        self.step += 1 + behind;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_grid_and_skips_missed_slots() {
        let mut p = Pacer::new(200.0);
        let t0 = Instant::now();
        let first = p.wait();
        assert_eq!(first.step, 0);
        p.wait();
        // A stall of three periods: the next slot is the one after it, not three quick ones.
        std::thread::sleep(Duration::from_millis(16));
        let late = p.wait();
        assert!(late.overrun, "{late:?}");
        let next = p.wait();
        assert!(next.step > late.step + 1, "{late:?} then {next:?}");
        assert!(t0.elapsed() >= Duration::from_millis(20));
    }
}
