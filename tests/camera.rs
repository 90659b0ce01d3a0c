//! `exohal classify`, `exohal camera list|probe` and the image-folder
//! camera in a profile, through the CLI.

use crate::common;

use common::{exohal, exosuit_section, read_json, succeeded, temp};
use std::path::{Path, PathBuf};

const SAMPLES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/terrain-samples");

fn classify(args: &[&str]) -> (serde_json::Value, String) {
    let mut all = vec!["classify", "--json"];
    all.extend_from_slice(args);
    let out = exohal(&all);
    let doc = serde_json::from_str(succeeded(&out).trim()).unwrap();
    (doc, String::from_utf8_lossy(&out.stderr).into_owned())
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_dir(&path, &target);
        } else {
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

#[test]
fn the_stub_classifies_a_labelled_folder_with_a_confusion_matrix() {
    let (doc, _) = classify(&["--classifier", "stub", "--images", SAMPLES]);
    let images = doc["images"].as_array().unwrap();
    assert_eq!(images.len(), 12);
    for image in images {
        let p = &image["probabilities"];
        let sum: f64 = ["IS", "LG", "DS"]
            .iter()
            .map(|c| p[c].as_f64().unwrap())
            .sum();
        assert!((sum - 1.0).abs() < 1e-3, "{image}");
        assert!(["IS", "LG", "DS"].contains(&image["class"].as_str().unwrap()));
        let folder = Path::new(image["path"].as_str().unwrap())
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        assert_eq!(
            image["truth"],
            folder.as_str(),
            "the sub-folder is the label"
        );
    }
    let counts = &doc["confusion"]["counts"];
    let total: u64 = ["IS", "LG", "DS"]
        .iter()
        .flat_map(|t| ["IS", "LG", "DS"].map(|p| counts[*t][p].as_u64().unwrap()))
        .sum();
    assert_eq!(total, 12);
    for t in ["IS", "LG", "DS"] {
        let row: u64 = ["IS", "LG", "DS"]
            .iter()
            .map(|p| counts[t][*p].as_u64().unwrap())
            .sum();
        assert_eq!(row, 4, "{t}: four images each");
    }
    assert_eq!(doc["errors"], serde_json::json!([]));
    assert_eq!(doc["timing"]["images"], 12);
    let ms = doc["timing"]["ms_per_image"].as_f64().unwrap();
    let seconds = doc["timing"]["seconds"].as_f64().unwrap();
    assert!(
        ms > 0.0 && (ms * 12.0 - seconds * 1e3).abs() < 1e-6,
        "{}",
        doc["timing"]
    );
}

#[test]
fn a_constant_classifier_gives_the_precision_that_follows() {
    let (doc, _) = classify(&[
        "--classifier",
        "constant",
        "--set",
        "terrain=\"IS\"",
        "--images",
        SAMPLES,
    ]);
    assert!(
        doc["images"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i["class"] == "IS")
    );
    assert!((doc["precision"]["IS"].as_f64().unwrap() - 4.0 / 12.0).abs() < 1e-9);
    assert_eq!(
        doc["precision"]["LG"],
        serde_json::Value::Null,
        "never predicted"
    );
    let out = exohal(&[
        "classify",
        "--classifier",
        "constant",
        "--set",
        "terrain=\"XX\"",
        "--images",
        SAMPLES,
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("XX"));
    let out = exohal(&["classify", "--classifier", "sim", "--images", SAMPLES]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("plugin \"sim\" provides no classifier"));
    let out = exohal(&["classify", "--classifier", "nosuch", "--images", SAMPLES]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("nosuch: not built in, and none of"));
}

#[test]
fn a_file_that_does_not_decode_is_named_and_the_rest_go_on() {
    let dir: PathBuf = temp("camera", "samples");
    let _ = std::fs::remove_dir_all(&dir);
    copy_dir(Path::new(SAMPLES), &dir);
    let bad = dir.join("LG/broken.jpg");
    let good = std::fs::read(dir.join("LG/lg-0.jpg")).unwrap();
    std::fs::write(&bad, &good[..good.len() / 2]).unwrap();
    let (doc, stderr) = classify(&["--classifier", "stub", "--images", dir.to_str().unwrap()]);
    assert_eq!(doc["images"].as_array().unwrap().len(), 12);
    let errors = doc["errors"].as_array().unwrap();
    assert_eq!(errors.len(), 1);
    assert!(errors[0]["path"].as_str().unwrap().ends_with("broken.jpg"));
    assert!(
        errors[0]["error"].as_str().unwrap().contains("truncated"),
        "{errors:?}"
    );
    assert!(stderr.contains("broken.jpg"), "{stderr}");
}

#[test]
fn camera_list_says_plainly_what_it_found() {
    let out = exohal(&["camera", "list"]);
    let text = succeeded(&out);
    let json = succeeded(&exohal(&["camera", "list", "--json"]));
    let doc: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    if doc["devices"].as_array().unwrap().is_empty() {
        assert!(text.contains("no V4L2 capture devices"), "{text}");
    } else {
        assert!(text.contains("/dev/video"), "{text}");
    }
}

/// Needs a camera at /dev/video0 (or `EXOHAL_CAMERA`); says it was skipped
/// without one, unless `EXOHAL_REQUIRE_CAMERA=1` makes that a failure.
#[test]
fn camera_probe_measures_a_real_camera() {
    let device = std::env::var("EXOHAL_CAMERA").unwrap_or_else(|_| "/dev/video0".into());
    if !Path::new(&device).exists() {
        assert!(
            std::env::var("EXOHAL_REQUIRE_CAMERA").as_deref() != Ok("1"),
            "EXOHAL_REQUIRE_CAMERA=1 but there is no {device}"
        );
        eprintln!("SKIPPED camera_probe_measures_a_real_camera: no {device} on this machine");
        let out = exohal(&["camera", "probe", &device]);
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains(&device));
        return;
    }
    let out = exohal(&["camera", "probe", &device, "--json", "--seconds", "2"]);
    let report: serde_json::Value = serde_json::from_str(succeeded(&out).trim()).unwrap();
    let fps = report["fps_measured"].as_f64().unwrap();
    assert!(fps > 0.5 * report["fps_set"].as_f64().unwrap(), "{report}");
}

#[test]
fn the_images_profile_runs_the_controller_on_a_folder_camera() {
    let json = temp("camera", "images.json");
    let one = common::one_run_at_a_time();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_exohal"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "run",
            "--profile",
            "images",
            "--duration",
            "3",
            "--json",
            json.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    drop(one);
    succeeded(&out);
    let summary = read_json(&json);
    let frames = summary["counts"]["frames"].as_u64().unwrap();
    assert!(
        (70..=95).contains(&frames),
        "about 30 fps for 3 s: {frames}"
    );
    assert_eq!(summary["counts"]["classified"].as_u64().unwrap(), frames);
    let out = exohal(&[
        "run",
        "--profile",
        "images",
        "--set",
        "camera.dir=\"/nonexistent/photos\"",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("camera") && err.contains("/nonexistent/photos"),
        "{err}"
    );
}

#[test]
fn the_exosuit_profile_names_the_c920() {
    exosuit_section("camera", "c920", exohal_hal::DeviceKind::Camera);
}
