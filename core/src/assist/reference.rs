//! The reference motor motion, paper Eq. (9):
//!
//! ```text
//! θr(t) = M_class · sin(φ(t) − π),   M_class ∈ {M_IS, M_LG, M_DS}
//! ```
//!
//! Vision Off uses `M_LG` whatever the class; Exo Off commands no assistance.
//! θr is zero at φ = 0, the step start, which is the only time the gain
//! changes: a gain change moves θr by `|ΔM|·|sin φ(t_s)|`, nearly nothing.

use crate::config::{ConfigError, check_range};
use crate::types::{Mode, Terrain};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The largest gain a configuration takes, rad.
pub const MAX_GAIN_RAD: f64 = 20.0;

/// The gains of Eq. (9): amplitudes of the motor reference, rad at the motor's
/// output shaft.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AssistGains {
    /// `M_IS`, rad.
    #[serde(rename = "IS")]
    pub incline_stairs: f64,
    /// `M_LG`, rad.
    #[serde(rename = "LG")]
    pub level_ground: f64,
    /// `M_DS`, rad.
    #[serde(rename = "DS")]
    pub decline_stairs: f64,
}

impl Default for AssistGains {
    /// Stair ascent flexes the hip far more than level walking, descent a
    /// little more (Riener et al. 2002), hence `M_IS > M_DS > M_LG`.
    fn default() -> Self {
        Self {
            incline_stairs: 1.4,
            level_ground: 1.0,
            decline_stairs: 1.2,
        }
    }
}

impl AssistGains {
    /// The gain of `terrain`.
    pub fn of(&self, terrain: Terrain) -> f64 {
        match terrain {
            Terrain::InclineStairs => self.incline_stairs,
            Terrain::LevelGround => self.level_ground,
            Terrain::DeclineStairs => self.decline_stairs,
        }
    }

    /// The gain in force for `mode` when the vote decided `terrain`.
    pub fn for_mode(&self, mode: Mode, terrain: Terrain) -> f64 {
        match mode {
            Mode::ExoOff => 0.0,
            Mode::VisionOff => self.level_ground,
            Mode::VisionOn => self.of(terrain),
        }
    }

    /// Checks every gain; keys are reported under `prefix` (e.g. `assist.gains`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            &format!("{prefix}.IS"),
            self.incline_stairs,
            0.0,
            MAX_GAIN_RAD,
        )?;
        check_range(
            &format!("{prefix}.LG"),
            self.level_ground,
            0.0,
            MAX_GAIN_RAD,
        )?;
        check_range(
            &format!("{prefix}.DS"),
            self.decline_stairs,
            0.0,
            MAX_GAIN_RAD,
        )
    }

    /// Whether every gain is in `[0, MAX_GAIN_RAD]` ([`Self::validate`]
    /// without the message, so that it allocates nothing).
    pub fn in_range(&self) -> bool {
        [self.incline_stairs, self.level_ground, self.decline_stairs]
            .iter()
            .all(|g| (0.0..=MAX_GAIN_RAD).contains(g))
    }
}

/// Eq. (9): `θr = gain · sin(φ − π)`, rad.
#[inline]
pub fn reference_angle(gain: f64, phase: f64) -> f64 {
    gain * (phase - PI).sin()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_at_step_start_and_peak_at_three_quarters() {
        assert!(reference_angle(1.4, 0.0).abs() < 1e-12);
        assert!((reference_angle(1.4, 1.5 * PI) - 1.4).abs() < 1e-12);
        assert!((reference_angle(1.4, 0.5 * PI) + 1.4).abs() < 1e-12);
    }

    #[test]
    fn modes_pick_gains() {
        let g = AssistGains::default();
        assert_eq!(g.for_mode(Mode::VisionOn, Terrain::InclineStairs), 1.4);
        assert_eq!(g.for_mode(Mode::VisionOff, Terrain::InclineStairs), 1.0);
        assert_eq!(g.for_mode(Mode::ExoOff, Terrain::DeclineStairs), 0.0);
    }
}
