//! Bodies of the fuzz targets whose parsers are this crate's: the
//! `exohal phase` CSV reader, the `exohal vote` score and steps readers,
//! the candump reader of `exohal ak60 decode`,
//! and two paths that run through hal's parsers into this crate's code: a
//! profile through the built-in registry (its sections are checked by the
//! plugins the registry assembles here), and a recording read back,
//! evaluated and re-run.
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

use crate::phase_csv::{PhaseOptions, run_phase};
use std::io::sink;

/// Target `phase_csv`: the `exohal phase` CSV reader and the estimator
/// behind it.
pub fn phase_csv(data: &[u8]) {
    let _ = run_phase(data, sink(), sink(), &PhaseOptions::default());
}

/// Target `profile`: the profile loader, TOML plus `--set` overrides. The
/// input is the profile text, then optionally a line `---` and one override
/// (`key=value`) per line.
pub fn profile(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (toml, overrides) = text.split_once("\n---\n").unwrap_or((text, ""));
    let overrides: Vec<String> = overrides.lines().map(str::to_string).collect();
    let mut registry = crate::builtin::registry();
    registry.forbid_libraries();
    let _ = registry.parse_profile("fuzz.toml", toml, &overrides);
}

/// Target `recording`: the MCAP reading path of `exohal replay` and
/// `exohal eval`. Truncated and corrupted files are errors, never panics;
/// whatever reads is then evaluated and re-run.
pub fn recording(data: &[u8]) {
    let Ok(recording) = exohal_hal::recording::Recording::parse(data) else {
        return;
    };
    let _ = exohal_analysis::eval::evaluate(&mut recording.cursor(), None, &mut |_| {});
    let registry = crate::builtin::registry();
    let _ = exohal_analysis::replay::check_recording(&recording, "fuzz.mcap", &registry);
}

/// Target `ak60`: the candump line reader and the AK60-6 frame decoders
/// (servo feedback and commands, MIT legacy and V3, in both modes and both
/// position sides) behind `exohal ak60 decode`. Every line of the input is
/// one candump line.
pub fn ak60(data: &[u8]) {
    use crate::ak60_cli::{DecodeOptions, Mode, decode};
    use exohal_ak60::servo::PositionSide;
    for (mode, position_side) in [
        (Mode::Servo, PositionSide::Output),
        (Mode::Mit, PositionSide::Rotor),
    ] {
        let options = DecodeOptions {
            mode,
            position_side,
            ..DecodeOptions::default()
        };
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let counts = decode(data, &mut out, &mut err, &options).unwrap_or_default();
        // One JSON line per frame decoded, one stderr line per one not.
        assert_eq!(
            out.iter().filter(|&&b| b == b'\n').count() as u64,
            counts.decoded
        );
        assert_eq!(
            err.iter().filter(|&&b| b == b'\n').count() as u64,
            counts.not_understood
        );
    }
}

/// Target `score_csv`: the score CSV reader of `exohal vote` (either
/// layout), the steps reader, and the decision stage and scoring behind
/// them. The input is the score file, then optionally a line `---` and a
/// steps file.
pub fn score_csv(data: &[u8]) {
    use exohal_analysis::vote::{
        VoteReport, VoteSettings, decide, periodic_steps, read_scores, read_steps,
    };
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
pub const TARGETS: &[(&str, Body)] = &[
    ("phase_csv", phase_csv),
    ("profile", profile),
    ("recording", recording),
    ("ak60", ak60),
    ("score_csv", score_csv),
];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
