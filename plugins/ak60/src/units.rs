//! The AK60-6's mechanics, as its frames need them (CubeMars AK Series
//! Module Driver Manual V1.0.18 §5): 6:1 gearbox, 14 pole pairs, KV 80.

use std::f64::consts::PI;

/// Gear ratio, rotor turns per output turn.
pub const GEAR_RATIO: f64 = 6.0;
/// Pole pairs of the rotor.
pub const POLE_PAIRS: f64 = 14.0;
/// Electrical RPM per rad/s of the output shaft: 60·14·6 / 2π ≈ 802.1.
pub const ERPM_PER_OUTPUT_RAD_S: f64 = 60.0 * POLE_PAIRS * GEAR_RATIO / (2.0 * PI);

/// Output-shaft speed of `erpm`, rad/s (ERPM · 2π / (60·14·6)).
pub fn erpm_to_output_rad_s(erpm: f64) -> f64 {
    erpm / ERPM_PER_OUTPUT_RAD_S
}

/// Electrical RPM of an output-shaft speed in rad/s.
pub fn output_rad_s_to_erpm(rad_s: f64) -> f64 {
    rad_s * ERPM_PER_OUTPUT_RAD_S
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erpm_scale_is_the_manuals() {
        // The reference: output speed ≈ ERPM · 1.2467e-3 rad/s.
        assert!((erpm_to_output_rad_s(1.0) - 1.2467e-3).abs() < 1e-7);
        assert!((output_rad_s_to_erpm(erpm_to_output_rad_s(12345.0)) - 12345.0).abs() < 1e-9);
    }
}
