//! Every fuzz target in `fuzz/` has a body beside the parser it tests: the
//! wrapper in `fuzz/fuzz_targets/NAME.rs` calls `CRATE::...::fuzz::NAME`,
//! and that crate's `fuzz` module defines it and lists it in its `TARGETS`,
//! which the crate's own tests replay the committed corpus through
//! (`exohal_testkit::replay_fuzz_corpus`). A target no crate replays
//! fails here.

use std::path::Path;

#[test]
fn every_fuzz_target_is_replayed_by_the_crate_of_its_parser() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let manifest = std::fs::read_to_string(root.join("fuzz/Cargo.toml")).unwrap();
    let targets: Vec<&str> = manifest
        .split("[[bin]]")
        .skip(1)
        .filter_map(|bin| bin.split("name = \"").nth(1)?.split('"').next())
        .collect();
    assert!(targets.len() >= 8, "{targets:?}");
    // Where each crate's fuzz module lives, by the name wrappers use.
    let modules = [
        ("exohal::fuzz", "src/fuzz.rs"),
        (
            "exohal_hal::plugin::dynamic::fuzz",
            "hal/src/plugin/dynamic/fuzz.rs",
        ),
        ("exohal_analysis::fuzz", "analysis/src/fuzz.rs"),
        ("exohal_ak60::fuzz", "plugins/ak60/src/fuzz.rs"),
        ("exohal_bno055::fuzz", "plugins/bno055/src/fuzz.rs"),
        ("exohal_c920::fuzz", "plugins/c920/src/fuzz.rs"),
        ("exohal_live::fuzz", "live/src/fuzz.rs"),
        ("exohal_core::fuzz", "core/src/fuzz.rs"),
        ("exohal_frames::fuzz", "frames/src/fuzz.rs"),
    ];
    for target in targets {
        let wrapper =
            std::fs::read_to_string(root.join(format!("fuzz/fuzz_targets/{target}.rs"))).unwrap();
        let (module, file) = modules
            .iter()
            .find(|(module, _)| wrapper.contains(&format!("{module}::{target}(")))
            .unwrap_or_else(|| panic!("fuzz target {target} calls no crate's fuzz module"));
        let body = std::fs::read_to_string(root.join(file)).unwrap();
        assert!(
            body.contains(&format!("pub fn {target}(data: &[u8])")),
            "{module} has no body {target}"
        );
        assert!(
            body.contains(&format!("(\"{target}\", {target})")),
            "{file} does not list {target} in its TARGETS, so its tests do not replay it"
        );
        assert!(
            body.contains("exohal_testkit::replay_fuzz_corpus(super::TARGETS)"),
            "{file} does not replay its TARGETS"
        );
    }
}
