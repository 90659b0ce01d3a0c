//! Scoring a run as the paper does (section "Data Analysis"): the per-step
//! decisions against the truth.
//!
//! A *step* of a leg runs from one of its step starts to the next; the
//! decision taken at a step start governs that step. Its truth is the
//! terrain its swing lands on: the terrain under the leg when the step ends.
//! A step starts at maximum hip extension, about halfway through a
//! heel-strike-to-heel-strike stride, so it spans the end of one stride (the
//! swing) and the start of the next (the stance where the swing landed) in
//! nearly equal parts: "the terrain under the leg for most of the step"
//! would be a coin toss at every change of terrain. The landing is not, and
//! it is what the swing's assistance is for: the swing that lifts the foot
//! onto the first stair is the first stair step. Per class, precision is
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
    /// The class the rule in force decided for it.
    pub decided: Terrain,
    /// What the paper's vote decided for it, where another rule was in
    /// force (`assist.decision`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper_decided: Option<Terrain>,
    /// The terrain its swing landed on (under the leg when it ended).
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
    paper_decided: Option<Terrain>,
    /// The truth under the leg at the latest tick that had one.
    landed_on: Option<Terrain>,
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
                    paper_decided: telemetry.paper_decided,
                    landed_on: None,
                });
            }
            if let (Some(step), Some(t)) = (self.open[i].as_mut(), truth[i]) {
                step.landed_on = Some(t);
            }
        }
    }

    fn close(&mut self, leg: Leg, step: OpenStep) {
        let Some(truth) = step.landed_on else {
            return; // no truth known for this step
        };
        self.steps.push(ScoredStep {
            leg,
            start_ns: step.start_ns,
            decided: step.decided,
            paper_decided: step.paper_decided,
            truth,
        });
    }

    /// The steps scored so far, in the order they ended.
    pub fn scored_steps(&self) -> &[ScoredStep] {
        &self.steps
    }

    /// The score so far.
    pub fn score(&self) -> RunScore {
        self.score_of(&self.steps)
    }

    /// What the score would have been under the paper's vote, on the same
    /// steps and frames: None where the paper's vote was the rule in force
    /// (the score is then [`StepScorer::score`]'s).
    pub fn paper_score(&self) -> Option<RunScore> {
        let steps: Vec<ScoredStep> = self
            .steps
            .iter()
            .map(|s| {
                let paper = s.paper_decided?;
                Some(ScoredStep {
                    decided: paper,
                    paper_decided: None,
                    ..*s
                })
            })
            .collect::<Option<_>>()?;
        (!steps.is_empty()).then(|| self.score_of(&steps))
    }

    fn score_of(&self, scored: &[ScoredStep]) -> RunScore {
        let mut confusion = [[0u64; 3]; 3];
        let mut steps = [0u64; 2];
        for s in scored {
            confusion[s.truth.index()][s.decided.index()] += 1;
            steps[s.leg.index()] += 1;
        }
        let precision = exohal_core::confusion::precision(&confusion);
        use Terrain::{DeclineStairs as DS, InclineStairs as IS, LevelGround as LG};
        let transitions = [(LG, IS), (IS, LG), (LG, DS), (DS, LG)]
            .into_iter()
            .filter_map(|(from, to)| {
                let (mut count, mut before, mut after) = (0u64, 0u64, 0u64);
                for leg in Leg::BOTH {
                    let of_leg: Vec<&ScoredStep> = scored.iter().filter(|s| s.leg == leg).collect();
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
            scored_steps: scored.to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Terrain::{InclineStairs as IS, LevelGround as LG};
    use exohal_core::control::safety::{FaultSet, SafetyState, SafetyTelemetry};
    use exohal_core::{LegTelemetry, MotorCommand};

    fn tick(t_ns: u64, step_start: bool, decided: Terrain) -> TickOutput {
        let leg = LegTelemetry {
            step_start,
            decided,
            gain_class: decided,
            ..LegTelemetry::default()
        };
        TickOutput {
            t_ns,
            commands: [MotorCommand::Velocity {
                velocity_rad_s: 0.0,
            }; 2],
            legs: [leg; 2],
            safety: SafetyTelemetry {
                state: SafetyState::Active,
                scale: 1.0,
                active: FaultSet::default(),
                new: FaultSet::default(),
                latched: FaultSet::default(),
                trip_ns: None,
                vision_ok: true,
                standing: false,
            },
            rejected_classifications: 0,
        }
    }

    /// Feeds `steps` of `ticks` each: (decided, truth under the leg at each
    /// tick), then one more step start that closes the last.
    fn score(steps: &[(Terrain, Vec<Terrain>)]) -> RunScore {
        let mut scorer = StepScorer::new();
        let mut t = 0;
        for (decided, truths) in steps {
            for (k, &truth) in truths.iter().enumerate() {
                scorer.observe(&tick(t, k == 0, *decided), [Some(truth); 2]);
                t += 10_000_000;
            }
        }
        scorer.observe(&tick(t, true, LG), [Some(LG); 2]);
        scorer.score()
    }

    #[test]
    fn a_step_is_the_terrain_its_swing_lands_on() {
        // The second step spends 60 % of its ticks on level ground (the
        // swing, the end of the old stride) and lands on the first stair.
        let onto_stairs = [vec![LG; 6], vec![IS; 4]].concat();
        let s = score(&[
            (LG, vec![LG; 10]),
            (IS, onto_stairs),
            (IS, vec![IS; 10]),
            (LG, vec![IS; 10]),
        ]);
        let truths: Vec<Terrain> = s
            .scored_steps
            .iter()
            .filter(|s| s.leg == Leg::Left)
            .map(|s| s.truth)
            .collect();
        assert_eq!(truths, [LG, IS, IS, IS]);
        assert_eq!(s.steps, [4, 4]);
        // IS decided twice, right both times; LG decided twice, once on stairs.
        assert_eq!(s.precision, [Some(1.0), Some(0.5), None]);
        assert_eq!(s.confusion[IS.index()][LG.index()], 2);
        let change = s.transitions.iter().find(|t| t.from == LG && t.to == IS);
        let change = change.expect("an LG->IS change");
        assert_eq!((change.count, change.before, change.after), (2, 1.0, 1.0));
    }

    #[test]
    fn a_step_without_truth_is_not_scored() {
        let mut scorer = StepScorer::new();
        scorer.observe(&tick(0, true, LG), [None; 2]);
        scorer.observe(&tick(10, false, LG), [None; 2]);
        scorer.observe(&tick(20, true, LG), [Some(LG); 2]);
        assert_eq!(scorer.score().steps, [0, 0]);
    }
}
