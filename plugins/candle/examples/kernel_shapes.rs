//! The fast path's kernel at different block shapes, side by side in one
//! process (each shape timed in turn, best of 25 rounds, so that a machine
//! whose speed drifts treats them alike): GFLOP/s of the 3x3/1, 3x3/2
//! and 7x7/2 (stem) convolutions of ResNet-18, on every core.
//!
//!     cargo run --release -p exohal-candle --example kernel_shapes -- 2 4
//!
//! Each argument is a shape, `LINES` or `ISA:LINES`: blocks of 1, 2 or 4
//! times 16 output channels per kernel call, on the kernels of `ISA`
//! (`avx512f`, `avx2`, `portable`; the fastest this CPU has where none is
//! named). AVX-512 tiles them 14, 14 and 6 pixels, AVX2 6, 3 and 1. The
//! plugin packs 2 (`PackedConv::pack`).
//!
//!     cargo run --release -p exohal-candle --example kernel_shapes -- avx2:1 avx2:2

use exohal_candle::fast::{PackedConv, activation};
use exohal_candle::workers::Workers;
use std::time::Instant;

fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i * 2_654_435_761 + seed * 40_503) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
        .collect()
}

fn main() {
    use exohal_candle::{Isa, IsaName};
    let shapes: Vec<(Isa, usize)> = std::env::args()
        .skip(1)
        .map(|a| {
            let (isa, lines) = match a.split_once(':') {
                Some((isa, lines)) => {
                    let name = IsaName::parse(isa).expect("ISA is avx512f, avx2 or portable");
                    (Isa::require(name).unwrap_or_else(|e| panic!("{e}")), lines)
                }
                None => (Isa::detect().unwrap_or_else(Isa::portable), a.as_str()),
            };
            (isa, lines.parse().expect("LINES is 1, 2 or 4"))
        })
        .collect();

    let workers = Workers::per_core();
    // The 3x3/1 layers, then the downsampling 3x3/2 ones (SIDE is their
    // input's), then the stem (7x7/2 at 400 and 224).
    for (side, ci, co, kernel, stride) in [
        (100usize, 64usize, 64usize, 3usize, 1usize),
        (56, 64, 64, 3, 1),
        (50, 128, 128, 3, 1),
        (28, 128, 128, 3, 1),
        (25, 256, 256, 3, 1),
        (14, 256, 256, 3, 1),
        (13, 512, 512, 3, 1),
        (7, 512, 512, 3, 1),
        (100, 64, 128, 3, 2),
        (50, 128, 256, 3, 2),
        (25, 256, 512, 3, 2),
        (400, 3, 64, 7, 2),
        (224, 3, 64, 7, 2),
    ] {
        let padding = kernel / 2;
        let w = values(co * ci * kernel * kernel, 1);
        let b = values(co, 2);
        let convs: Vec<PackedConv> = shapes
            .iter()
            .map(|&(isa, lines)| {
                PackedConv::pack_with_lines(&w, &b, (ci, co, kernel), (stride, padding), isa, lines)
                    .unwrap()
            })
            .collect();
        let x = activation(side, side, ci, padding, |y, x, c| {
            ((y * 31 + x * 17 + c) % 13) as f32 * 0.1
        });
        let mut outs: Vec<_> = convs.iter().map(|c| c.output_for(&x, 1)).collect();
        let (ho, wo) = convs[0].output_size(side, side);
        let macs = ho * wo * ci * co * kernel * kernel;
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
            .map(|(t, (isa, lines))| {
                format!(
                    "{} by {}: {:.0} GFLOP/s",
                    isa.name(),
                    lines * 16,
                    2.0 * macs as f64 / t / 1e9
                )
            })
            .collect();
        println!(
            "{kernel}x{kernel}/{stride} {side}x{side} {ci}->{co}: {}",
            figures.join(", ")
        );
    }
}
