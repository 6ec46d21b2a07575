//! Colour classes by chromaticity (channel ratios), so that shading — which scales all three
//! channels of a face alike — does not change a pixel's class.

/// The colours detectors look for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourClass {
    /// The red prisms.
    Red,
    /// The green prism of pick's colour variant.
    Green,
    /// The blue reach target.
    Blue,
    /// The kitchen's slate-blue pot.
    Pot,
    /// The kitchen's violet-grey teapot.
    Teapot,
}

impl ColourClass {
    /// Whether the pixel `p` (RGB) is of this class.
    pub fn matches(self, p: [u8; 3]) -> bool {
        let [r, g, b] = p.map(|v| v as f32);
        match self {
            ColourClass::Red => r > 50.0 && r > 2.0 * g && r > 2.0 * b,
            ColourClass::Green => g > 50.0 && g > 1.8 * r && g > 1.8 * b,
            ColourClass::Blue => b > 50.0 && b > 1.8 * r && b > 1.8 * g,
            ColourClass::Pot => {
                b > 35.0 && b > 1.12 * g && b > 1.25 * r && b < 2.5 * r && g > 1.06 * r
            }
            ColourClass::Teapot => b > 35.0 && b > 1.15 * g && r > 1.06 * g,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ColourClass::*;

    #[test]
    fn classes_survive_shading_and_do_not_overlap() {
        // (colour, class) for every coloured thing in the sim's scenes.
        let things: [([u8; 3], Option<ColourClass>); 11] = [
            ([200, 30, 30], Some(Red)),
            ([40, 170, 60], Some(Green)),
            ([40, 70, 200], Some(Blue)),
            ([95, 112, 140], Some(Pot)),
            ([125, 105, 140], Some(Teapot)),
            ([220, 190, 40], None),  // yellow cube
            ([196, 164, 120], None), // table
            ([90, 95, 105], None),   // sink
            ([70, 70, 75], None),    // gripper metal
            ([200, 200, 205], None), // arm
            ([235, 235, 240], None), // background
        ];
        for (rgb, class) in things {
            for shade in [0.45f32, 0.6, 0.8, 1.0] {
                let p = rgb.map(|v| (v as f32 * shade) as u8);
                for c in [Red, Green, Blue, Pot, Teapot] {
                    assert_eq!(
                        c.matches(p),
                        Some(c) == class,
                        "{rgb:?} at {shade} as {c:?}"
                    );
                }
            }
        }
    }
}
