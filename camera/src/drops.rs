//! Frame-number bookkeeping: gaps in a device's frame counter are frames it dropped; a number
//! seen again (librealsense's syncer re-delivers a frame to pair it with a newer one) is a repeat
//! the recorder must not store twice.

/// What a new frame number means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The first frame, or the next after the previous one, or after a gap (`dropped` frames
    /// missing in between).
    New {
        /// Frames missing between the previous one and this one.
        dropped: u64,
    },
    /// The same frame again, or an older one.
    Repeat,
}

/// Counts drops and repeats on one stream.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameCounter {
    last: Option<u64>,
    /// Frames missing so far.
    pub dropped: u64,
    /// Frames seen again so far.
    pub repeated: u64,
    /// New frames so far.
    pub received: u64,
}

impl FrameCounter {
    /// Records the arrival of `frame_number`.
    pub fn arrive(&mut self, frame_number: u64) -> Arrival {
        match self.last {
            Some(last) if frame_number <= last => {
                self.repeated += 1;
                Arrival::Repeat
            }
            prev => {
                let dropped = prev.map_or(0, |l| frame_number - l - 1);
                self.dropped += dropped;
                self.received += 1;
                self.last = Some(frame_number);
                Arrival::New { dropped }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_drops_and_repeats_are_not_new() {
        let mut c = FrameCounter::default();
        assert_eq!(c.arrive(1), Arrival::New { dropped: 0 });
        assert_eq!(c.arrive(2), Arrival::New { dropped: 0 });
        assert_eq!(c.arrive(2), Arrival::Repeat);
        assert_eq!(c.arrive(5), Arrival::New { dropped: 2 });
        assert_eq!(c.arrive(4), Arrival::Repeat);
        assert_eq!((c.received, c.dropped, c.repeated), (3, 2, 2));
    }
}
