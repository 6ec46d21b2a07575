//! Physical quantities with their unit in the type, so a millimetre never meets a metre unnoticed.

use serde::{Deserialize, Serialize};

macro_rules! quantity {
    ($(#[$doc:meta])* $name:ident, $unit:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default, Serialize, Deserialize, schemars::JsonSchema)]
        #[serde(transparent)]
        pub struct $name(pub f32);

        impl $name {
            /// The unit's symbol.
            pub const UNIT: &'static str = $unit;

            /// The number in this unit.
            pub fn get(self) -> f32 {
                self.0
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "{} {}", self.0, $unit)
            }
        }
    };
}

quantity!(
    /// A length in millimetres (the xArm's Cartesian unit).
    Millimetres,
    "mm"
);
quantity!(
    /// A linear speed in millimetres per second.
    MillimetresPerSecond,
    "mm/s"
);
quantity!(
    /// A linear acceleration in millimetres per second squared.
    MillimetresPerSecond2,
    "mm/s²"
);
quantity!(
    /// An angle in radians (the xArm's wire unit for angles).
    Radians,
    "rad"
);
