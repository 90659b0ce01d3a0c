//! The per-step decisions scored as the paper scores them, in the one shape
//! `exohal run`, `exohal eval` and the counterfactual replay all report.

use crate::run::score::RunScore;
use exohal_core::Terrain;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write;

/// Accuracy around one kind of terrain change.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Transition {
    /// Changes seen over both legs.
    pub count: u64,
    /// Share of correct decisions on the step before.
    pub before: f64,
    /// Share of correct decisions on the step after.
    pub after: f64,
}

/// Steps, per-class precision, confusion and transition accuracy. Flattened
/// into the JSON of the reports that carry it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepReport {
    /// Scored steps per leg.
    pub steps: BTreeMap<&'static str, u64>,
    /// Per-class precision of the per-step decisions, TP / (TP + FP); None
    /// for a class never decided.
    pub step_precision: BTreeMap<&'static str, Option<f64>>,
    /// `confusion[truth][decided]`, classes in IS, LG, DS order.
    pub confusion: [[u64; 3]; 3],
    /// Accuracy on the step before and after each kind of change
    /// (`"LG->IS"`, ...).
    pub transition_accuracy: BTreeMap<String, Transition>,
}

/// A share as a percentage, `-` when there is none.
pub fn percent(p: Option<f64>) -> String {
    p.map_or("-".to_string(), |p| format!("{:.1} %", 100.0 * p))
}

/// Values in [`Terrain::ALL`] order, keyed by abbreviation.
pub fn by_class<T>(values: [T; 3]) -> BTreeMap<&'static str, T> {
    Terrain::ALL
        .iter()
        .zip(values)
        .map(|(t, v)| (t.abbreviation(), v))
        .collect()
}

impl StepReport {
    /// The report of a score.
    pub fn from_score(score: &RunScore) -> Self {
        Self {
            steps: BTreeMap::from([("left", score.steps[0]), ("right", score.steps[1])]),
            step_precision: by_class(score.precision),
            confusion: score.confusion,
            transition_accuracy: score
                .transitions
                .iter()
                .map(|t| {
                    (
                        format!("{}->{}", t.from, t.to),
                        Transition {
                            count: t.count,
                            before: t.before,
                            after: t.after,
                        },
                    )
                })
                .collect(),
        }
    }

    /// Precision in [`Terrain::ALL`] order.
    pub fn precision(&self) -> [Option<f64>; 3] {
        Terrain::ALL.map(|t| self.step_precision[t.abbreviation()])
    }

    /// Writes, after the rule in force's figures, the paper's vote's on the
    /// same frames: precision and transitions, one line each.
    pub fn render_as_peer(&self, rule: &str, s: &mut String) {
        let p = self.precision();
        let _ = writeln!(
            s,
            "decided by {rule} (assist.decision); the paper's vote (Eq. 10) on the same frames: IS {}, LG {}, DS {}",
            percent(p[0]),
            percent(p[1]),
            percent(p[2])
        );
        let transitions: Vec<String> = self
            .transition_accuracy
            .iter()
            .map(|(kind, t)| {
                format!(
                    "{kind} {:.1} % / {:.1} %",
                    100.0 * t.before,
                    100.0 * t.after
                )
            })
            .collect();
        if !transitions.is_empty() {
            let _ = writeln!(
                s,
                "  its transitions (before / after): {}",
                transitions.join(", ")
            );
        }
    }

    /// Writes the precision line, the confusion matrix and the transitions.
    pub fn render_into(&self, s: &mut String) {
        let p = self.precision();
        let _ = writeln!(
            s,
            "per-step precision: IS {}, LG {}, DS {}   (paper: 85.6 %, 97.6 %, 91.1 %)",
            percent(p[0]),
            percent(p[1]),
            percent(p[2])
        );
        exohal_core::confusion::render(s, &self.confusion, "decided", "  ");
        let _ = writeln!(s, "transitions (accuracy on the step before / after):");
        for (kind, t) in &self.transition_accuracy {
            let _ = writeln!(
                s,
                "  {kind:<7} {:>5.1} % / {:>5.1} %   ({} changes)",
                100.0 * t.before,
                100.0 * t.after,
                t.count
            );
        }
    }
}
