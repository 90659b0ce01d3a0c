//! `exohal train` as users run it: on pictures from `exohal dataset synth`,
//! with the saved model read back by the candle plugin through
//! `exohal classify`; resuming from a checkpoint trains exactly as an
//! unbroken run; bad input is refused with what was wrong. Tiny networks
//! and pictures keep it quick; the shipped model's quality is checked on
//! the whole simulated protocol (the sim-candle test).

use crate::common;
use common::{exohal, read_json, succeeded};
use std::path::{Path, PathBuf};

/// A fresh folder for this test binary.
fn folder(name: &str) -> PathBuf {
    let dir = common::temp("train", name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// `per_class` synthetic pictures of each class, `size` pixels.
fn synth(name: &str, per_class: u32, size: u32, seed: u32) -> PathBuf {
    let dir = folder(name);
    succeeded(&exohal(&[
        "dataset",
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--per-class",
        &per_class.to_string(),
        "--size",
        &size.to_string(),
        "--seed",
        &seed.to_string(),
    ]));
    dir
}

/// `exohal train` on a tiny network (width 2, 32x32, batch 8, seed 5,
/// unless `extra` says otherwise).
fn train(data: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "train",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    for (key, value) in [
        ("--width", "2"),
        ("--input-size", "32"),
        ("--batch", "8"),
        ("--seed", "5"),
    ] {
        if !extra.contains(&key) {
            args.extend([key, value]);
        }
    }
    args.extend_from_slice(extra);
    exohal(&args)
}

/// The accuracy of `model` on the labelled folder `images`, through the
/// candle plugin as `exohal classify` runs it.
fn classify_accuracy(model: &Path, images: &Path) -> f64 {
    let weights = format!("weights=\"{}\"", model.display());
    let out = exohal(&[
        "classify",
        "--classifier",
        "candle",
        "--set",
        &weights,
        "--images",
        images.to_str().unwrap(),
        "--json",
    ]);
    let doc: serde_json::Value = serde_json::from_str(&succeeded(&out)).unwrap();
    let images = doc["images"].as_array().unwrap();
    let right = images.iter().filter(|i| i["class"] == i["truth"]).count();
    let total = images.len();
    assert!(total > 0, "{doc}");
    assert_eq!(doc["errors"].as_array().unwrap().len(), 0, "{doc}");
    right as f64 / total as f64
}

#[test]
fn a_resumed_run_trains_exactly_as_an_unbroken_one() {
    let data = synth("resume-data", 12, 48, 3);
    let whole = folder("whole").join("model.safetensors");
    std::fs::create_dir_all(whole.parent().unwrap()).unwrap();
    let json = folder("whole.json");
    let out = succeeded(&train(
        &data,
        &whole,
        &["--epochs", "3", "--json", json.to_str().unwrap()],
    ));
    assert!(out.contains("epoch   3"), "{out}");
    assert!(out.contains("confusion"), "{out}");

    let broken = folder("broken").join("model.safetensors");
    std::fs::create_dir_all(broken.parent().unwrap()).unwrap();
    succeeded(&train(&data, &broken, &["--epochs", "1"]));
    let resumed = succeeded(&train(&data, &broken, &["--epochs", "3", "--resume"]));
    assert!(resumed.contains("resuming after epoch 1 of 3"), "{resumed}");
    assert!(!resumed.contains("epoch   1 "), "{resumed}");
    assert_eq!(
        std::fs::read(&whole).unwrap(),
        std::fs::read(&broken).unwrap(),
        "the resumed run's weights differ from the unbroken run's"
    );
    let history = |model: &Path| -> Vec<(f64, f64)> {
        let dir = PathBuf::from(format!("{}.checkpoint", model.display()));
        read_json(&dir.join("state.json"))["history"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| (e["train_loss"].as_f64().unwrap(), e["lr"].as_f64().unwrap()))
            .collect()
    };
    assert_eq!(history(&whole), history(&broken));
    assert_eq!(history(&whole).len(), 3);

    // The report and the metadata beside the weights.
    let report = read_json(&json);
    assert_eq!(report["epochs"].as_array().unwrap().len(), 3);
    let test_images = report["test_images"].as_u64().unwrap();
    assert!(test_images >= 3, "{report}");
    let counted: u64 = report["test_confusion"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|n| n.as_u64().unwrap()))
        .sum();
    assert_eq!(counted, test_images);
    let meta = std::fs::read_to_string(whole.with_extension("toml")).unwrap();
    assert!(meta.contains("input_size = 32"), "{meta}");
    assert!(meta.contains("width = 2"), "{meta}");
    assert!(
        meta.contains("classes = [\"IS\", \"LG\", \"DS\"]"),
        "{meta}"
    );
}

#[test]
fn training_learns_what_it_is_shown() {
    // 10 pictures per class, every one trained on: the saved model must
    // have learned them (an untrained network scores about a third).
    let data = synth("learn-data", 10, 48, 11);
    let model = folder("learn").join("model.safetensors");
    std::fs::create_dir_all(model.parent().unwrap()).unwrap();
    let out = succeeded(&train(
        &data,
        &model,
        &[
            "--epochs",
            "25",
            "--width",
            "4",
            "--lr",
            "0.003",
            "--lr-step",
            "0",
            "--split",
            "1,0,0",
            "--no-augment",
        ],
    ));
    assert!(out.contains("no test set"), "{out}");
    let accuracy = classify_accuracy(&model, &data);
    assert!(
        accuracy >= 0.9,
        "accuracy {accuracy} on its own training set\n{out}"
    );
    // Fine-tuning it (--init) for one epoch at a low rate keeps what it
    // learned: it starts from the weights, not from a fresh draw.
    let tuned = model.with_file_name("tuned.safetensors");
    let out = succeeded(&train(
        &data,
        &tuned,
        &[
            "--epochs",
            "1",
            "--width",
            "4",
            "--lr",
            "0.0001",
            "--split",
            "1,0,0",
            "--no-augment",
            "--init",
            model.to_str().unwrap(),
        ],
    ));
    assert!(out.contains("starting from"), "{out}");
    let tuned_accuracy = classify_accuracy(&tuned, &data);
    assert!(
        tuned_accuracy >= 0.8,
        "fine-tuned: {tuned_accuracy} (from {accuracy})\n{out}"
    );
}

#[test]
fn bad_training_input_is_refused_with_what_was_wrong() {
    let data = synth("bad-data", 4, 32, 1);
    let dir = folder("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let stderr = |o: std::process::Output| {
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };

    let err = stderr(train(&data, &dir.join("model.pt"), &["--epochs", "1"]));
    assert!(
        err.contains("model.pt: the model is written as safetensors"),
        "{err}"
    );

    let model = dir.join("model.safetensors");
    let err = stderr(train(&data, &model, &["--epochs", "1", "--resume"]));
    assert!(
        err.contains("--resume") && err.contains("state.json"),
        "{err}"
    );

    succeeded(&train(&data, &model, &["--epochs", "1"]));
    let err = stderr(train(&data, &model, &["--epochs", "2"]));
    assert!(
        err.contains("a checkpoint is there; pass --resume"),
        "{err}"
    );
    let err = stderr(train(
        &data,
        &model,
        &["--epochs", "2", "--resume", "--width", "3"],
    ));
    assert!(
        err.contains("trained with width 2, this run asks for 3"),
        "{err}"
    );
    let err = stderr(train(
        &data,
        &model,
        &["--epochs", "2", "--resume", "--seed", "6"],
    ));
    assert!(err.contains("trained with seed 5"), "{err}");

    let err = stderr(train(
        &data,
        &dir.join("m2.safetensors"),
        &["--split", "0.8,0.2"],
    ));
    assert!(err.contains("three numbers"), "{err}");
    let err = stderr(train(
        &data,
        &dir.join("m3.safetensors"),
        &["--preset", "gpu"],
    ));
    assert!(err.contains("expected cpu or paper"), "{err}");

    // --init: weights of another width are named by tensor and shape.
    let err = stderr(train(
        &data,
        &dir.join("m5.safetensors"),
        &[
            "--epochs",
            "1",
            "--init",
            model.to_str().unwrap(),
            "--width",
            "3",
        ],
    ));
    assert!(
        err.contains("--init") && err.contains("has shape") && err.contains("expected"),
        "{err}"
    );
    let err = stderr(train(
        &data,
        &dir.join("m6.safetensors"),
        &["--epochs", "1", "--init", "/nonexistent.safetensors"],
    ));
    assert!(err.contains("--init: /nonexistent.safetensors"), "{err}");

    std::fs::remove_dir_all(data.join("LG")).unwrap();
    let err = stderr(train(
        &data,
        &dir.join("m4.safetensors"),
        &["--epochs", "1"],
    ));
    assert!(err.contains("no images of class LG"), "{err}");
}
