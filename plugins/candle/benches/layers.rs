//! Where the fast path's time goes: each convolution of a full-width
//! ResNet-18 (torchvision's shapes, batch 1, f32) at 400x400 and 224x224,
//! the max pool, the fusions the network runs (stem and pool by bands,
//! conv1 and the 1x1 shortcut in one pass), on every core. Criterion
//! reports each layer's time; the multiply-adds are in the names (GFLOP/s
//! = 2 * MMAC / ms / 1000).
//!
//!     [EXOHAL_BENCH_ISA=avx2] cargo bench -p exohal-candle --bench layers [-- FILTER]
//!
//! `EXOHAL_BENCH_ISA` (`auto`, `avx512f`, `avx2`, `portable`) picks the
//! kernels; auto, the fastest this CPU has.

use criterion::{Criterion, criterion_group, criterion_main};
use exohal_candle::fast::{Activation, PackedConv, activation, max_pool};
use exohal_candle::resnet::block_plan;
use exohal_candle::workers::Workers;
use exohal_candle::{Isa, IsaName};
use std::hint::black_box;

/// Deterministic values in [-0.05, 0.05).
fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i * 2_654_435_761 + seed * 40_503) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
        .collect()
}

/// The kernels `EXOHAL_BENCH_ISA` names, or the fastest this CPU has.
fn isa() -> Option<Isa> {
    match std::env::var("EXOHAL_BENCH_ISA").as_deref() {
        Ok("auto") | Err(_) => Isa::detect(),
        Ok(name) => IsaName::parse(name).and_then(|n| Isa::require(n).ok()),
    }
}

fn conv(inputs: usize, outputs: usize, kernel: usize, stride: usize, padding: usize) -> PackedConv {
    let w = values(
        outputs * inputs * kernel * kernel,
        inputs + outputs + kernel,
    );
    let b = values(outputs, 7);
    let isa = isa().unwrap_or_else(Isa::portable);
    PackedConv::pack(&w, &b, (inputs, outputs, kernel), (stride, padding), isa).unwrap()
}

fn input(h: usize, c: usize, pad: usize) -> Activation {
    activation(h, h, c, pad, |y, x, ch| {
        ((y * 31 + x * 17 + ch) % 13) as f32 * 0.1
    })
}

fn layers(c: &mut Criterion) {
    let Some(isa) = isa() else {
        eprintln!(
            "SKIPPED: EXOHAL_BENCH_ISA names kernels this CPU lacks, or it has none ({})",
            exohal_candle::simd::cpu_flags()
        );
        return;
    };
    eprintln!("kernels: {}", isa.name());
    let workers = Workers::per_core();
    for size in [400usize, 224] {
        let mut group = c.benchmark_group(format!("resnet18-{size}"));
        group.sample_size(20);
        let stem = conv(3, 64, 7, 2, 3);
        let x = input(size, 3, 3);
        let mut out = stem.output_for(&x, 1);
        let mmac = |conv: &PackedConv, out: &Activation| {
            conv.macs_per_pixel() * out.shape().0 * out.shape().1 / 1_000_000
        };
        group.bench_function(format!("conv1 7x7/2 3-64 {}MMAC", mmac(&stem, &out)), |b| {
            b.iter(|| stem.run(&workers, black_box(&x), &mut out, None, true))
        });
        let (h, w, ch) = out.shape();
        let mut pooled = activation((h - 1) / 2 + 1, (w - 1) / 2 + 1, ch, 1, |_, _, _| 0.0);
        group.bench_function("maxpool 3x3/2", |b| {
            b.iter(|| max_pool(&workers, black_box(&out), &mut pooled))
        });
        // What the network runs: the two fused by bands of rows.
        let mut bands = stem.pool_bands(&x, &workers);
        group.bench_function("conv1+maxpool fused", |b| {
            b.iter(|| stem.run_pooled(&workers, black_box(&x), &mut bands, &mut pooled))
        });
        let mut side = pooled.shape().0;
        for (name, inputs, outputs, stride) in block_plan(64) {
            let x = input(side, inputs, 1);
            let conv1 = conv(inputs, outputs, 3, stride, 1);
            let mut mid = conv1.output_for(&x, 1);
            group.bench_function(
                format!(
                    "{name}.conv1 3x3/{stride} {inputs}-{outputs} {}MMAC",
                    mmac(&conv1, &mid)
                ),
                |b| b.iter(|| conv1.run(&workers, black_box(&x), &mut mid, None, true)),
            );
            let conv2 = conv(outputs, outputs, 3, 1, 1);
            let mut out = conv2.output_for(&mid, 1);
            let residual = input(mid.shape().0, outputs, 0);
            group.bench_function(
                format!(
                    "{name}.conv2 3x3/1 {outputs}-{outputs} +res {}MMAC",
                    mmac(&conv2, &out)
                ),
                |b| {
                    b.iter(|| conv2.run(&workers, black_box(&mid), &mut out, Some(&residual), true))
                },
            );
            if stride != 1 {
                let down = conv(inputs, outputs, 1, stride, 0);
                let mut short = down.output_for(&x, 0);
                group.bench_function(
                    format!(
                        "{name}.downsample 1x1/{stride} {inputs}-{outputs} {}MMAC",
                        mmac(&down, &short)
                    ),
                    |b| b.iter(|| down.run(&workers, black_box(&x), &mut short, None, false)),
                );
                // What the network runs: the two in one pass.
                group.bench_function(format!("{name}.conv1+downsample in one pass"), |b| {
                    b.iter(|| conv1.run_with(&down, &workers, black_box(&x), &mut mid, &mut short))
                });
            }
            side = out.shape().0;
        }
        group.finish();
    }
}

criterion_group!(benches, layers);
criterion_main!(benches);
