//! The status byte of every command reply.

/// The status byte (offset 7 of a reply). Bits (docs/xarm-protocol.md §2): 0x08 result invalid /
/// execution failed, 0x10 the arm cannot move now, 0x20 a warning is pending, 0x40 an error is
/// pending. The payload is present and valid whatever the bits say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status(pub u8);

impl Status {
    /// Execution failed / result invalid (0x08).
    pub const INVALID: u8 = 0x08;
    /// The arm cannot move now: not enabled, stopped or in error (0x10).
    pub const CANNOT_MOVE: u8 = 0x10;
    /// A warning is pending (0x20); read it with register 15.
    pub const WARNING: u8 = 0x20;
    /// An error is pending (0x40); read it with register 15.
    pub const ERROR: u8 = 0x40;

    /// True when the reply reports nothing at all.
    pub fn is_clear(self) -> bool {
        self.0 & (Self::INVALID | Self::CANNOT_MOVE | Self::WARNING | Self::ERROR) == 0
    }

    /// Execution failed.
    pub fn invalid(self) -> bool {
        self.0 & Self::INVALID != 0
    }

    /// The arm refuses motion now.
    pub fn cannot_move(self) -> bool {
        self.0 & Self::CANNOT_MOVE != 0
    }

    /// A warning is pending.
    pub fn has_warning(self) -> bool {
        self.0 & Self::WARNING != 0
    }

    /// An error is pending.
    pub fn has_error(self) -> bool {
        self.0 & Self::ERROR != 0
    }

    /// The vendor SDK's result code for this byte, with its precedence: 0x08 → 10, else 0x40 → 1,
    /// else 0x20 → 2, else 0. (The SDK turns 0x10 on a motion command into 9 separately.)
    pub fn sdk_code(self) -> u8 {
        if self.invalid() {
            10
        } else if self.has_error() {
            1
        } else if self.has_warning() {
            2
        } else {
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn precedence_follows_the_sdk() {
        assert_eq!(Status(0).sdk_code(), 0);
        assert_eq!(Status(0x20).sdk_code(), 2);
        assert_eq!(Status(0x60).sdk_code(), 1);
        assert_eq!(Status(0x68).sdk_code(), 10);
        assert!(Status(0x10).cannot_move() && !Status(0x10).is_clear());
        assert!(Status(0x81).is_clear(), "reserved bits are not reports");
    }
}
