//! Angle wrapping. Every phase in exohal lives in `[0, 2π)`; every phase
//! *difference* lives in `(-π, π]`.

use std::f64::consts::{PI, TAU};

/// Wraps `x` into `[0, 2π)`: the paper's `mod(·, 2π)` (Eqs. 6 and 8).
///
/// `rem_euclid` can round a tiny negative input up to exactly `2π`; that case
/// maps to 0 so the half-open interval holds. A non-finite input gives NaN.
#[inline]
pub fn wrap_two_pi(x: f64) -> f64 {
    let r = x.rem_euclid(TAU);
    if r >= TAU { 0.0 } else { r }
}

/// Wraps `x` into `(-π, π]`, the shortest signed angle with the same direction.
#[inline]
pub fn wrap_pi(x: f64) -> f64 {
    let r = wrap_two_pi(x);
    if r > PI { r - TAU } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_pi_is_half_open() {
        assert_eq!(wrap_two_pi(TAU), 0.0);
        assert_eq!(wrap_two_pi(-1e-18), 0.0);
        assert!((wrap_two_pi(-0.5) - (TAU - 0.5)).abs() < 1e-12);
        assert!((wrap_two_pi(7.0 * TAU + 1.0) - 1.0).abs() < 1e-9);
        assert!(wrap_two_pi(f64::NAN).is_nan());
    }

    #[test]
    fn pi_is_half_open_on_the_left() {
        assert_eq!(wrap_pi(PI), PI);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_pi(-0.3) + 0.3).abs() < 1e-12);
    }
}
