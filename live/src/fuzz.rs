//! The body of the fuzz target `live_requests`: what a live client sends,
//! through the services' request parsers and the parameters' checks.
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

/// Target `live_requests`: whatever a client sends to a service, or as a
/// parameter's value, is parsed without a panic; a label taken is one
/// `/log` can hold, and settings taken are ones the controller takes.
/// Byte 0 picks the parameter, the rest is the JSON a client sent.
pub fn live_requests(data: &[u8]) {
    use crate::requests::{MAX_LABEL_CHARS, empty, mark};
    let _ = empty("/arm", "json", data);
    if let Ok(label) = mark("json", data) {
        assert!(!label.is_empty() && label.chars().count() <= MAX_LABEL_CHARS);
        assert!(!label.chars().any(char::is_control));
    }
    if let Some((name, rest)) = data.split_first() {
        let value: Option<foxglove::websocket::ParameterValue> = serde_json::from_slice(rest).ok();
        let names = crate::controls::GAIN_PARAMETERS;
        let name = match name % 5 {
            4 => crate::controls::MODE_PARAMETER,
            i => names.get(i as usize).copied().unwrap_or("x"),
        };
        let mut controls = crate::controls::Controls::new(
            exohal_core::AssistSettings {
                mode: exohal_core::Mode::VisionOn,
                gains: exohal_core::assist::AssistGains::default(),
            },
            [0.0, 2.0],
        );
        if let Ok(settings) = controls.set(name, value.as_ref()) {
            assert!(settings.gains.in_range(), "{settings:?}");
        }
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("live_requests", live_requests)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
