//! Environment-based assistance: the decision stage (the ranked vote of
//! paper Eq. 10, or the terrain filter that is the default), the
//! reference motion (Eq. 9) and its causal spline smoothing.

pub mod decision;
mod filter_config;
pub mod reference;
pub mod spline;
pub mod vote;

pub use decision::{DecisionRule, FilterConfig, StepDecision, TerrainDecider, TerrainFilter};
pub use reference::{AssistGains, MAX_GAIN_RAD, reference_angle};
pub use spline::CausalSpline;
pub use vote::{Decision, RankedVote, VoteConfig, VoteCounters, VoteRejection};
