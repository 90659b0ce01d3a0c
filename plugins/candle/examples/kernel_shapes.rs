//! The fast path's kernel at different register shapes, side by side in one
//! process (each shape timed in turn, best of 25 rounds, so that a machine
//! whose speed drifts treats them alike): GFLOP/s of the 3x3/1
//! convolutions of ResNet-18's stages, on every core.
//!
//!     cargo run --release -p exohal-candle --example kernel_shapes -- 2 4
//!
//! Each argument is a shape: 1, 2 or 4 registers of 16 output channels per
//! kernel call (14, 14 and 6 pixels). The plugin packs 2 (`PackedConv::pack`).

use exohal_candle::fast::{PackedConv, activation};
use exohal_candle::workers::Workers;
use std::time::Instant;

fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i * 2_654_435_761 + seed * 40_503) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
        .collect()
}

fn main() {
    let shapes: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("a shape is 1, 2 or 4"))
        .collect();
    if !exohal_candle::FastResNet18::cpu_supported() {
        eprintln!("SKIPPED: this CPU has no AVX-512F");
        return;
    }
    let workers = Workers::per_core();
    for (side, ci, co) in [
        (100usize, 64usize, 64usize),
        (56, 64, 64),
        (50, 128, 128),
        (28, 128, 128),
        (25, 256, 256),
        (14, 256, 256),
        (13, 512, 512),
        (7, 512, 512),
    ] {
        let w = values(co * ci * 9, 1);
        let b = values(co, 2);
        let convs: Vec<PackedConv> = shapes
            .iter()
            .map(|&r| PackedConv::pack_with_registers(&w, &b, (ci, co, 3), (1, 1), r).unwrap())
            .collect();
        let x = activation(side, side, ci, 1, |y, x, c| {
            ((y * 31 + x * 17 + c) % 13) as f32 * 0.1
        });
        let mut outs: Vec<_> = convs.iter().map(|c| c.output_for(&x, 1)).collect();
        let macs = side * side * ci * co * 9;
        let reps = (200_000_000 / macs).max(1);
        let mut best = vec![f64::MAX; convs.len()];
        for _ in 0..25 {
            for (i, c) in convs.iter().enumerate() {
                let t = Instant::now();
                for _ in 0..reps {
                    c.run(&workers, &x, &mut outs[i], None, true);
                }
                best[i] = best[i].min(t.elapsed().as_secs_f64() / reps as f64);
            }
        }
        let figures: Vec<String> = best
            .iter()
            .zip(&shapes)
            .map(|(t, r)| format!("{r} registers: {:.0} GFLOP/s", 2.0 * macs as f64 / t / 1e9))
            .collect();
        println!("{side}x{side} {ci}->{co}: {}", figures.join(", "));
    }
}
