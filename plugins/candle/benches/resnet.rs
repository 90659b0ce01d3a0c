//! The candle ResNet-18's CPU inference at batch 1, f32, 400x400 and
//! 224x224, on weights and inputs that `bench/classifier_peers.py` wrote
//! (`EXOHAL_BENCH_DIR`), so that bench/classifier.sh compares it with
//! PyTorch and ONNX Runtime in one run. Prints one JSON line per size, and
//! checks the logits against PyTorch's.
//!
//!     bench/classifier.sh

use candle_core::{Device, Tensor};
use exohal_candle::ResNet18;
use exohal_candle::weights::Weights;
use std::path::PathBuf;
use std::time::Instant;

/// A `.npy` file of little-endian f32 (what numpy's `np.save` writes for a
/// float32 array), as a flat vector.
fn npy_f32(path: &std::path::Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x93NUMPY"),
        "{}: not a .npy file",
        path.display()
    );
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
    assert!(
        header.contains("'<f4'"),
        "{}: expected float32, got {header}",
        path.display()
    );
    bytes[10 + header_len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn main() {
    let Some(dir) = std::env::var_os("EXOHAL_BENCH_DIR").map(PathBuf::from) else {
        eprintln!(
            "SKIPPED: set EXOHAL_BENCH_DIR (bench/classifier.sh does) to the folder bench/classifier_peers.py wrote"
        );
        return;
    };
    let runs: usize = std::env::var("EXOHAL_BENCH_RUNS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(10);
    let device = Device::Cpu;
    let weights = Weights::load(&dir.join("model.safetensors")).unwrap();
    let net = ResNet18::load(weights, &device).unwrap();
    for size in [400usize, 224] {
        let input = npy_f32(&dir.join(format!("input-{size}.npy")));
        let x = Tensor::from_vec(input, (1, 3, size, size), &device).unwrap();
        for _ in 0..2 {
            net.forward(&x).unwrap();
        }
        let mut times: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                net.forward(&x).unwrap();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let logits = net
            .forward(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let reference = npy_f32(&dir.join(format!("logits-{size}.npy")));
        let diff = logits
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        println!(
            "{{\"runtime\": \"candle\", \"size\": {size}, \"ms\": {:.3}, \"max_logit_diff_vs_pytorch\": {diff:e}}}",
            times[times.len() / 2]
        );
    }
}
