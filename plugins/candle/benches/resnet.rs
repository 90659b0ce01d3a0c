//! The candle ResNet-18's CPU inference at batch 1, f32, 400x400 and
//! 224x224, on weights and inputs that `bench/classifier_peers.py` wrote
//! (`EXOHAL_BENCH_DIR`), so that bench/classifier.sh compares it with
//! PyTorch and ONNX Runtime in one run. Prints one JSON line per size, and
//! checks the logits against PyTorch's.
//!
//!     bench/classifier.sh

use candle_core::{Device, Tensor};
use exohal_candle::weights::Weights;
use exohal_candle::{FastResNet18, Isa, IsaName, ResNet18};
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

/// Median and fastest of `runs` timed calls after two warm-ups, ms.
fn median_ms(runs: usize, mut run: impl FnMut()) -> (f64, f64) {
    run();
    run();
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

/// This process's peak resident memory (`VmHWM`), MiB.
fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

/// The machine's f32 fused multiply-add peak on every core (a rayon
/// thread each) with `isa`'s vectors, GFLOP/s: independent chains per
/// thread, enough for two FMA ports at any latency this side of 12 cycles
/// (24 zmm for AVX-512, 12 ymm for AVX2, within their registers), best of
/// five runs; 0 where the CPU lacks the ISA.
fn fma_peak_gflops(isa: &str) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        #[target_feature(enable = "avx512f")]
        fn chains512(iterations: u64) -> f32 {
            // Two sets of twelve: LLVM keeps each in registers (one array
            // of 24 it spills).
            let mut even = [_mm512_set1_ps(0.5); 12];
            let mut odd = [_mm512_set1_ps(0.25); 12];
            let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
            for _ in 0..iterations {
                for x in even.iter_mut() {
                    *x = _mm512_fmadd_ps(*x, a, b);
                }
                for x in odd.iter_mut() {
                    *x = _mm512_fmadd_ps(*x, a, b);
                }
            }
            even.iter()
                .chain(&odd)
                .map(|x| _mm512_reduce_add_ps(*x))
                .sum()
        }
        #[target_feature(enable = "avx2,fma")]
        fn chains256(iterations: u64) -> f32 {
            let mut even = [_mm256_set1_ps(0.5); 6];
            let mut odd = [_mm256_set1_ps(0.25); 6];
            let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
            for _ in 0..iterations {
                for x in even.iter_mut() {
                    *x = _mm256_fmadd_ps(*x, a, b);
                }
                for x in odd.iter_mut() {
                    *x = _mm256_fmadd_ps(*x, a, b);
                }
            }
            let mut lanes = [0.0f32; 8];
            let mut sum = 0.0;
            for x in even.iter().chain(&odd) {
                // SAFETY: 8 f32 of room.
                unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *x) };
                sum += lanes.iter().sum::<f32>();
            }
            sum
        }
        let (chains, flops_per_iteration): (fn(u64) -> f32, f64) = match isa {
            "avx512f" if std::arch::is_x86_feature_detected!("avx512f") => {
                // SAFETY: AVX-512F was detected.
                (|n| unsafe { chains512(n) }, 24.0 * 16.0 * 2.0)
            }
            "avx2+fma"
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma") =>
            {
                // SAFETY: AVX2 and FMA were detected.
                (|n| unsafe { chains256(n) }, 12.0 * 8.0 * 2.0)
            }
            _ => return 0.0,
        };
        let threads = rayon::current_num_threads();
        let iterations = 20_000_000u64;
        let mut best = 0.0f64;
        for _ in 0..5 {
            let t = Instant::now();
            // One run on every thread of the pool at once.
            let sink: f32 = rayon::broadcast(|_| chains(iterations)).iter().sum();
            std::hint::black_box(sink);
            let flops = threads as f64 * iterations as f64 * flops_per_iteration;
            best = best.max(flops / t.elapsed().as_secs_f64() / 1e9);
        }
        best
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        0.0
    }
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max)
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
    // `EXOHAL_BENCH_ONLY=fast|stock` times one path (bench/classifier.sh
    // runs each in its own process, to read its peak memory).
    let only = std::env::var("EXOHAL_BENCH_ONLY").unwrap_or_default();
    if only == "peak" {
        for isa in ["avx512f", "avx2+fma"] {
            println!(
                "{{\"runtime\": \"fma-peak\", \"isa\": \"{isa}\", \"threads\": {}, \"gflops\": {:.1}}}",
                rayon::current_num_threads(),
                fma_peak_gflops(isa)
            );
        }
        return;
    }
    // `EXOHAL_BENCH_ISA=auto|avx512f|avx2|portable`: the fast engine's
    // kernels (auto: the fastest this CPU has).
    let isa = match std::env::var("EXOHAL_BENCH_ISA").as_deref() {
        Ok("auto") | Err(_) => Isa::detect(),
        Ok(name) => {
            let name = IsaName::parse(name).unwrap_or_else(|| {
                panic!("EXOHAL_BENCH_ISA={name}: expected auto, avx512f, avx2 or portable")
            });
            Some(Isa::require(name).unwrap_or_else(|e| panic!("EXOHAL_BENCH_ISA: {e}")))
        }
    };
    let device = Device::Cpu;
    let weights = Weights::load(dir.join("model.safetensors")).unwrap();
    let net = ResNet18::load(weights, &device).unwrap();
    let mut fast = isa.map(|isa| FastResNet18::from_net(&net, isa).unwrap());
    if fast.is_none() {
        eprintln!(
            "SKIPPED candle-fast: this CPU has {}, none of the fast engine's ISAs",
            exohal_candle::simd::cpu_flags()
        );
    }
    for size in [400usize, 224] {
        let input = npy_f32(&dir.join(format!("input-{size}.npy")));
        let reference = npy_f32(&dir.join(format!("logits-{size}.npy")));
        let x = Tensor::from_vec(input.clone(), (1, 3, size, size), &device).unwrap();
        if only != "fast" {
            let (ms, min_ms) = median_ms(runs, || {
                net.forward(&x).unwrap();
            });
            let logits = net
                .forward(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            println!(
                "{{\"runtime\": \"candle-stock\", \"size\": {size}, \"ms\": {ms:.3}, \"min_ms\": {min_ms:.3}, \"peak_mib\": {:.1}, \"max_logit_diff_vs_pytorch\": {:e}}}",
                peak_mib(),
                max_diff(&logits, &reference)
            );
        }
        if let (Some(fast), true) = (fast.as_mut(), only != "stock") {
            // The plugin's own path: the picture written into the network's
            // input buffer, no tensor in between.
            let fill = |fast: &mut FastResNet18| {
                fast.input_mut(size, size)
                    .fill(|y, x, c| input[(c * size + y) * size + x]);
            };
            let (ms, min_ms) = median_ms(runs, || {
                fill(fast);
                fast.logits_of_input();
            });
            fill(fast);
            let logits = fast.logits_of_input().to_vec();
            if std::env::var_os("EXOHAL_BENCH_LAYERS").is_some() {
                let mut rows: Vec<(String, usize, f64)> = Vec::new();
                for _ in 0..runs {
                    fill(fast);
                    let mut t = Instant::now();
                    let mut i = 0;
                    fast.logits_timed(|name, macs| {
                        let dt = t.elapsed().as_secs_f64();
                        if rows.len() <= i {
                            rows.push((name.to_string(), macs, 0.0));
                        }
                        rows[i].2 += dt / runs as f64;
                        i += 1;
                        t = Instant::now();
                    });
                }
                for (name, macs, s) in &rows {
                    eprintln!(
                        "{size} {name:<10} {:7.3} ms {:7.1} GFLOP/s",
                        s * 1e3,
                        2.0 * *macs as f64 / s / 1e9
                    );
                }
            }
            println!(
                "{{\"runtime\": \"candle-fast ({})\", \"isa\": \"{}\", \"size\": {size}, \"ms\": {ms:.3}, \"min_ms\": {min_ms:.3}, \"peak_mib\": {:.1}, \"max_logit_diff_vs_pytorch\": {:e}}}",
                fast.isa().name(),
                fast.isa().name(),
                peak_mib(),
                max_diff(&logits, &reference)
            );
        }
    }
}
