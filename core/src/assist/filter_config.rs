//! Settings of the `filter` decision rule (`[vote.filter]`), which the
//! vote's configuration carries; the rule itself is `decision.rs`.

use crate::config::{ConfigError, check_range};
use serde::{Deserialize, Serialize};

/// Settings of the `filter` rule (`[vote.filter]`), see the module doc.
/// The defaults are the values chosen on the development data
/// (docs/design.md §9); fitted with each subject left out in turn, the
/// values stay within a factor of 2.5 of them and the held-out figures
/// within a point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// λ: the rate the filter expects the terrain to change at, 1/s (0.31:
    /// a 2 % chance between two frames 1/15.5 s apart).
    pub switch_per_s: f64,
    /// `f`: the least probability a frame gives a class, so that one frame
    /// moves the belief by at most `1 / f`.
    pub likelihood_floor: f64,
    /// `T_e`: how far apart two frames must be to count as independent
    /// evidence, ms (the data's frame period).
    pub evidence_period_ms: f64,
    /// How long before the newest frame the belief a step is decided on
    /// stood, ms: for a camera that looks further ahead than the step being
    /// decided lands (0: the newest frame shows where it lands). At most
    /// [`MAX_LEAD_MS`]; the belief of the oldest frame kept where the
    /// frames do not reach back so far.
    pub lead_ms: f64,
}

/// The longest [`FilterConfig::lead_ms`], ms.
pub const MAX_LEAD_MS: f64 = 2000.0;

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            switch_per_s: 0.313,
            likelihood_floor: 0.02,
            evidence_period_ms: 64.5,
            lead_ms: 0.0,
        }
    }
}

impl FilterConfig {
    /// Checks every field; keys are reported under `prefix`
    /// (`vote.filter`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            &format!("{prefix}.switch_per_s"),
            self.switch_per_s,
            1e-6,
            1000.0,
        )?;
        check_range(
            &format!("{prefix}.likelihood_floor"),
            self.likelihood_floor,
            1e-9,
            0.5,
        )?;
        check_range(
            &format!("{prefix}.evidence_period_ms"),
            self.evidence_period_ms,
            0.1,
            10_000.0,
        )?;
        check_range(&format!("{prefix}.lead_ms"), self.lead_ms, 0.0, MAX_LEAD_MS)
    }
}
