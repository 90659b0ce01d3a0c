//! The candle ResNet-18 classifier as users run it: in the simulated run,
//! and through `exohal classify`, with the small PyTorch-saved fixture
//! network of plugins/candle/tests/data/resnet (untrained: these tests check
//! the plumbing; plugins/candle/tests/golden.rs checks the numbers against
//! PyTorch).

use crate::common;
use common::{exohal, succeeded};

const WEIGHTS: &str = "plugins/candle/tests/data/resnet/model.pth";

#[test]
fn the_sim_runs_with_the_candle_classifier() {
    let json = common::temp("candle", "sim.json");
    let weights = format!("classifier.weights=\"{WEIGHTS}\"");
    let out = exohal(&[
        "run",
        "--profile",
        "sim",
        "--duration",
        "8",
        "--set",
        "classifier.plugin=candle",
        "--set",
        &weights,
        "--json",
        json.to_str().unwrap(),
    ]);
    succeeded(&out);
    let counts = &common::read_json(&json)["counts"];
    assert!(counts["classified"].as_u64().unwrap() > 200, "{counts}");
    assert_eq!(counts["classifier_errors"], 0, "{counts}");
}

#[test]
fn classify_runs_a_folder_through_the_network() {
    let weights = format!("weights=\"{WEIGHTS}\"");
    let out = exohal(&[
        "classify",
        "--classifier",
        "candle",
        "--set",
        &weights,
        "--images",
        "data/terrain-samples",
        "--json",
    ]);
    let doc: serde_json::Value = serde_json::from_str(succeeded(&out).trim()).unwrap();
    let images = doc["images"].as_array().unwrap();
    assert_eq!(images.len(), 12);
    let mut classes = std::collections::BTreeSet::new();
    for i in images {
        let p = &i["probabilities"];
        let sum: f64 = ["IS", "LG", "DS"]
            .iter()
            .map(|c| p[c].as_f64().unwrap())
            .sum();
        assert!((sum - 1.0).abs() < 1e-5, "{i}");
        classes.insert(i["class"].as_str().unwrap().to_string());
    }
    assert!(
        classes.len() > 1,
        "an untrained network still answers by image: {classes:?}"
    );
}

#[test]
fn bad_weights_and_metadata_are_named() {
    let run = |sets: &[&str]| {
        let mut args = vec![
            "run",
            "--profile",
            "sim",
            "--duration",
            "1",
            "--set",
            "classifier.plugin=candle",
        ];
        for s in sets {
            args.extend_from_slice(&["--set", s]);
        }
        exohal(&args)
    };
    let e =
        String::from_utf8_lossy(&run(&["classifier.weights=\"README.md\""]).stderr).into_owned();
    assert!(
        e.contains("README.md: not a PyTorch state_dict file"),
        "{e}"
    );
    let weights = format!("classifier.weights=\"{WEIGHTS}\"");
    let out = run(&[&weights, "classifier.classes=[\"IS\", \"LG\"]"]);
    let e = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        e.contains("the network has 3 outputs, its metadata names 2 classes (IS, LG)"),
        "{e}"
    );
    let out = run(&[&weights, "classifier.classes=[\"IS\", \"XX\", \"DS\"]"]);
    let e = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        e.contains("classifier.classes: expected a terrain (IS) or name=terrain (IS-S=IS) for each class, found \"XX\": unknown terrain"),
        "{e}"
    );
    let out = run(&[&weights, "classifier.width=64"]);
    let e = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        e.contains("the network has width 4, its metadata says 64"),
        "{e}"
    );
    let out = run(&[&weights, "classifier.engine=\"gpu\""]);
    let e = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        e.contains("classifier.engine: expected \"fast\"") && e.contains("found \"gpu\""),
        "{e}"
    );
}

