//! What exohal's crates share in their tests; a dev-dependency only.
//!
//! Each crate with a parser of outside bytes keeps the bodies of its fuzz
//! targets beside it, in a `fuzz` module compiled for its own tests and
//! under its `fuzzing` feature (what `fuzz/` turns on), never into the
//! shipped library. Its unit tests hand them to [`replay_fuzz_corpus`],
//! which runs every committed corpus and crash file of `fuzz/` through them
//! on stable Rust, without libFuzzer.
//!
//! [`cyclic_truth`] is the truth of a course that cycles through terrains,
//! with the changes a simulated camera annotates, for the stub
//! classifier's and its fit's tests.

use exohal_core::{Terrain, TruthChange, TruthChanges};
use std::path::{Path, PathBuf};

/// The truth at `t_ns` of a course that walks `order` over and over, each
/// terrain for `period_ns`, with the last and the next change as the
/// simulated camera annotates them: change `s` (from 1) comes at
/// `s * period_ns`, from `order[s - 1]` to `order[s]` (cyclically), and has
/// index `s - 1`.
pub fn cyclic_truth(order: &[Terrain], period_ns: u64, t_ns: u64) -> (Terrain, TruthChanges) {
    let n = order.len();
    let segment = t_ns / period_ns;
    let change = |s: u64| TruthChange {
        index: (s - 1) as u32,
        t_ns: s * period_ns,
        from: order[(s as usize - 1) % n],
        to: order[s as usize % n],
    };
    let changes = TruthChanges {
        previous: (segment > 0).then(|| change(segment)),
        next: Some(change(segment + 1)),
    };
    (order[segment as usize % n], changes)
}

/// The body of one fuzz target: it must return for any input (an error is
/// fine, a panic is a bug).
pub type FuzzBody = fn(&[u8]);

/// The workspace's root: this crate's folder's parent.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("testkit/ is inside the workspace")
        .to_path_buf()
}

/// The committed inputs of `target`: `fuzz/corpus/TARGET/*` and
/// `fuzz/artifacts/TARGET/*` (crashes once found), by path.
pub fn fuzz_inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let fuzz = workspace_root().join("fuzz");
    let mut inputs = Vec::new();
    for dir in ["corpus", "artifacts"] {
        let Ok(entries) = std::fs::read_dir(fuzz.join(dir).join(target)) else {
            continue;
        };
        let mut paths: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_file() && p.file_name().is_some_and(|n| n != ".gitkeep"))
            .collect();
        paths.sort();
        for path in paths {
            let bytes =
                std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
            inputs.push((path, bytes));
        }
    }
    inputs
}

/// Replays every committed input of each target through its body, and
/// checks that each target has a binary in `fuzz/Cargo.toml` calling it
/// and a corpus to replay. Panics (the test fails) naming the target and
/// the input that panicked.
pub fn replay_fuzz_corpus(targets: &[(&str, FuzzBody)]) {
    let fuzz = workspace_root().join("fuzz");
    let manifest = std::fs::read_to_string(fuzz.join("Cargo.toml")).expect("fuzz/Cargo.toml");
    for &(target, body) in targets {
        assert!(
            manifest.contains(&format!("name = \"{target}\"")),
            "fuzz/Cargo.toml has no binary for the target {target}"
        );
        let wrapper = fuzz.join(format!("fuzz_targets/{target}.rs"));
        let source = std::fs::read_to_string(&wrapper)
            .unwrap_or_else(|e| panic!("{}: {e}", wrapper.display()));
        assert!(
            source.contains(&format!("::fuzz::{target}(")),
            "{} does not call the body fuzz::{target}",
            wrapper.display()
        );
        let inputs = fuzz_inputs(target);
        assert!(
            !inputs.is_empty(),
            "fuzz target {target} has no corpus in fuzz/corpus/{target}"
        );
        for (path, bytes) in &inputs {
            let outcome = std::panic::catch_unwind(|| body(bytes));
            assert!(
                outcome.is_ok(),
                "fuzz target {target} panicked on {}",
                path.display()
            );
        }
        println!("{target}: {} inputs replayed", inputs.len());
    }
}
