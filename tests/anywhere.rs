//! exohal away from its repository, as `cargo install` leaves it: every
//! shipped profile that needs no hardware and no data of the user's runs
//! from any directory (the shipped model is inside the binary,
//! `builtin:sim-terrain`), and paths written in a profile file are taken
//! from the file's folder, with older profiles' working-directory paths
//! still working, with a warning.

use crate::common;
use common::{exohal_in, read_json, succeeded};
use std::path::{Path, PathBuf};

const REPO: &str = env!("CARGO_MANIFEST_DIR");

/// A fresh, empty folder `name` outside the repository.
fn elsewhere(name: &str) -> PathBuf {
    let dir = common::temp("anywhere", name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn every_shipped_simulated_profile_runs_outside_the_repository() {
    let cwd = elsewhere("profiles");
    for (profile, seconds) in [
        ("sim", "3"),
        ("sim-vision-off", "3"),
        ("sim-exo-off", "3"),
        ("sim-candle", "3"),
        ("emulated", "2"),
    ] {
        let json = cwd.join(format!("{profile}.json"));
        let out = exohal_in(
            &cwd,
            &[
                "run",
                "--profile",
                profile,
                "--duration",
                seconds,
                "--json",
                json.to_str().unwrap(),
            ],
        );
        succeeded(&out);
        assert!(
            !stderr(&out).contains("warning:"),
            "{profile}: {}",
            stderr(&out)
        );
        let doc = read_json(&json);
        assert_eq!(doc["profile"], format!("builtin:{profile}"), "{profile}");
        assert!(
            doc["counts"]["ticks"].as_u64().unwrap() > 100,
            "{profile}: {doc}"
        );
        if profile == "sim-candle" {
            // The real network read the frames, from the binary's own copy.
            let counts = &doc["counts"];
            assert!(counts["classified"].as_u64().unwrap() > 50, "{counts}");
            assert_eq!(counts["classifier_errors"], 0, "{counts}");
        }
    }
    // Nothing was written beside them but the summaries.
    let mut left: Vec<String> = std::fs::read_dir(&cwd)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert!(left.iter().all(|f| f.ends_with(".json")), "{left:?}");
}

#[test]
fn the_shipped_profile_names_the_builtin_model() {
    let cwd = elsewhere("show");
    let out = succeeded(&exohal_in(&cwd, &["profiles", "show", "sim-candle"]));
    let resolved: toml::Table = toml::from_str(&out).unwrap();
    assert_eq!(
        resolved["classifier"]["weights"].as_str(),
        Some("builtin:sim-terrain"),
        "{out}"
    );
}

#[test]
fn classify_runs_the_builtin_model_from_anywhere() {
    let cwd = elsewhere("classify");
    let samples = Path::new(REPO).join("data/terrain-samples");
    let out = exohal_in(
        &cwd,
        &[
            "classify",
            "--classifier",
            "candle",
            "--set",
            "weights=builtin:sim-terrain",
            "--images",
            samples.to_str().unwrap(),
            "--json",
        ],
    );
    let doc: serde_json::Value = serde_json::from_str(succeeded(&out).trim()).unwrap();
    let images = doc["images"].as_array().unwrap();
    assert_eq!(images.len(), 12);
    for image in images {
        assert_eq!(image["class"], image["truth"], "{image}");
    }
    // The file and the built-in copy are the same model.
    let from_file = exohal_in(
        Path::new(REPO),
        &[
            "classify",
            "--classifier",
            "candle",
            "--set",
            "weights=models/sim-terrain-resnet18.safetensors",
            "--images",
            samples.to_str().unwrap(),
            "--json",
        ],
    );
    let file_doc: serde_json::Value = serde_json::from_str(succeeded(&from_file).trim()).unwrap();
    assert_eq!(doc["images"], file_doc["images"]);

    let out = exohal_in(
        &cwd,
        &[
            "classify",
            "--classifier",
            "candle",
            "--set",
            "weights=builtin:no-such-model",
            "--images",
            samples.to_str().unwrap(),
        ],
    );
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains(
            "weights: expected a built-in model (builtin:sim-terrain) or a path, found \"builtin:no-such-model\", no such built-in model"
        ),
        "{}",
        stderr(&out)
    );
}

/// The shipped sim-candle profile with `weights` set to `weights`.
fn candle_profile(weights: &str) -> String {
    let text = std::fs::read_to_string(Path::new(REPO).join("profiles/sim-candle.toml")).unwrap();
    assert!(text.contains("weights = \"builtin:sim-terrain\""));
    text.replace(
        "weights = \"builtin:sim-terrain\"",
        &format!("weights = {weights:?}"),
    )
}

/// Copies the shipped model and its metadata to `dir/name.*`.
fn copy_model(dir: &Path, name: &str) {
    std::fs::create_dir_all(dir).unwrap();
    for ext in ["safetensors", "toml"] {
        std::fs::copy(
            Path::new(REPO).join(format!("models/sim-terrain-resnet18.{ext}")),
            dir.join(format!("{name}.{ext}")),
        )
        .unwrap();
    }
}

fn run_briefly(cwd: &Path, profile: &Path, sets: &[&str]) -> std::process::Output {
    let mut args = vec![
        "run",
        "--profile",
        profile.to_str().unwrap(),
        "--duration",
        "1",
    ];
    for set in sets {
        args.extend_from_slice(&["--set", set]);
    }
    exohal_in(cwd, &args)
}

#[test]
fn a_profile_file_takes_its_paths_from_its_own_folder() {
    let study = elsewhere("study");
    copy_model(&study.join("models"), "mine");
    let profile = study.join("profiles/subject.toml");
    std::fs::create_dir_all(profile.parent().unwrap()).unwrap();
    std::fs::write(&profile, candle_profile("../models/mine.safetensors")).unwrap();
    // From a folder where `../models` is something else entirely.
    let cwd = elsewhere("study-cwd");
    let out = run_briefly(&cwd, &profile, &[]);
    succeeded(&out);
    assert!(!stderr(&out).contains("warning:"), "{}", stderr(&out));

    // The resolved profile names the file the run opened.
    let shown = succeeded(&exohal_in(
        &cwd,
        &["profiles", "show", profile.to_str().unwrap()],
    ));
    let resolved: toml::Table = toml::from_str(&shown).unwrap();
    let weights = PathBuf::from(resolved["classifier"]["weights"].as_str().unwrap());
    assert_eq!(
        std::fs::canonicalize(weights).unwrap(),
        std::fs::canonicalize(study.join("models/mine.safetensors")).unwrap()
    );

    // `--set` paths are the working directory's.
    let out = run_briefly(
        &study.join("models"),
        &profile,
        &["classifier.weights=mine.safetensors"],
    );
    succeeded(&out);
    let out = run_briefly(&cwd, &profile, &["classifier.weights=mine.safetensors"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("mine.safetensors: no such file"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn an_older_profile_with_working_directory_paths_still_runs_and_warns() {
    // As profiles were written before: the path from the repository's root,
    // the profile elsewhere.
    let dir = elsewhere("older");
    let profile = dir.join("old.toml");
    std::fs::write(
        &profile,
        candle_profile("models/sim-terrain-resnet18.safetensors"),
    )
    .unwrap();
    let out = run_briefly(Path::new(REPO), &profile, &[]);
    succeeded(&out);
    let err = stderr(&out);
    assert!(
        err.contains("warning:")
            && err.contains("classifier.weights")
            && err.contains("is not in the profile's folder")
            && err.contains("from the working directory"),
        "{err}"
    );
    assert!(err.contains(&format!("{}:", profile.display())), "{err}");
}

#[test]
fn a_missing_file_says_where_it_was_looked_for() {
    let dir = elsewhere("missing");
    let profile = dir.join("p.toml");
    std::fs::write(&profile, candle_profile("nothing/here.safetensors")).unwrap();
    let out = run_briefly(Path::new(REPO), &profile, &[]);
    assert!(!out.status.success());
    let err = stderr(&out);
    let in_folder = dir.join("nothing/here.safetensors");
    assert!(
        err.contains(&format!("{}: no such file", in_folder.display()))
            && err.contains("relative to the profile's folder")
            && err.contains("to the working directory, as nothing/here.safetensors")
            && err.contains("classifier.weights"),
        "{err}"
    );
}
