//! Replays every committed fuzz corpus and crash file through the same
//! function its fuzz target calls, so CI exercises every target on stable
//! Rust without libFuzzer. A target without a non-empty corpus fails here.

use std::path::Path;

#[test]
fn every_corpus_file_runs_without_panicking() {
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    for (target, run) in exohal::fuzz_harness::TARGETS {
        let mut files = 0;
        for dir in ["corpus", "artifacts"] {
            let Ok(entries) = std::fs::read_dir(fuzz.join(dir).join(target)) else {
                continue;
            };
            for entry in entries {
                let path = entry.unwrap().path();
                if path.is_file() && path.file_name().is_some_and(|n| n != ".gitkeep") {
                    run(&std::fs::read(&path).unwrap());
                    files += 1;
                }
            }
        }
        assert!(
            files > 0,
            "fuzz target {target} has no corpus in fuzz/corpus/{target}"
        );
        println!("{target}: {files} inputs replayed");
    }
}

#[test]
fn every_target_has_a_fuzz_binary() {
    let manifest =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/Cargo.toml"))
            .unwrap();
    for (target, _) in exohal::fuzz_harness::TARGETS {
        assert!(
            manifest.contains(&format!("name = \"{target}\"")),
            "fuzz/Cargo.toml lacks target {target}"
        );
        assert!(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("fuzz/fuzz_targets/{target}.rs"))
                .exists()
        );
    }
}
