//! Which terrain each step gets: the decision stage between the classifier
//! and the gains, one per leg, under one of two rules (`assist.decision`).
//!
//! * **`paper`**: the ranked vote of Eq. (10) exactly ([`RankedVote`]): the
//!   confidences summed per class over the previous step, the largest sum
//!   decided at the step start, the sums reset.
//! * **`filter`** (the default): a forward filter over the terrain, the
//!   online half of a hidden Markov model with sticky transitions
//!   ([`TerrainFilter`]). Its belief `b` over IS, LG, DS is updated at every
//!   classification and read at the step start, never reset:
//!
//!   ```text
//!   ε   = 1 − exp(−λ Δt)                       (λ: filter.switch_per_s)
//!   w   = min(Δt / T_e, 1)                     (T_e: filter.evidence_period_ms)
//!   b_k ← ((1 − ε) b_k + ε / 3) · max(p_k, f)^w (f: filter.likelihood_floor)
//!   b   ← b / Σ b
//!   ```
//!
//!   with `Δt` the time since the previous classification's frame and `p`
//!   the frame's probabilities. The step's decision is the class of largest
//!   belief (ties as Eq. 10's), the belief as it stood `filter.lead_ms`
//!   before the newest frame (0 by default: the newest frame shows where
//!   the step lands; a camera that looks further ahead needs a lead, as the
//!   simulated one does, docs/design.md §9). Measured on real per-frame outputs of a CNN
//!   terrain classifier (Zhang et al. 2019, docs/design.md §9): the paper's
//!   vote is right on 99.5 % of steady decisions and 50 % of those at a
//!   change of terrain, since it averages over frames that still show the
//!   terrain being left; the filter is right on 99.1 % and 85 %, the HMM
//!   fusion of Zhang et al. 99.2 % and 84 %. The floor bounds what one frame
//!   can say (a confident wrong frame moves the belief by at most
//!   `1 / f`), the switching rate what the past can: after a change, a few
//!   confident frames of the new class win. `w` makes the evidence a second
//!   carries independent of the frame rate (the frames of one scene are not
//!   independent evidence: at 30 fps each counts about half of one at the
//!   data's 15.5 fps).
//!
//! Both rules see every classification: the paper's vote is kept beside
//! the filter so that a run reports what Eq. 10 would have decided on the
//! same frames ([`StepDecision::paper`]). Rejection is the same under both
//! (the vote's: a confidence outside `[0, 1]`, a stale classification); a
//! classification whose probabilities are not usable (one outside
//! `[0, 1]`, not finite, or all zero, as a plugin that reports only its
//! class and confidence gives) counts in the filter as its class with its
//! confidence and the rest shared evenly.

pub use super::filter_config::{FilterConfig, MAX_LEAD_MS};
use super::vote::{Decision, RankedVote, VoteConfig, VoteCounters, VoteRejection, argmax_keeping};
use crate::config::ConfigError;
use crate::types::{Classification, NS_PER_S, Terrain, TimeNs};
use serde::{Deserialize, Serialize};

/// The decision rule a step's terrain is chosen by (`assist.decision`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum DecisionRule {
    /// Eq. (10): confidences summed over the previous step.
    Paper,
    /// A forward filter over the terrain ([`TerrainFilter`]).
    #[default]
    Filter,
}

impl DecisionRule {
    /// Every rule, the default first.
    pub const ALL: [DecisionRule; 2] = [DecisionRule::Filter, DecisionRule::Paper];

    /// The name profiles use.
    pub fn name(self) -> &'static str {
        match self {
            DecisionRule::Paper => "paper",
            DecisionRule::Filter => "filter",
        }
    }

    /// The rule named `name`, as profiles spell it.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }
}

impl std::fmt::Display for DecisionRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Beliefs kept for [`FilterConfig::lead_ms`]: 2 s at 64 frames/s.
const HISTORY: usize = 128;

