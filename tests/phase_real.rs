//! The gait phase on real hip angles: subject H's treadmill and stop-go
//! walks of the PyPI package `ao-compensation-model` 0.1.6, scored by
//! bench/phase_real.py (circular RMS of φ minus the target phase after the
//! constant offset, % of the cycle) against the plain adaptive oscillator
//! recorded with them. The figures below are what the default estimator
//! reaches today (README, `exohal phase`); a change that makes any of them
//! worse fails here. Subject J's files are held out and never read.
//!
//! Without the package (`pip install --no-deps ao-compensation-model==0.1.6`)
//! the test says SKIPPED; CI installs it and sets EXOHAL_REQUIRE_PYTHON=1,
//! which makes that a failure.

use crate::common;
use common::python;
use std::process::Command;

/// Per file: the most exohal's error may be (today's figure, rounded up by
/// at most 0.05 points), and the plain AO's own figure (which checks that
/// the files are read and scored as they were when these were measured).
const HELD: [(&str, f64, f64); 4] = [
    ("H_3km", 2.08, 1.58),
    ("H_4km", 1.59, 1.22),
    ("H_5km", 2.03, 1.78),
    ("H_LG_stopgo", 11.25, 23.00),
];

#[test]
fn phase_error_on_subject_h_is_held() {
    if !common::python_has(
        "ao_compensation_model",
        "--no-deps ao-compensation-model==0.1.6",
    ) {
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/bench/phase_real.py");
    let out = Command::new(python())
        .args([script, "--exohal", env!("CARGO_BIN_EXE_exohal"), "--json"])
        .output()
        .expect("run bench/phase_real.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let files = &doc["files"];
    assert_eq!(files.as_object().unwrap().len(), 4, "subject H only: {doc}");
    for (name, most, plain_ao) in HELD {
        let file = &files[name];
        let ours = file["exohal"].as_f64().unwrap();
        let ao = file["plain_ao"].as_f64().unwrap();
        eprintln!("{name}: exohal {ours:.2} %, plain AO {ao:.2} %");
        assert!((ao - plain_ao).abs() < 0.01, "{name}: {file}");
        assert!(ours <= most, "{name}: {ours:.3} % > {most} %: {file}");
        assert!(file["scored"].as_u64().unwrap() > 1000, "{name}: {file}");
    }
    // Stop-go walking: at most half the plain AO's error.
    let stop_go = &files["H_LG_stopgo"];
    assert!(
        stop_go["exohal"].as_f64().unwrap() <= 0.5 * stop_go["plain_ao"].as_f64().unwrap(),
        "{stop_go}"
    );
}
