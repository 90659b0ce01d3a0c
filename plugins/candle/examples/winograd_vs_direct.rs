//! F(2x2, 3x3) and F(4x4, 3x3) against the direct kernel on ResNet-18's
//! 3x3/1 shapes (`EXOHAL_BENCH_ISA` picks the kernels), in
//! turn in one process (best of 25 rounds), on every core, Winograd split
//! by tiles and by blocks of output channels: ms and, in brackets,
//! effective GFLOP/s (the direct convolution's multiply-adds over the
//! time).
//!
//!     cargo run --release -p exohal-candle --example winograd_vs_direct

use exohal_candle::fast::winograd::{WinogradConv, WinogradTile};
use exohal_candle::fast::{PackedConv, activation};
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
    for (side, c) in [
        (100usize, 64usize),
        (56, 64),
        (50, 128),
        (28, 128),
        (25, 256),
        (14, 256),
        (13, 512),
        (7, 512),
    ] {
        let w = values(c * c * 9, 1);
        let b = values(c, 2);
        let direct = PackedConv::pack(&w, &b, (c, c, 3), (1, 1), isa).unwrap();
        let wino = WinogradConv::new(&w, &b, (c, c), isa)
            .unwrap()
            .for_workers(&workers);
        let wino4 = WinogradConv::with_tile(&w, &b, (c, c), isa, WinogradTile::F4)
            .unwrap()
            .for_workers(&workers);
        let x = activation(side, side, c, 1, |y, x, ch| {
            ((y * 31 + x * 17 + ch) % 13) as f32 * 0.1
        });
        let res = activation(side, side, c, 1, |y, x, ch| ((y + x + ch) % 5) as f32 * 0.1);
        let mut out = direct.output_for(&x, 1);
        let macs = (side * side * c * c * 9) as f64;
        let reps = (100_000_000 / (side * side * c * c * 9)).max(1);
        let mut best = [f64::MAX; 5];
        for _ in 0..25 {
            let t = Instant::now();
            for _ in 0..reps {
                direct.run(&workers, &x, &mut out, Some(&res), true);
            }
            best[0] = best[0].min(t.elapsed().as_secs_f64() / reps as f64);
            let t = Instant::now();
            for _ in 0..reps {
                wino.run_by_tiles(&workers, &x, &mut out, Some(&res), true);
            }
            best[1] = best[1].min(t.elapsed().as_secs_f64() / reps as f64);
            let t = Instant::now();
            for _ in 0..reps {
                wino.run_by_blocks(&workers, &x, &mut out, Some(&res), true);
            }
            best[2] = best[2].min(t.elapsed().as_secs_f64() / reps as f64);
            let t = Instant::now();
            for _ in 0..reps {
                wino4.run_by_tiles(&workers, &x, &mut out, Some(&res), true);
            }
            best[3] = best[3].min(t.elapsed().as_secs_f64() / reps as f64);
            let t = Instant::now();
            for _ in 0..reps {
                wino4.run_by_blocks(&workers, &x, &mut out, Some(&res), true);
            }
            best[4] = best[4].min(t.elapsed().as_secs_f64() / reps as f64);
        }
        let figure = |t: f64| format!("{:.3} ms ({:.0})", t * 1e3, 2.0 * macs / t / 1e9);
        println!(
            "{side}x{side} {c}->{c} on {}: direct {}, F(2x2) by tiles {}, by channel blocks {}, F(4x4) by tiles {}, by blocks {}",
            isa.name(),
            figure(best[0]),
            figure(best[1]),
            figure(best[2]),
            figure(best[3]),
            figure(best[4])
        );
    }
}