/// The forward filter of the module doc: a belief over the classes,
/// updated per classification, read at step starts.
#[derive(Clone, Copy, Debug)]
pub struct TerrainFilter {
    config: FilterConfig,
    belief: [f64; Terrain::COUNT],
    decided: Terrain,
    last_frame_ns: Option<TimeNs>,
    /// The belief after each of the latest frames, by frame time: a ring,
    /// `history_len` of it filled, the newest at `history_next - 1`.
    history: [(TimeNs, [f64; Terrain::COUNT]); HISTORY],
    history_len: usize,
    history_next: usize,
}

impl TerrainFilter {
    /// A filter with an even belief and `initial` decided.
    pub fn new(config: FilterConfig, initial: Terrain) -> Result<Self, ConfigError> {
        config.validate("vote.filter")?;
        Ok(Self {
            config,
            belief: [1.0 / Terrain::COUNT as f64; Terrain::COUNT],
            decided: initial,
            last_frame_ns: None,
            history: [(0, [0.0; Terrain::COUNT]); HISTORY],
            history_len: 0,
            history_next: 0,
        })
    }

    /// Takes one accepted classification. A frame older than the one
    /// before it (`Δt` = 0) counts as no evidence.
    pub fn push(&mut self, classification: &Classification) {
        let dt_s = self
            .last_frame_ns
            .map(|last| classification.t_ns.saturating_sub(last) as f64 / NS_PER_S);
        self.last_frame_ns = Some(
            self.last_frame_ns
                .map_or(classification.t_ns, |last| last.max(classification.t_ns)),
        );
        let (switch, weight) = match dt_s {
            None => (0.0, 1.0),
            Some(dt) => (
                -(-self.config.switch_per_s * dt).exp_m1(),
                (dt * 1e3 / self.config.evidence_period_ms).min(1.0),
            ),
        };
        let likelihood = likelihoods(classification);
        let floor = self.config.likelihood_floor;
        let mut total = 0.0;
        for (b, p) in self.belief.iter_mut().zip(likelihood) {
            let prior = (1.0 - switch) * *b + switch / Terrain::COUNT as f64;
            *b = prior * p.max(floor).powf(weight);
            total += *b;
        }
        // Every factor is positive and at most 1: the total is in
        // (0, 1], never zero or NaN for a valid configuration.
        if total.is_normal() {
            for b in &mut self.belief {
                *b /= total;
            }
        } else {
            self.belief = [1.0 / Terrain::COUNT as f64; Terrain::COUNT];
        }
        if self.config.lead_ms > 0.0 {
            let at = self.last_frame_ns.unwrap_or(classification.t_ns);
            self.history[self.history_next] = (at, self.belief);
            self.history_next = (self.history_next + 1) % HISTORY;
            self.history_len = (self.history_len + 1).min(HISTORY);
        }
    }

    /// The belief a step is decided on: the newest, or with a lead the one
    /// that stood `lead_ms` before the newest frame.
    fn deciding_belief(&self) -> [f64; Terrain::COUNT] {
        let Some(newest) = self.last_frame_ns.filter(|_| self.history_len > 0) else {
            return self.belief;
        };
        let at = newest.saturating_sub((self.config.lead_ms * 1e6) as u64);
        // Newest to oldest: the first frame at or before `at`.
        let mut chosen = self.belief;
        for back in 1..=self.history_len {
            let (t, belief) = self.history[(self.history_next + HISTORY - back) % HISTORY];
            chosen = belief;
            if t <= at {
                break;
            }
        }
        chosen
    }

    /// Decides at a step start: the class of largest belief (a tie keeps
    /// the previous decision where it is among the tied, else LG, IS, DS in
    /// that order). The belief carries on.
    pub fn decide(&mut self) -> Terrain {
        self.decided = argmax_keeping(self.deciding_belief(), self.decided);
        self.decided
    }

    /// The belief, in [`Terrain::ALL`] order; sums to 1.
    pub fn belief(&self) -> [f64; Terrain::COUNT] {
        self.belief
    }

    /// The class decided last.
    pub fn decided(&self) -> Terrain {
        self.decided
    }
}

