//! The candle ResNet-18 against PyTorch: `tools/resnet_golden.py` built a
//! torchvision-compatible ResNet-18 (seeded, batch-norm statistics far from
//! the identity), saved its state_dict as safetensors and as `torch.save`'s
//! `.pth`, some images, and PyTorch's probabilities for them. Both files
//! must give PyTorch's probabilities within 1e-4.
//!
//! An ignored test checks a full-width network at 400x400 as well, run by
//! hand with `EXOHAL_RESNET_FULL=DIR` (the script's `--width 64 --size 400`
//! output; too large to commit).

mod isa;

use candle_core::Device;
use exohal_candle::model::{Engine, EngineChoice, IsaChoice, MetaKeys, ModelMeta, TerrainModel};
use exohal_candle::weights::Weights;
use exohal_candle::{ModelError, ResNet18};
use exohal_frames::images::load;
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/resnet")
}

/// Checks every golden output of `dir` through the weights file `name`
/// (relative to `dir`), on the stock engine and the fast one's every
/// variant this CPU runs.
fn check(dir: &Path, name: &str) -> f64 {
    let mut worst = check_on(dir, name, Engine::Stock.into());
    for isa in isa::variants() {
        let fast = EngineChoice {
            engine: Engine::Fast,
            isa: IsaChoice::Named(isa.name()),
        };
        worst = worst.max(check_on(dir, name, fast));
    }
    worst
}

fn check_on(dir: &Path, name: &str, engine: EngineChoice) -> f64 {
    let golden: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("golden.json")).unwrap()).unwrap();
    let weights = dir.join(name);
    let name = weights.display().to_string();
    let meta = ModelMeta::resolve(&weights, &MetaKeys::default()).unwrap();
    assert_eq!(
        meta.input_size as u64,
        golden["input_size"].as_u64().unwrap()
    );
    let mut model = TerrainModel::load_on(&weights, meta, &Device::Cpu, engine).unwrap();
    assert_eq!(model.engine(), engine.engine);
    let engine = model.engine_report();
    assert_eq!(
        model.net().width() as u64,
        golden["width"].as_u64().unwrap()
    );
    let mut worst = 0.0f64;
    let outputs = golden["outputs"].as_array().unwrap();
    assert!(outputs.len() >= 4);
    for out in outputs {
        let (w, h, rgb) = load(&dir.join(out["image"].as_str().unwrap())).unwrap();
        let ours = model.probabilities(&rgb, w, h).unwrap();
        let theirs: Vec<f64> = out["probabilities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_f64().unwrap())
            .collect();
        assert_eq!(ours.len(), theirs.len());
        for (a, b) in ours.iter().zip(&theirs) {
            let d = (f64::from(*a) - b).abs();
            worst = worst.max(d);
            assert!(
                d < 1e-4,
                "{name} on {engine:?} {}: {ours:?} vs PyTorch {theirs:?}",
                out["image"]
            );
        }
        // A confident answer (0.999) hides a wrong small probability inside
        // 1e-4; the log ratios, which are PyTorch's logit differences, do not.
        let logits: Vec<f64> = out["logits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l.as_f64().unwrap())
            .collect();
        for i in 1..ours.len() {
            let ours_ratio = f64::from(ours[i]).ln() - f64::from(ours[0]).ln();
            let theirs_ratio = logits[i] - logits[0];
            assert!(
                (ours_ratio - theirs_ratio).abs() < 1e-3,
                "{name} on {engine:?} {}: log p[{i}]/p[0] {ours_ratio} vs PyTorch's logits {theirs_ratio}",
                out["image"]
            );
        }
    }
    worst
}

#[test]
fn safetensors_and_pth_give_pytorchs_probabilities() {
    let dir = fixtures();
    let a = check(&dir, "model.safetensors");
    let b = check(&dir, "model.pth");
    println!("largest difference from PyTorch: safetensors {a:.2e}, pth {b:.2e}");
}

#[test]
fn the_shipped_model_gives_pytorchs_probabilities() {
    // tools/torch_check_model.py loaded models/sim-terrain-resnet18 into
    // torchvision's topology with `load_state_dict(strict=True)` (so what
    // `exohal train` saves is a torchvision state_dict, name for name) and
    // saved its answers on pictures at the model's input size.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/shipped");
    let worst = check(
        &dir,
        "../../../../../models/sim-terrain-resnet18.safetensors",
    );
    println!("largest difference from PyTorch: {worst:.2e}");
}

#[test]
fn the_outputs_depend_on_the_image() {
    // Otherwise the golden check above would prove little.
    let golden: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("golden.json")).unwrap())
            .unwrap();
    let p: Vec<f64> = golden["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["probabilities"][0].as_f64().unwrap())
        .collect();
    let spread =
        p.iter().cloned().fold(f64::MIN, f64::max) - p.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.1, "{p:?}");
}

