//! The axis remap of AXIS_MAP_CONFIG and AXIS_MAP_SIGN (datasheet 3.4): the
//! one place where the two registers, the profile's `axis_remap` and the
//! matrix they stand for meet. The sensor's bring-up writes them, the
//! emulator applies them, the plugin checks a profile's remap with them.

use crate::mounting::{AxisError, SignedAxis};
use nalgebra::Matrix3;

/// The reset remap: X, Y, Z from chip x, y, z.
pub const IDENTITY_REMAP: [SignedAxis; 3] = [
    SignedAxis::new(0, false),
    SignedAxis::new(1, false),
    SignedAxis::new(2, false),
];

/// AXIS_MAP_CONFIG and AXIS_MAP_SIGN of a remap, if it is a rotation (each
/// chip axis once, right-handed).
pub fn remap_registers(remap: [SignedAxis; 3]) -> Result<(u8, u8), AxisError> {
    let mut config = 0u8;
    let mut sign = 0u8;
    for (i, a) in remap.iter().enumerate() {
        config |= (a.axis as u8) << (2 * i);
        if a.negative {
            sign |= 1 << (2 - i);
        }
    }
    match remap_rotation(config, sign) {
        Some(_) => Ok((config, sign)),
        None => Err(AxisError::NotARotation(remap)),
    }
}

/// The axis remap of AXIS_MAP_CONFIG and AXIS_MAP_SIGN as the matrix taking
/// chip-frame vectors to reported-frame vectors, unless an axis repeats.
/// The matrix may mirror the frame (determinant −1); see [`remap_rotation`].
pub fn remap_matrix(config: u8, sign: u8) -> Option<Matrix3<f64>> {
    let mut m = Matrix3::zeros();
    let mut used = [false; 3];
    for i in 0..3 {
        let axis = ((config >> (2 * i)) & 0x03) as usize;
        if axis > 2 || used[axis] {
            return None;
        }
        used[axis] = true;
        let negative = (sign >> (2 - i)) & 1 == 1;
        m[(i, axis)] = if negative { -1.0 } else { 1.0 };
    }
    Some(m)
}

/// The remap as a rotation, if it is one (each axis once, right-handed).
pub fn remap_rotation(config: u8, sign: u8) -> Option<Matrix3<f64>> {
    remap_matrix(config, sign).filter(|m| m.determinant() > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remaps_that_repeat_an_axis_or_mirror_the_frame_are_refused() {
        assert_eq!(remap_matrix(0x24, 0), Some(Matrix3::identity()));
        assert!(
            remap_rotation(0x21, 0).is_none(),
            "x and y swapped alone mirror the frame"
        );
        assert!(
            remap_rotation(0x21, 0x04).is_some(),
            "the datasheet's placement P0"
        );
        assert!(remap_matrix(0x00, 0).is_none(), "every axis from chip x");
        assert!(
            remap_rotation(0x24, 0b100).is_none(),
            "one axis negated mirrors the frame"
        );
        assert!(
            remap_matrix(0x24, 0b100).is_some(),
            "but is a remap the sensor takes"
        );
        assert!(
            remap_rotation(0x24, 0b110).is_some(),
            "two negated is a rotation"
        );
    }

    #[test]
    fn the_registers_of_a_remap_read_back_as_it() {
        let swapped = [
            SignedAxis::new(1, false),
            SignedAxis::new(0, false),
            SignedAxis::new(2, true),
        ];
        let (config, sign) = remap_registers(swapped).unwrap();
        assert_eq!((config, sign), (0x21, 0x01));
        let m = remap_rotation(config, sign).unwrap();
        assert_eq!(m[(0, 1)], 1.0);
        assert_eq!(m[(2, 2)], -1.0);
        assert_eq!(
            remap_registers([SignedAxis::new(0, false); 3]),
            Err(AxisError::NotARotation([SignedAxis::new(0, false); 3]))
        );
    }
}