/// What a classification says of each class: its probabilities where they
/// are usable, else its class at its confidence and the rest shared evenly
/// (the module doc).
fn likelihoods(c: &Classification) -> [f64; Terrain::COUNT] {
    let p = c.probabilities.map(f64::from);
    let usable = p.iter().all(|x| (0.0..=1.0).contains(x)) && p.iter().sum::<f64>() > 0.0;
    if usable {
        return p;
    }
    let confidence = f64::from(c.confidence);
    let rest = (1.0 - confidence) / (Terrain::COUNT - 1) as f64;
    let mut derived = [rest; Terrain::COUNT];
    derived[c.terrain.index()] = confidence;
    derived
}

/// One step start's decision: the rule in force's, and Eq. (10)'s on the
/// same classifications.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepDecision {
    /// The class decided for the next step, by the rule in force.
    pub terrain: Terrain,
    /// The class it replaces.
    pub previous: Terrain,
    /// What the paper's vote decided (the same as `terrain` under
    /// `paper`), with the sums it decided on.
    pub paper: Decision,
}

/// One leg's decision stage: the rule in force, with the paper's vote kept
/// beside it. Allocates nothing.
#[derive(Clone, Debug)]
pub struct TerrainDecider {
    rule: DecisionRule,
    vote: RankedVote,
    filter: TerrainFilter,
}

impl TerrainDecider {
    /// A decider under `rule`; `config` is validated.
    pub fn new(rule: DecisionRule, config: VoteConfig) -> Result<Self, ConfigError> {
        Ok(Self {
            rule,
            vote: RankedVote::new(config)?,
            filter: TerrainFilter::new(config.filter, config.initial)?,
        })
    }

    /// The rule in force.
    pub fn rule(&self) -> DecisionRule {
        self.rule
    }

    /// Takes one classification that arrived at `now_ns`: rejected as the
    /// vote rejects (Eq. 10's module doc), else counted by both rules.
    pub fn push(
        &mut self,
        classification: &Classification,
        now_ns: TimeNs,
    ) -> Result<(), VoteRejection> {
        self.vote.push(classification, now_ns)?;
        self.filter.push(classification);
        Ok(())
    }

    /// Decides at a step start.
    pub fn decide(&mut self) -> StepDecision {
        let previous = self.decided();
        let paper = self.vote.decide();
        let filtered = self.filter.decide();
        let terrain = match self.rule {
            DecisionRule::Paper => paper.terrain,
            DecisionRule::Filter => filtered,
        };
        StepDecision {
            terrain,
            previous,
            paper,
        }
    }

    /// The class in force.
    pub fn decided(&self) -> Terrain {
        match self.rule {
            DecisionRule::Paper => self.vote.decided(),
            DecisionRule::Filter => self.filter.decided(),
        }
    }

    /// What the paper's vote decided last.
    pub fn paper_decided(&self) -> Terrain {
        self.vote.decided()
    }

    /// The running sums of Eq. (10) over the current step.
    pub fn sums(&self) -> [f64; Terrain::COUNT] {
        self.vote.sums()
    }

    /// The filter's belief.
    pub fn belief(&self) -> [f64; Terrain::COUNT] {
        self.filter.belief()
    }

    /// The vote's counters (acceptance is the same under both rules).
    pub fn counters(&self) -> VoteCounters {
        self.vote.counters()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t_ms: u64, p: [f32; 3]) -> Classification {
        let best = (0..3).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap();
        Classification {
            t_ns: t_ms * 1_000_000,
            terrain: Terrain::ALL[best],
            confidence: p[best],
            probabilities: p,
        }
    }

    const IS: [f32; 3] = [0.9, 0.08, 0.02];
    const LG: [f32; 3] = [0.05, 0.9, 0.05];

    fn decider(rule: DecisionRule) -> TerrainDecider {
        TerrainDecider::new(rule, VoteConfig::default()).unwrap()
    }

