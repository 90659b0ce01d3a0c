//! Scoring a run as the paper does (section "Data Analysis"): the per-step
//! decisions against the truth.
//!
//! A *step* of a leg runs from one of its step starts to the next; the
//! decision taken at a step start governs that step. Its truth is the
//! terrain under the leg for most of the step. Per class, precision is
//! `TP / (TP + FP)` over the steps decided as that class; transition accuracy
//! is the share of correct decisions on the step before and the step after
//! each change of the true terrain. The time before a leg's first step start
//! and its last, unfinished step are not scored.

use exohal_core::{Leg, Terrain, TickOutput};
use serde::Serialize;

/// One scored step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ScoredStep {
    /// The leg.
    pub leg: Leg,
    /// Time of its step start, ns.
    pub start_ns: u64,
    /// The class the vote decided for it.
    pub decided: Terrain,
    /// The terrain under the leg for most of it.
    pub truth: Terrain,
}

/// Accuracy around one kind of terrain change.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TransitionScore {
    /// Terrain before the change.
    pub from: Terrain,
    /// Terrain after it.
    pub to: Terrain,
    /// Changes of this kind seen (over both legs).
    pub count: u64,
    /// Share of correct decisions on the step before.
    pub before: f64,
    /// Share of correct decisions on the step after.
    pub after: f64,
}

/// The score of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunScore {
    /// Scored steps per leg.
    pub steps: [u64; 2],
    /// Step starts per leg that came from the maximum-extension fallback
    /// (a hip cycle in which φ never passed its step start).
    pub fallback_steps: [u64; 2],
    /// `confusion[truth][decided]` over every scored step of both legs.
    pub confusion: [[u64; 3]; 3],
    /// Per-class precision of the decisions, None for a class never decided.
    pub precision: [Option<f64>; 3],
    /// The four changes of the paper (LG→IS, IS→LG, LG→DS, DS→LG), where seen.
    pub transitions: Vec<TransitionScore>,
    /// Seconds each leg spent under each class's gain while assisted.
    pub assisted_s: [[f64; 3]; 2],
    /// Seconds each leg's motor was released.
    pub released_s: [f64; 2],
    /// Every scored step, in order.
    pub scored_steps: Vec<ScoredStep>,
}

#[derive(Clone, Copy, Debug)]
struct OpenStep {
    start_ns: u64,
    decided: Terrain,
    truth_ticks: [u64; 3],
}

/// Accumulates the score tick by tick.
#[derive(Clone, Debug, Default)]
pub struct StepScorer {
    open: [Option<OpenStep>; 2],
    steps: Vec<ScoredStep>,
    assisted_ns: [[u64; 3]; 2],
    released_ns: [u64; 2],
    fallback_steps: [u64; 2],
    last_ns: Option<u64>,
}

impl StepScorer {
    /// An empty scorer, with room for an hour of steps so that scoring does
    /// not allocate inside a run's loop.
    pub fn new() -> Self {
        Self {
            steps: Vec::with_capacity(8192),
            ..Self::default()
        }
    }

    /// Takes one tick's output and the truth under each leg then.
    pub fn observe(&mut self, out: &TickOutput, truth: [Option<Terrain>; 2]) {
        let dt = self.last_ns.map_or(0, |last| out.t_ns.saturating_sub(last));
        self.last_ns = Some(out.t_ns);
        for leg in Leg::BOTH {
            let i = leg.index();
            let telemetry = &out.legs[i];
            if out.commands[i].is_release() {
                self.released_ns[i] += dt;
            } else {
                self.assisted_ns[i][telemetry.gain_class.index()] += dt;
            }
            if telemetry.step_start {
                self.fallback_steps[i] += u64::from(telemetry.fallback_step);
                if let Some(step) = self.open[i].take() {
                    self.close(leg, step);
                }
                self.open[i] = Some(OpenStep {
                    start_ns: out.t_ns,
                    decided: telemetry.decided,
                    truth_ticks: [0; 3],
                });
            }
            if let (Some(step), Some(t)) = (self.open[i].as_mut(), truth[i]) {
                step.truth_ticks[t.index()] += 1;
            }
        }
    }

    fn close(&mut self, leg: Leg, step: OpenStep) {
        let best = (0..3).max_by_key(|&k| step.truth_ticks[k]).unwrap_or(1);
        if step.truth_ticks[best] == 0 {
            return; // no truth known for this step
        }
        self.steps.push(ScoredStep {
            leg,
            start_ns: step.start_ns,
            decided: step.decided,
            truth: Terrain::ALL[best],
        });
    }

    /// The score so far.
    pub fn score(&self) -> RunScore {
        let mut confusion = [[0u64; 3]; 3];
        let mut steps = [0u64; 2];
        for s in &self.steps {
            confusion[s.truth.index()][s.decided.index()] += 1;
            steps[s.leg.index()] += 1;
        }
        let precision = std::array::from_fn(|d| {
            let predicted: u64 = (0..3).map(|t| confusion[t][d]).sum();
            (predicted > 0).then(|| confusion[d][d] as f64 / predicted as f64)
        });
        use Terrain::{DeclineStairs as DS, InclineStairs as IS, LevelGround as LG};
        let transitions = [(LG, IS), (IS, LG), (LG, DS), (DS, LG)]
            .into_iter()
            .filter_map(|(from, to)| {
                let (mut count, mut before, mut after) = (0u64, 0u64, 0u64);
                for leg in Leg::BOTH {
                    let of_leg: Vec<&ScoredStep> =
                        self.steps.iter().filter(|s| s.leg == leg).collect();
                    for pair in of_leg.windows(2) {
                        if pair[0].truth == from && pair[1].truth == to {
                            count += 1;
                            before += u64::from(pair[0].decided == pair[0].truth);
                            after += u64::from(pair[1].decided == pair[1].truth);
                        }
                    }
                }
                (count > 0).then(|| TransitionScore {
                    from,
                    to,
                    count,
                    before: before as f64 / count as f64,
                    after: after as f64 / count as f64,
                })
            })
            .collect();
        let seconds = |ns: u64| ns as f64 * 1e-9;
        RunScore {
            steps,
            fallback_steps: self.fallback_steps,
            confusion,
            precision,
            transitions,
            assisted_s: self.assisted_ns.map(|row| row.map(seconds)),
            released_s: self.released_ns.map(seconds),
            scored_steps: self.steps.clone(),
        }
    }
}
