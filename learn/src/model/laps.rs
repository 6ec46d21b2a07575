//! A stopwatch threaded through the update: [`Laps`] gives the time since the previous lap to a
//! [`Part`] of the update (replay, batch assembly, the losses, both backward passes, the
//! optimisers, the target's EMA). Switched off (the default in every loop) a lap is one branch;
//! switched on it reads the clock, after waiting for the GPU where there is one, so each part is
//! charged for its own kernels. `fowm learn profile` reports the totals.

use std::time::Instant;

use tch::Device;

/// A part of one update, in the order an update runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Part {
    /// The prioritised draw of window starts (CDF over the buffer, IS weights).
    ReplayDraw,
    /// Gathering the drawn windows into tensors (uint8 to float, shifts, stacking).
    BatchAssembly,
    /// Copying the batch to the device.
    HostToDevice,
    /// The target encoder on o_1..o_H (no gradient).
    TargetEncoder,
    /// The online encoder on o_1..o_H for the TD target (no gradient).
    EncoderNoGrad,
    /// The online encoder on o_0 (with gradient).
    EncoderForward,
    /// Dynamics and reward heads through the H-step latent rollout.
    Rollout,
    /// The online Q ensemble on all H latents.
    QEnsemble,
    /// V and the target Qs (TD target, V's target).
    ValueHeads,
    /// The loss arithmetic (masks, ρ weights, sums).
    Losses,
    /// Backward through the heads down to the encoder's output.
    HeadsBackward,
    /// Backward through the encoder.
    EncoderBackward,
    /// The model's gradient-norm clip.
    Clip,
    /// The model's Adam step.
    Adam,
    /// The policy's loss, backward, clip and Adam.
    Policy,
    /// The target's EMA.
    TargetEma,
    /// Results read back to the host (losses, priorities) and written to the buffers.
    HostCopies,
}

impl Part {
    /// Every part, in update order.
    pub const ALL: [Part; 17] = [
        Part::ReplayDraw,
        Part::BatchAssembly,
        Part::HostToDevice,
        Part::TargetEncoder,
        Part::EncoderNoGrad,
        Part::EncoderForward,
        Part::Rollout,
        Part::QEnsemble,
        Part::ValueHeads,
        Part::Losses,
        Part::HeadsBackward,
        Part::EncoderBackward,
        Part::Clip,
        Part::Adam,
        Part::Policy,
        Part::TargetEma,
        Part::HostCopies,
    ];

    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Part::ReplayDraw => "replay draw",
            Part::BatchAssembly => "batch assembly",
            Part::HostToDevice => "host to device",
            Part::TargetEncoder => "target encoder (o1..oH)",
            Part::EncoderNoGrad => "online encoder, no grad (o1..oH)",
            Part::EncoderForward => "online encoder forward (o0)",
            Part::Rollout => "dynamics + reward rollout",
            Part::QEnsemble => "Q ensemble",
            Part::ValueHeads => "V, target Qs",
            Part::Losses => "loss arithmetic",
            Part::HeadsBackward => "backward: heads",
            Part::EncoderBackward => "backward: encoder",
            Part::Clip => "grad-norm clip",
            Part::Adam => "Adam (model)",
            Part::Policy => "policy step (loss, backward, Adam)",
            Part::TargetEma => "target EMA",
            Part::HostCopies => "host copies, priority write-back",
        }
    }
}

/// A stopwatch over the parts of updates; off unless made with [`Laps::on`].
#[derive(Debug)]
pub struct Laps {
    on: Option<Device>,
    last: Instant,
    totals: Vec<(Part, f64, u64)>,
}

impl Default for Laps {
    fn default() -> Self {
        Laps::off()
    }
}

impl Laps {
    /// A stopwatch that records nothing.
    pub fn off() -> Self {
        Laps {
            on: None,
            last: Instant::now(),
            totals: Vec::new(),
        }
    }

    /// A stopwatch timing work on `device` (synchronising a GPU at every lap).
    pub fn on(device: Device) -> Self {
        Laps {
            on: Some(device),
            last: Instant::now(),
            totals: Vec::new(),
        }
    }

    /// Whether it records.
    pub fn is_on(&self) -> bool {
        self.on.is_some()
    }

    fn sync(&self) {
        if let Some(Device::Cuda(i)) = self.on {
            tch::Cuda::synchronize(i as i64);
        }
    }

    /// Starts timing from now (time since the last lap is given to nobody).
    pub fn restart(&mut self) {
        if self.on.is_some() {
            self.sync();
            self.last = Instant::now();
        }
    }

    /// Gives the time since the previous lap to `part`.
    pub fn lap(&mut self, part: Part) {
        if self.on.is_none() {
            return;
        }
        self.sync();
        let now = Instant::now();
        let ms = (now - self.last).as_secs_f64() * 1e3;
        self.last = now;
        match self.totals.iter_mut().find(|(p, _, _)| *p == part) {
            Some((_, t, n)) => {
                *t += ms;
                *n += 1;
            }
            None => self.totals.push((part, ms, 1)),
        }
    }

    /// Total milliseconds per part, in update order (parts never lapped are left out).
    pub fn totals(&self) -> Vec<(Part, f64)> {
        let mut v: Vec<(Part, f64)> = self.totals.iter().map(|(p, t, _)| (*p, *t)).collect();
        v.sort_by_key(|(p, _)| *p);
        v
    }

    /// Forgets every total.
    pub fn clear(&mut self) {
        self.totals.clear();
        self.restart();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_charge_each_part_its_own_time_and_off_records_nothing() {
        let mut laps = Laps::on(Device::Cpu);
        std::thread::sleep(std::time::Duration::from_millis(20));
        laps.lap(Part::Adam);
        std::thread::sleep(std::time::Duration::from_millis(5));
        laps.lap(Part::ReplayDraw);
        laps.lap(Part::Adam);
        let t = laps.totals();
        assert_eq!(t[0].0, Part::ReplayDraw, "update order, not lap order");
        assert!(t[0].1 >= 5.0 && t[0].1 < 20.0, "{t:?}");
        assert!(t[1].1 >= 20.0, "{t:?}");
        let mut off = Laps::off();
        off.lap(Part::Adam);
        assert!(off.totals().is_empty() && !off.is_on());
    }
}