    #[test]
    fn the_filter_follows_a_change_the_vote_averages_away() {
        // A step of level ground, then the last 5 frames (0.33 s) show
        // stairs: the vote's sums still favour level ground, the filter
        // has switched.
        for (rule, expected) in [
            (DecisionRule::Paper, Terrain::LevelGround),
            (DecisionRule::Filter, Terrain::InclineStairs),
        ] {
            let mut d = decider(rule);
            for i in 0..10 {
                d.push(&frame(i * 66, LG), i * 66).unwrap();
            }
            for i in 10..15 {
                d.push(&frame(i * 66, IS), i * 66).unwrap();
            }
            let decision = d.decide();
            assert_eq!(decision.terrain, expected, "{rule}");
            assert_eq!(decision.paper.terrain, Terrain::LevelGround);
        }
    }

    #[test]
    fn with_a_lead_the_newest_frames_wait() {
        // Level ground, then 0.33 s of stairs: without a lead the filter has
        // switched (above); with a lead of 0.4 s it decides on the belief
        // from before the stairs, and once they are older than the lead it
        // switches.
        let config = VoteConfig {
            filter: FilterConfig {
                lead_ms: 400.0,
                ..FilterConfig::default()
            },
            ..VoteConfig::default()
        };
        let mut d = TerrainDecider::new(DecisionRule::Filter, config).unwrap();
        for i in 0..10 {
            d.push(&frame(i * 66, LG), i * 66).unwrap();
        }
        for i in 10..15 {
            d.push(&frame(i * 66, IS), i * 66).unwrap();
        }
        assert_eq!(d.decide().terrain, Terrain::LevelGround);
        for i in 15..22 {
            d.push(&frame(i * 66, IS), i * 66).unwrap();
        }
        assert_eq!(d.decide().terrain, Terrain::InclineStairs);
        // Beyond what the history holds, the oldest belief kept is used.
        let config = VoteConfig {
            filter: FilterConfig {
                lead_ms: MAX_LEAD_MS,
                ..FilterConfig::default()
            },
            ..VoteConfig::default()
        };
        let mut d = TerrainDecider::new(DecisionRule::Filter, config).unwrap();
        for i in 0..1000 {
            d.push(&frame(i * 5, IS), i * 5).unwrap();
        }
        assert_eq!(d.decide().terrain, Terrain::InclineStairs);
    }

    #[test]
    fn one_confident_wrong_frame_does_not_switch_the_filter() {
        let mut d = decider(DecisionRule::Filter);
        for i in 0..30 {
            let p = if i == 29 { [1.0, 0.0, 0.0] } else { LG };
            d.push(&frame(i * 66, p), i * 66).unwrap();
        }
        assert_eq!(d.decide().terrain, Terrain::LevelGround);
        assert!((d.belief().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn without_probabilities_the_class_and_confidence_count() {
        let mut d = decider(DecisionRule::Filter);
        for i in 0..10 {
            let c = Classification {
                t_ns: i * 66_000_000,
                terrain: Terrain::DeclineStairs,
                confidence: 0.8,
                probabilities: [0.0; 3],
            };
            d.push(&c, c.t_ns).unwrap();
        }
        assert_eq!(d.decide().terrain, Terrain::DeclineStairs);
    }

    #[test]
    fn rejection_is_the_votes() {
        let mut d = decider(DecisionRule::Filter);
        let mut bad = frame(0, IS);
        bad.confidence = f32::NAN;
        assert_eq!(d.push(&bad, 0), Err(VoteRejection::Confidence));
        assert_eq!(
            d.push(&frame(0, IS), 600_000_000),
            Err(VoteRejection::Stale)
        );
        assert_eq!(d.belief(), [1.0 / 3.0; 3]);
        assert_eq!(d.decide().terrain, Terrain::LevelGround);
    }

    #[test]
    fn bad_settings_name_their_key() {
        let config = VoteConfig {
            filter: FilterConfig {
                likelihood_floor: 0.0,
                ..FilterConfig::default()
            },
            ..VoteConfig::default()
        };
        let e = TerrainDecider::new(DecisionRule::Filter, config).unwrap_err();
        assert!(
            e.to_string().contains("vote.filter.likelihood_floor"),
            "{e}"
        );
    }

    #[test]
    fn names_round_trip() {
        for rule in DecisionRule::ALL {
            assert_eq!(DecisionRule::from_name(rule.name()), Some(rule));
        }
        assert_eq!(DecisionRule::default(), DecisionRule::Filter);
    }
}
