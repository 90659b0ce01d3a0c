//! Environment-based assistance: the ranked vote (paper Eq. 10), the
//! reference motion (Eq. 9) and its causal spline smoothing.

pub mod reference;
pub mod spline;
pub mod vote;

pub use reference::{AssistGains, MAX_GAIN_RAD, reference_angle};
pub use spline::CausalSpline;
pub use vote::{Decision, RankedVote, VoteConfig, VoteCounters, VoteRejection};
