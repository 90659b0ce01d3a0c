//! Bodies of the fuzz targets that need this crate's built-in registry:
//! two paths that run through hal's parsers into the plugins' code: a
//! profile through the built-in registry (its sections are checked by the
//! plugins the registry assembles here), and a recording read back,
//! evaluated and re-run.
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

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
    let Ok(recording) = exohal_hal::record::reader::Recording::parse(data) else {
        return;
    };
    let _ = exohal_analysis::eval::evaluate(&mut recording.cursor(), None, &mut |_| {});
    let registry = crate::builtin::registry();
    let _ = exohal_analysis::replay::check_recording(&recording, "fuzz.mcap", &registry);
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("profile", profile), ("recording", recording)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
