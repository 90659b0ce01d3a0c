//! The ranked vote: which gain the next step gets. Paper Eq. (10):
//!
//! ```text
//! C_k = Σ conf   over the classifications of class k received during the step
//! ```
//!
//! At each step start the class with the largest `C_k` wins and every `C_k`
//! resets to zero.
//!
//! * **Tie-break.** A tie keeps the previous decision when it is among the
//!   tied classes; otherwise the first tied class in the order LG, IS, DS wins
//!   (level ground is the gain Vision Off uses everywhere, the neutral choice).
//! * **Empty step.** A step with no accepted classification keeps the previous
//!   class (all sums zero is a tie of everything, which the rule above resolves
//!   the same way).
//! * **Rejection.** A classification whose confidence is not in `[0, 1]` (NaN
//!   included), or older than [`VoteConfig::staleness_ms`] when it arrives, is
//!   rejected, counted, and changes nothing.

use crate::config::{ConfigError, check_range};
use crate::types::{Classification, Terrain, TimeNs};
use serde::{Deserialize, Serialize};

/// Settings of the vote.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VoteConfig {
    /// Oldest acceptable classification, ms between its frame time and its
    /// arrival.
    pub staleness_ms: f64,
    /// The class decided before the first step.
    pub initial: Terrain,
    /// The `filter` decision rule's settings (`assist.decision`,
    /// [`super::decision`]).
    pub filter: super::filter_config::FilterConfig,
}

impl Default for VoteConfig {
    fn default() -> Self {
        Self {
            staleness_ms: 500.0,
            initial: Terrain::LevelGround,
            filter: super::filter_config::FilterConfig::default(),
        }
    }
}

impl VoteConfig {
    /// Checks every field; keys are reported under `prefix` (e.g. `vote`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            &format!("{prefix}.staleness_ms"),
            self.staleness_ms,
            0.0,
            60_000.0,
        )?;
        self.filter.validate(&format!("{prefix}.filter"))
    }
}

/// Why a classification was not counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum VoteRejection {
    /// Its confidence is NaN or outside `[0, 1]`.
    #[error("confidence outside [0, 1]")]
    Confidence,
    /// It arrived later than the staleness limit after its frame.
    #[error("classification is stale")]
    Stale,
}

/// Counts kept by the vote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct VoteCounters {
    /// Classifications counted.
    pub accepted: u64,
    /// Rejected for their confidence.
    pub rejected_confidence: u64,
    /// Rejected as stale.
    pub rejected_stale: u64,
    /// Decisions taken (step starts).
    pub decisions: u64,
}

/// The outcome of one step's vote.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The class decided for the next step.
    pub terrain: Terrain,
    /// The class it replaces.
    pub previous: Terrain,
    /// The sums the decision was taken on, in [`Terrain::ALL`] order.
    pub sums: [f64; Terrain::COUNT],
}

/// Tie-break preference: level ground first, see the module doc.
pub(crate) const PREFERENCE: [Terrain; 3] = [
    Terrain::LevelGround,
    Terrain::InclineStairs,
    Terrain::DeclineStairs,
];

/// Per-class confidence sums over one step, and the class they decided.
#[derive(Clone, Debug)]
pub struct RankedVote {
    config: VoteConfig,
    sums: [f64; Terrain::COUNT],
    decided: Terrain,
    counters: VoteCounters,
}

impl RankedVote {
    /// A vote with zero sums and the configured initial class.
    pub fn new(config: VoteConfig) -> Result<Self, ConfigError> {
        config.validate("vote")?;
        Ok(Self {
            config,
            sums: [0.0; Terrain::COUNT],
            decided: config.initial,
            counters: VoteCounters::default(),
        })
    }

    /// Counts one classification that arrived at `now_ns`.
    pub fn push(
        &mut self,
        classification: &Classification,
        now_ns: TimeNs,
    ) -> Result<(), VoteRejection> {
        let confidence = classification.confidence;
        if !(0.0..=1.0).contains(&confidence) {
            self.counters.rejected_confidence += 1;
            return Err(VoteRejection::Confidence);
        }
        let age_ns = now_ns.saturating_sub(classification.t_ns) as f64;
        if age_ns > self.config.staleness_ms * 1e6 {
            self.counters.rejected_stale += 1;
            return Err(VoteRejection::Stale);
        }
        self.sums[classification.terrain.index()] += f64::from(confidence);
        self.counters.accepted += 1;
        Ok(())
    }