#[test]
fn the_shipped_model_names_each_sample_on_both_engines() {
    // The shipped model on the sample pictures (docs/classifier.md's example): the fast
    // engine (the default) and candle's stock path, named as a profile
    // names the keys, agree, and both name each picture's folder (frames
    // tools/terrain_samples.py picked a second away from any change of
    // terrain, so each shows one terrain only).
    let answers = |engine: &str| {
        let out = exohal(&[
            "classify",
            "--classifier",
            "candle",
            "--set",
            "classifier.weights=\"models/sim-terrain-resnet18.safetensors\"",
            "--set",
            &format!("classifier.engine=\"{engine}\""),
            "--images",
            "data/terrain-samples",
            "--json",
        ]);
        let doc: serde_json::Value = serde_json::from_str(succeeded(&out).trim()).unwrap();
        doc["images"].as_array().unwrap().clone()
    };
    let (fast, stock) = (answers("fast"), answers("stock"));
    assert_eq!(fast.len(), 12);
    assert_eq!(fast.len(), stock.len());
    for (f, s) in fast.iter().zip(&stock) {
        assert_eq!(f["path"], s["path"]);
        assert_eq!(f["class"], s["class"], "{f} vs {s}");
        assert_eq!(f["class"], f["truth"], "{f}");
        for c in ["IS", "LG", "DS"] {
            let d = (f["probabilities"][c].as_f64().unwrap()
                - s["probabilities"][c].as_f64().unwrap())
            .abs();
            assert!(d < 1e-4, "{c}: {f} vs {s}");
        }
    }
}

/// The fast engine's kernels `isa = "auto"` picks on this CPU, as
/// /proc/cpuinfo's flags say (None: candle's stock path).
fn auto_isa() -> Option<&'static str> {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let has = |flag: &str| cpuinfo.split_whitespace().any(|w| w == flag);
    if !cfg!(target_arch = "x86_64") {
        None
    } else if has("avx512f") {
        Some("avx512f")
    } else if has("avx2") && has("fma") {
        Some("avx2+fma")
    } else {
        None
    }
}

#[test]
fn classify_and_run_name_the_engine_and_its_kernels() {
    let classify = |sets: &[&str]| {
        let mut args = vec![
            "classify",
            "--classifier",
            "candle",
            "--set",
            "weights=builtin:sim-terrain",
            "--images",
            "data/terrain-samples",
            "--json",
        ];
        for s in sets {
            args.extend_from_slice(&["--set", s]);
        }
        exohal(&args)
    };
    let engine = |out: &std::process::Output| {
        let doc: serde_json::Value = serde_json::from_str(succeeded(out).trim()).unwrap();
        (doc["engine"].clone(), doc["images"].clone())
    };
    let (auto, answers) = engine(&classify(&[]));
    match auto_isa() {
        Some(isa) => assert_eq!(auto, serde_json::json!({"name": "fast", "isa": isa})),
        None => assert_eq!(auto, serde_json::json!({"name": "stock", "isa": null})),
    }
    let (stock, _) = engine(&classify(&["classifier.engine=stock"]));
    assert_eq!(stock, serde_json::json!({"name": "stock", "isa": null}));
    // `candle`, the stock engine's older name, still reads.
    let (older, _) = engine(&classify(&["classifier.engine=candle"]));
    assert_eq!(older, stock);
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let has = |flag: &str| cpuinfo.split_whitespace().any(|w| w == flag);
    for (key, name, present) in [
        (
            "avx512f",
            "avx512f",
            cfg!(target_arch = "x86_64") && has("avx512f"),
        ),
        (
            "avx2",
            "avx2+fma",
            cfg!(target_arch = "x86_64") && has("avx2") && has("fma"),
        ),
        ("portable", "portable", true),
    ] {
        let out = classify(&[&format!("classifier.isa={key}")]);
        if present {
            let (forced, forced_answers) = engine(&out);
            assert_eq!(forced, serde_json::json!({"name": "fast", "isa": name}));
            for (a, b) in answers
                .as_array()
                .unwrap()
                .iter()
                .zip(forced_answers.as_array().unwrap())
            {
                assert_eq!(a["class"], b["class"], "{key}: {a} vs {b}");
            }
        } else {
            let e = String::from_utf8_lossy(&out.stderr).into_owned();
            assert!(!out.status.success(), "isa={key} ran on a CPU without it");
            assert!(e.contains("this CPU has"), "{e}");
        }
    }
    let e = classify(&["classifier.isa=neon"]);
    let e = String::from_utf8_lossy(&e.stderr).into_owned();
    assert!(
        e.contains("isa: expected \"auto\", \"avx512f\", \"avx2\" or \"portable\"")
            && e.contains("found \"neon\""),
        "{e}"
    );
    let e = classify(&["classifier.engine=stock", "classifier.isa=portable"]);
    let e = String::from_utf8_lossy(&e.stderr).into_owned();
    assert!(e.contains("engine = \"stock\" has none"), "{e}");

    // A run names the engine in its summary and its JSON.
    let dir = common::temp("candle", "engine");
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("run.json");
    let out = exohal(&[
        "run",
        "--profile",
        "sim-candle",
        "--duration",
        "2",
        "--set",
        "classifier.isa=portable",
        "--json",
        json.to_str().unwrap(),
    ]);
    let text = succeeded(&out);
    assert!(
        text.contains("classifier engine: fast (portable)"),
        "{text}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        summary["classifier_engine"],
        serde_json::json!({"name": "fast", "isa": "portable"})
    );
    assert!(summary["counts"]["classified"].as_u64().unwrap() > 0);
}