/// By hand: `python3 tools/resnet_golden.py --out DIR --width 64 --size 400`,
/// then `EXOHAL_RESNET_FULL=DIR cargo test -p exohal-candle --test golden -- --ignored`.
#[test]
#[ignore = "needs EXOHAL_RESNET_FULL, the full-width fixtures that tools/resnet_golden.py makes with torch (about 90 MB, not committed)"]
fn a_full_width_network_at_400_matches_pytorch() {
    let dir = std::env::var_os("EXOHAL_RESNET_FULL").expect(
        "EXOHAL_RESNET_FULL names the output of tools/resnet_golden.py --width 64 --size 400",
    );
    let worst = check(Path::new(&dir), "model.safetensors");
    let worst_pth = check(Path::new(&dir), "model.pth");
    println!(
        "full width at 400x400: largest difference {worst:.2e} (safetensors), {worst_pth:.2e} (pth)"
    );
}

#[test]
fn a_missing_or_mis_shaped_tensor_names_it_and_both_shapes() {
    let dir = fixtures();
    let load = |edit: &dyn Fn(&mut std::collections::BTreeMap<String, candle_core::Tensor>)| {
        let mut tensors: std::collections::BTreeMap<_, _> =
            candle_core::safetensors::load(dir.join("model.safetensors"), &Device::Cpu)
                .unwrap()
                .into_iter()
                .collect();
        edit(&mut tensors);
        ResNet18::load(
            Weights::from_tensors("edited.safetensors", tensors),
            &Device::Cpu,
        )
        .err()
        .unwrap()
    };
    let e = load(&|t| {
        t.remove("layer3.1.bn2.running_var");
    });
    assert!(
        matches!(&e, ModelError::MissingTensor { path, tensor, .. }
            if path.ends_with("edited.safetensors") && tensor == "layer3.1.bn2.running_var"),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("tensor `layer3.1.bn2.running_var` is missing (expected shape [16])"),
        "{e}"
    );
    let e = load(&|t| {
        let x = candle_core::Tensor::zeros((16, 4, 3, 3), candle_core::DType::F32, &Device::Cpu)
            .unwrap();
        t.insert("layer3.0.conv1.weight".into(), x);
    });
    assert!(
        matches!(&e, ModelError::Shape { tensor, found, expected, .. }
            if tensor == "layer3.0.conv1.weight" && found == &[16, 4, 3, 3] && expected == "[16, 8, 3, 3]"),
        "{e}"
    );
    let e = load(&|t| {
        let x = candle_core::Tensor::zeros((4,), candle_core::DType::F32, &Device::Cpu).unwrap();
        t.insert("head.extra".into(), x);
    });
    assert!(
        matches!(&e, ModelError::Leftover { count: 1, names, .. } if names == &["head.extra"]),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("1 tensors are not part of a ResNet-18 (head.extra)"),
        "{e}"
    );
    let e = load(&|t| {
        let x = candle_core::Tensor::zeros((3, 16), candle_core::DType::F32, &Device::Cpu).unwrap();
        t.insert("fc.weight".into(), x);
    });
    assert!(
        e.to_string()
            .contains("tensor `fc.weight` has shape [3, 16], expected [classes, 32]"),
        "{e}"
    );
    let e = Weights::load(dir.join("golden.json")).err().unwrap();
    assert!(
        matches!(&e, ModelError::Format { why, .. } if why.starts_with("not a PyTorch state_dict file")),
        "{e}"
    );
}