    /// Decides at a step start: the largest sum wins (ties as in the module
    /// doc), then the sums reset.
    pub fn decide(&mut self) -> Decision {
        let sums = self.sums;
        let previous = self.decided;
        let terrain = argmax_keeping(sums, previous);
        self.decided = terrain;
        self.sums = [0.0; Terrain::COUNT];
        self.counters.decisions += 1;
        Decision {
            terrain,
            previous,
            sums,
        }
    }

    /// The class in force.
    pub fn decided(&self) -> Terrain {
        self.decided
    }

    /// The running sums of the current step, in [`Terrain::ALL`] order.
    pub fn sums(&self) -> [f64; Terrain::COUNT] {
        self.sums
    }

    /// The counters.
    pub fn counters(&self) -> VoteCounters {
        self.counters
    }
}

/// The largest of `scores`, ties as Eq. (10)'s vote breaks them.
pub(crate) fn argmax_keeping(scores: [f64; Terrain::COUNT], previous: Terrain) -> Terrain {
    let best = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let tied = |t: Terrain| scores[t.index()] == best;
    if tied(previous) {
        previous
    } else {
        PREFERENCE
            .into_iter()
            .find(|&t| tied(t))
            .unwrap_or(previous)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(t_ns: u64, terrain: Terrain, confidence: f32) -> Classification {
        Classification {
            t_ns,
            terrain,
            confidence,
            probabilities: [0.0; 3],
        }
    }

    #[test]
    fn largest_sum_wins_and_resets() {
        let mut v = RankedVote::new(VoteConfig::default()).unwrap();
        v.push(&c(0, Terrain::InclineStairs, 0.9), 0).unwrap();
        v.push(&c(0, Terrain::LevelGround, 0.6), 0).unwrap();
        v.push(&c(0, Terrain::LevelGround, 0.6), 0).unwrap();
        let d = v.decide();
        assert_eq!(d.terrain, Terrain::LevelGround);
        assert_eq!(v.sums(), [0.0; 3]);
        v.push(&c(0, Terrain::DeclineStairs, 0.2), 0).unwrap();
        assert_eq!(v.decide().terrain, Terrain::DeclineStairs);
    }

    #[test]
    fn empty_step_and_ties_keep_previous() {
        let mut v = RankedVote::new(VoteConfig {
            initial: Terrain::DeclineStairs,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(v.decide().terrain, Terrain::DeclineStairs);
        v.push(&c(0, Terrain::DeclineStairs, 0.5), 0).unwrap();
        v.push(&c(0, Terrain::InclineStairs, 0.5), 0).unwrap();
        assert_eq!(v.decide().terrain, Terrain::DeclineStairs);
        v.push(&c(0, Terrain::LevelGround, 0.5), 0).unwrap();
        v.push(&c(0, Terrain::InclineStairs, 0.5), 0).unwrap();
        assert_eq!(
            v.decide().terrain,
            Terrain::LevelGround,
            "LG is preferred among tied"
        );
    }

    #[test]
    fn invalid_and_stale_are_rejected_and_counted() {
        let mut v = RankedVote::new(VoteConfig::default()).unwrap();
        assert_eq!(
            v.push(&c(0, Terrain::InclineStairs, f32::NAN), 0),
            Err(VoteRejection::Confidence)
        );
        assert_eq!(
            v.push(&c(0, Terrain::InclineStairs, 1.5), 0),
            Err(VoteRejection::Confidence)
        );
        assert_eq!(
            v.push(&c(0, Terrain::InclineStairs, -0.1), 0),
            Err(VoteRejection::Confidence)
        );
        assert_eq!(
            v.push(&c(0, Terrain::InclineStairs, 0.9), 600_000_000),
            Err(VoteRejection::Stale)
        );
        assert_eq!(v.sums(), [0.0; 3]);
        let k = v.counters();
        assert_eq!(
            (k.rejected_confidence, k.rejected_stale, k.accepted),
            (3, 1, 0)
        );
    }
}