#[test]
fn dataset_synth_writes_a_folder_per_class_reproducibly() {
    let dir = |name: &str| {
        let d = common::temp("candle", name);
        let _ = std::fs::remove_dir_all(&d);
        d
    };
    let (a, b) = (dir("synth-a"), dir("synth-b"));
    for out in [&a, &b] {
        succeeded(&exohal(&[
            "dataset",
            "synth",
            "--out",
            out.to_str().unwrap(),
            "--per-class",
            "4",
            "--seed",
            "5",
            "--size",
            "48",
        ]));
    }
    for class in ["IS", "LG", "DS"] {
        let mut files: Vec<_> = std::fs::read_dir(a.join(class))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert_eq!(files.len(), 4, "{class}");
        for f in &files {
            let same = b.join(class).join(f.file_name().unwrap());
            assert_eq!(
                std::fs::read(f).unwrap(),
                std::fs::read(same).unwrap(),
                "the same seed, the same picture"
            );
            let (w, h, _) = exohal_frames::images::load(f).unwrap();
            assert_eq!((w, h), (48, 48));
        }
    }
    let out = exohal(&[
        "dataset",
        "synth",
        "--out",
        a.to_str().unwrap(),
        "--per-class",
        "1",
    ]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not empty"),
        "nothing is overwritten"
    );
    // `exohal classify` reads the layout.
    let text = succeeded(&exohal(&[
        "classify",
        "--classifier",
        "stub",
        "--images",
        a.to_str().unwrap(),
    ]));
    assert!(text.contains("precision:"), "{text}");
}

#[test]
fn sim_candle_decides_steps_from_the_rendered_frames() {
    // The whole protocol with the shipped model reading every rendered
    // frame, held to the paper's per-step precisions (IS 85.6 %, LG 97.6 %,
    // DS 91.1 %). The shipped model measures IS 96.5 %, LG 98.7 %, DS 95.3 %
    // on this seed through the default filter, IS 95.5 %, LG 99.5 %,
    // DS 95.3 % through the paper's vote; a network that did not learn gets
    // about 20 % (the fixture above).
    let json = common::temp("candle", "sim-candle.json");
    let out = exohal(&[
        "run",
        "--profile",
        "sim-candle",
        "--json",
        json.to_str().unwrap(),
    ]);
    let text = succeeded(&out);
    let doc = common::read_json(&json);
    let counts = &doc["counts"];
    assert_eq!(counts["classifier_errors"], 0, "{counts}");
    assert_eq!(counts["frames_dropped"], 0, "{counts}");
    assert!(counts["classified"].as_u64().unwrap() > 9000, "{counts}");
    // The rule in force (the default filter) and the paper's pipeline
    // (Eq. 10's vote, reported beside it on the same frames) are both held
    // to the paper's figures.
    assert_eq!(doc["decision"], "filter");
    for figures in [&doc["step_precision"], &doc["paper_vote"]["step_precision"]] {
        for (class, paper) in [("IS", 0.856), ("LG", 0.976), ("DS", 0.911)] {
            let p = figures[class].as_f64().unwrap();
            assert!(
                p >= paper,
                "{class}: per-step precision {p}, the paper's {paper}\n{text}"
            );
        }
    }
}
