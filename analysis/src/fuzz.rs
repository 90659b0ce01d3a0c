//! Bodies of the fuzz targets of this crate's parsers: the `exohal phase`
//! CSV reader and the `exohal vote` score and steps readers, with the
//! stages behind them.
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

use crate::phase::{PhaseOptions, run_phase};
use std::io::sink;

/// Target `phase_csv`: the `exohal phase` CSV reader and the estimator
/// behind it.
pub fn phase_csv(data: &[u8]) {
    let _ = run_phase(data, sink(), sink(), &PhaseOptions::default());
}

/// Target `score_csv`: the score CSV reader of `exohal vote` (either
/// layout), the steps reader, and the decision stage and scoring behind
/// them. The input is the score file, then optionally a line `---` and a
/// steps file.
pub fn score_csv(data: &[u8]) {
    use crate::vote::{VoteReport, VoteSettings, decide, periodic_steps, read_scores, read_steps};
    let split = data.windows(5).position(|w| w == b"\n---\n");
    let (scores, steps) = match split {
        Some(at) => (&data[..at + 1], Some(&data[at + 5..])),
        None => (data, None),
    };
    let Ok(scores) = read_scores(scores, "fuzz.csv", 15.5) else {
        return;
    };
    let steps = match steps {
        Some(text) => read_steps(text, "steps.csv", scores.origin_s),
        None => periodic_steps(&scores.frames, 1.1),
    };
    let Ok(steps) = steps else { return };
    let settings = VoteSettings::default();
    if let Ok(decisions) = decide(&scores.frames, &steps, &settings, scores.origin_s) {
        assert_eq!(decisions.len(), steps.len());
        let report = VoteReport::new(settings.rule(), decisions);
        let _ = report.render();
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("phase_csv", phase_csv), ("score_csv", score_csv)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
