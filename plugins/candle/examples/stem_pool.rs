//! ResNet-18's stem (7x7/2, 3 -> 64, ReLU) and its 3x3/2 max pool, run
//! apart (`PackedConv::run`, then `max_pool`) and fused by bands of rows
//! (`PackedConv::run_pooled`, what the plugin runs), at 2 and 4 registers
//! of output channels; best of 40 rounds each, on every core.
//!
//!     cargo run --release -p exohal-candle --example stem_pool -- [SIDE]
//!
//! SIDE is the input's side (224 unless given).

use exohal_candle::fast::{PackedConv, activation, max_pool};
use exohal_candle::workers::Workers;
use std::time::Instant;

fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i * 2_654_435_761 + seed * 40_503) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
        .collect()
}

/// The kernels `EXOHAL_BENCH_ISA` names (`avx512f`, `avx2`, `portable`),
/// else the fastest this CPU has.
fn isa() -> Option<exohal_candle::Isa> {
    use exohal_candle::{Isa, IsaName};
    match std::env::var("EXOHAL_BENCH_ISA").as_deref() {
        Ok("auto") | Err(_) => Isa::detect(),
        Ok(name) => IsaName::parse(name).and_then(|n| Isa::require(n).ok()),
    }
}

fn main() {
    let Some(isa) = isa() else {
        eprintln!(
            "SKIPPED: no kernels for this CPU ({}) under EXOHAL_BENCH_ISA",
            exohal_candle::simd::cpu_flags()
        );
        return;
    };
    let workers = Workers::per_core();
    let side: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("SIDE is a number of pixels"))
        .unwrap_or(224);
    let w = values(64 * 3 * 49, 1);
    let b = values(64, 2);
    let x = activation(side, side, 3, 3, |y, x, c| {
        ((y * 31 + x * 17 + c) % 13) as f32 * 0.1
    });
    for regs in [2usize, 4] {
        let conv = PackedConv::pack_with_lines(&w, &b, (3, 64, 7), (2, 3), isa, regs).unwrap();
        let mut out = conv.output_for(&x, 1);
        let (oh, ow) = conv.output_size(side, side);
        let mut pool = activation((oh - 1) / 2 + 1, (ow - 1) / 2 + 1, 64, 1, |_, _, _| 0.0);
        let mut bands = conv.pool_bands(&x, &workers);
        let (mut a, mut p, mut f) = (f64::MAX, f64::MAX, f64::MAX);
        for _ in 0..40 {
            let t = Instant::now();
            conv.run(&workers, &x, &mut out, None, true);
            a = a.min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            max_pool(&workers, &out, &mut pool);
            p = p.min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            assert!(conv.run_pooled(&workers, &x, &mut bands, &mut pool));
            f = f.min(t.elapsed().as_secs_f64());
        }
        println!(
            "R={regs}: conv {:.3} ms + pool {:.3} ms; fused {:.3} ms",
            a * 1e3,
            p * 1e3,
            f * 1e3
        );
    }
}
