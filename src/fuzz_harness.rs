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

/// The body of one fuzz target.
pub type Target = fn(&[u8]);

/// Every target, by name, for the corpus replay.
pub const TARGETS: &[(&str, Target)] = &[("phase_csv", phase_csv)];
