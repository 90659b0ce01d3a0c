//! Bodies of the fuzz targets in `fuzz/`, callable on stable Rust: the
//! targets are one-line wrappers, and `tests/fuzz_corpus.rs` replays every
//! committed corpus and crash file through these same functions.
//!
//! Each function must return normally for any input: an error is fine, a
//! panic is a bug.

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
    let registry = crate::run::registry();
    let _ = exohal_hal::Profile::parse("fuzz.toml", toml, &overrides, &registry);
}

/// Target `recording`: the MCAP reading path of `exohal replay` and
/// `exohal eval`. Truncated and corrupted files are errors, never panics;
/// whatever reads is then evaluated and re-run.
pub fn recording(data: &[u8]) {
    let Ok(recording) = exohal_hal::recording::Recording::parse(data) else {
        return;
    };
    let _ = crate::eval::evaluate(&recording, None, &mut |_| {});
    let registry = crate::run::registry();
    let _ = crate::replay::check_recording(&recording, "fuzz.mcap", &registry);
}

/// The body of one fuzz target.
pub type Target = fn(&[u8]);

/// Every target, by name, for the corpus replay.
pub const TARGETS: &[(&str, Target)] = &[
    ("phase_csv", phase_csv),
    ("profile", profile),
    ("recording", recording),
];
