//! `exohal eval` over a study: several recordings (and folders of them) at
//! once, pooled, with the tidy tables labs read, checked with the readers
//! they use (pyarrow and DuckDB's Python package), and recordings read in
//! one forward pass (a killed run's file has no summary).

use crate::common;
use common::{exohal, python, read_json, succeeded};
use std::path::{Path, PathBuf};

/// A fresh folder `name` in this binary's temporary folder.
fn folder(name: &str) -> PathBuf {
    let dir = common::temp("study", name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Records `seconds` of profile `profile` with `sets` to `path`.
fn record(path: &Path, profile: &str, seconds: &str, sets: &[&str]) {
    let mut args = vec![
        "run",
        "--profile",
        profile,
        "--duration",
        seconds,
        "--record",
        path.to_str().unwrap(),
    ];
    for s in sets {
        args.extend_from_slice(&["--set", s]);
    }
    succeeded(&exohal(&args));
}

/// Three recordings of one study, made once for the tests of this file:
/// two subjects' Vision On runs in a sub-folder each, one Vision Off run.
/// Returns the study's folder and the files.
fn study() -> &'static (PathBuf, Vec<PathBuf>) {
    static STUDY: std::sync::OnceLock<(PathBuf, Vec<PathBuf>)> = std::sync::OnceLock::new();
    STUDY.get_or_init(|| {
        let dir = folder("study");
        let runs = [
            ("s01/vision-on.mcap", "sim", "run.seed=1"),
            ("s02/vision-on.mcap", "sim", "run.seed=2"),
            ("s01/vision-off.mcap", "sim-vision-off", "run.seed=1"),
        ];
        let files = runs
            .iter()
            .map(|(name, profile, seed)| {
                let path = dir.join(name);
                std::fs::create_dir_all(path.parent().unwrap()).unwrap();
                record(&path, profile, "30", &[seed]);
                path
            })
            .collect();
        (dir, files)
    })
}

#[test]
fn several_recordings_are_evaluated_pooled_and_a_bad_one_is_named() {
    let (study_dir, files) = study();
    let dir = folder("pooled");
    let broken = dir.join("broken.mcap");
    std::fs::write(&broken, b"this is not a recording").unwrap();
    let missing = dir.join("missing.mcap");
    let json = dir.join("study.json");
    let out = exohal(&[
        "eval",
        study_dir.join("s01").to_str().unwrap(),
        files[1].to_str().unwrap(),
        broken.to_str().unwrap(),
        missing.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "two files cannot be read: {stdout}");
    assert!(
        stderr.contains("2 of 5 recordings could not be evaluated"),
        "{stderr}"
    );
    let line_of = |path: &Path| {
        stdout
            .lines()
            .find(|l| l.starts_with(&path.display().to_string()))
            .unwrap_or_else(|| panic!("no line for {}: {stdout}", path.display()))
            .to_string()
    };
    assert!(
        line_of(&broken).contains(&format!("FAILED: {}: not an MCAP file", broken.display())),
        "{stdout}"
    );
    assert!(
        line_of(&missing).contains(&format!("FAILED: {}: No such file", missing.display())),
        "{stdout}"
    );
    assert!(stdout.contains("pooled over 3 recordings"), "{stdout}");

    let doc = read_json(&json);
    let entries = doc["files"].as_array().unwrap();
    // The folder's files in name order, then the others as given.
    let names: Vec<&str> = entries
        .iter()
        .map(|e| e["file"].as_str().unwrap())
        .collect();
    let expected: Vec<String> = [
        study_dir.join("s01/vision-off.mcap"),
        study_dir.join("s01/vision-on.mcap"),
        files[1].clone(),
        broken.clone(),
        missing.clone(),
    ]
    .iter()
    .map(|p| p.display().to_string())
    .collect();
    assert_eq!(names, expected);
    assert_eq!(entries[0]["mode"], "vision-off");
    // Run from the repository, `--profile sim` is profiles/sim.toml.
    assert_eq!(entries[1]["profile"], "profiles/sim.toml");
    assert_eq!(entries[2]["seed"], 2);
    assert!(
        entries[3]["error"]
            .as_str()
            .unwrap()
            .contains("not an MCAP file")
    );
    assert!(entries[4]["error"].is_string());

    // Each file's figures are what `exohal eval FILE` gives alone, and the
    // pool counts every scored step of every file once.
    let mut confusion = [[0u64; 3]; 3];
    for entry in &entries[..3] {
        let alone = dir.join("alone.json");
        succeeded(&exohal(&[
            "eval",
            entry["file"].as_str().unwrap(),
            "--json",
            alone.to_str().unwrap(),
        ]));
        assert_eq!(entry["evaluation"], read_json(&alone), "{}", entry["file"]);
        for t in 0..3 {
            for d in 0..3 {
                confusion[t][d] += entry["evaluation"]["confusion"][t][d].as_u64().unwrap();
            }
        }
    }
    let pooled = &doc["pooled"];
    assert_eq!(pooled["files"], 3);
    assert_eq!(pooled["confusion"], serde_json::json!(confusion));
    for (k, class) in ["IS", "LG", "DS"].iter().enumerate() {
        let decided: u64 = (0..3).map(|t| confusion[t][k]).sum();
        let expected = (decided > 0).then(|| confusion[k][k] as f64 / decided as f64);
        assert_eq!(
            pooled["step_precision"][class].as_f64(),
            expected,
            "{class}"
        );
    }
}

#[test]
fn the_tables_read_in_pyarrow_and_duckdb_and_agree_with_eval() {
    if !common::python_has("pyarrow, duckdb", "pyarrow duckdb") {
        return;
    }
    let (study_dir, _) = study();
    let dir = folder("tables");
    let tables = dir.join("tables");
    let json = dir.join("study.json");
    let out = succeeded(&exohal(&[
        "eval",
        study_dir.to_str().unwrap(),
        "--table",
        tables.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(
        out.contains("steps.parquet") && out.contains("runs.parquet"),
        "{out}"
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/study_tables.py");
    let read = std::process::Command::new(python())
        .args([script, tables.to_str().unwrap()])
        .output()
        .unwrap();
    let report = succeeded(&read);
    let seen: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    let doc = read_json(&json);
    // DuckDB's SQL over steps.parquet gives eval's pooled precision, to the
    // last bit (the same counts, one division).
    for class in ["IS", "LG", "DS"] {
        assert_eq!(
            seen["sql_precision"][class].as_f64(),
            doc["pooled"]["step_precision"][class].as_f64(),
            "{class}: {seen}"
        );
    }
    // Rows: one per scored step of each file, one per file.
    let steps: u64 = doc["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let s = &f["evaluation"]["steps"];
            s["left"].as_u64().unwrap() + s["right"].as_u64().unwrap()
        })
        .sum();
    assert_eq!(seen["steps_rows"], steps);
    assert_eq!(seen["runs_rows"], 3);
    // runs.parquet holds each file's own precision.
    for f in doc["files"].as_array().unwrap() {
        let name = f["file"].as_str().unwrap();
        for class in ["IS", "LG", "DS"] {
            assert_eq!(
                seen["runs"][name][format!("precision_{class}")].as_f64(),
                f["evaluation"]["step_precision"][class].as_f64(),
                "{name} {class}"
            );
        }
        assert_eq!(seen["runs"][name]["mode"], f["mode"]);
    }
}

#[test]
fn a_killed_runs_recording_is_replayed_and_evaluated_in_one_pass() {
    // A writer killed mid-run leaves no summary and half a chunk: the
    // file is read forward to its last complete chunk.
    let dir = folder("killed");
    let whole = dir.join("whole.mcap");
    record(&whole, "sim", "20", &[]);
    assert!(exohal_hal::record::reader::summary_of(&whole).is_some_and(|s| s.messages > 10_000));
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert_eq!(exohal_hal::record::reader::summary_of(&cut), None);

    let json = dir.join("cut.json");
    let text = succeeded(&exohal(&[
        "eval",
        cut.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(text.contains("note: the file ends early"), "{text}");
    let e = read_json(&json);
    let duration = e["duration_s"].as_f64().unwrap();
    assert!(duration > 5.0 && duration < 15.0, "{duration}");
    assert!(e["truncated"].is_string());

    let check = succeeded(&exohal(&["replay", cut.to_str().unwrap(), "--check"]));
    assert!(check.contains("reproduced bit for bit"), "{check}");

    // Played back as the world of a run: it plays to where the file stops,
    // and says why it stopped.
    let summary = dir.join("replay.json");
    let played = succeeded(&exohal(&[
        "run",
        "--profile",
        "replay",
        "--set",
        &format!(
            "replay.file={}",
            toml::Value::String(cut.display().to_string())
        ),
        "--json",
        summary.to_str().unwrap(),
    ]));
    assert!(
        played.contains("the recording played back ends early"),
        "{played}"
    );
    let s = read_json(&summary);
    let ran = s["duration_s"].as_f64().unwrap();
    assert!((ran - duration).abs() < 0.05, "{ran} against {duration}");
    assert!(
        s["replay_stopped"].as_str().unwrap().contains("cut.mcap"),
        "{s}"
    );
}
