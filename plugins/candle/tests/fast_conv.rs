//! The fast CPU path against candle's reference: each packed convolution
//! against `candle_nn::Conv2d` (candle's `conv2d`) on random shapes, and the
//! whole network against [`ResNet18::forward`].
//!
//! Every test runs the portable variant and each ISA variant this CPU has
//! (`isa::variants`: the others say SKIPPED, or fail where
//! `EXOHAL_REQUIRE_ISA` names them). Each is held to candle within
//! rounding, and the ISA variants to the portable one bit for bit: the
//! order of arithmetic is the same in all of them.

mod isa;

use candle_core::{DType, Device, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Module};
use exohal_candle::fast::{Activation, PackedConv, activation, max_pool};
use exohal_candle::workers::Workers;
use exohal_candle::{FastResNet18, Isa, ResNet18};
use proptest::prelude::*;

/// Panics unless `a` and `b` hold the same values, bit for bit.
fn assert_same_bits(a: &Activation, b: &Activation, what: &str) {
    let (h, w, c) = a.shape();
    assert_eq!(b.shape(), (h, w, c), "{what}: shapes");
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let (p, q) = (a.get(y, x, ch), b.get(y, x, ch));
                assert!(
                    p.to_bits() == q.to_bits(),
                    "{what}: ({y}, {x}, {ch}) is {p} on one variant and {q} on the other"
                );
            }
        }
    }
}

/// A deterministic pseudo-random value in [-1, 1) for index `i` and `seed`.
fn value(seed: u64, i: usize) -> f32 {
    let mut z = seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

struct Case {
    inputs: usize,
    outputs: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    height: usize,
    width: usize,
    residual: bool,
    relu: bool,
    seed: u64,
}

/// Largest difference between the fast convolution on `isa` and candle's,
/// the largest magnitude of candle's output, and the fast output.
fn compare(c: &Case, isa: Isa) -> (f32, f32, Activation) {
    let workers = Workers::per_core();
    let dev = Device::Cpu;
    let n_w = c.outputs * c.inputs * c.kernel * c.kernel;
    let weight: Vec<f32> = (0..n_w).map(|i| value(c.seed, i) * 0.2).collect();
    let bias: Vec<f32> = (0..c.outputs).map(|i| value(c.seed + 1, i)).collect();
    let x: Vec<f32> = (0..c.inputs * c.height * c.width)
        .map(|i| value(c.seed + 2, i))
        .collect();
    let conv = Conv2d::new(
        Tensor::from_vec(
            weight.clone(),
            (c.outputs, c.inputs, c.kernel, c.kernel),
            &dev,
        )
        .unwrap(),
        Some(Tensor::from_vec(bias.clone(), c.outputs, &dev).unwrap()),
        Conv2dConfig {
            padding: c.padding,
            stride: c.stride,
            dilation: 1,
            groups: 1,
            ..Default::default()
        },
    );
    let xt = Tensor::from_vec(x.clone(), (1, c.inputs, c.height, c.width), &dev).unwrap();
    let mut reference = conv.forward(&xt).unwrap();
    let (_, _, ho, wo) = reference.dims4().unwrap();
    let res: Vec<f32> = (0..c.outputs * ho * wo)
        .map(|i| value(c.seed + 3, i))
        .collect();
    if c.residual {
        reference = (reference
            + Tensor::from_vec(res.clone(), (1, c.outputs, ho, wo), &dev).unwrap())
        .unwrap();
    }
    if c.relu {
        reference = reference.relu().unwrap();
    }
    let reference = reference.flatten_all().unwrap().to_vec1::<f32>().unwrap();

    let packed = PackedConv::pack(
        &weight,
        &bias,
        (c.inputs, c.outputs, c.kernel),
        (c.stride, c.padding),
        isa,
    )
    .unwrap();
    assert_eq!(packed.output_size(c.height, c.width), (ho, wo));
    let input = activation(
        c.height,
        c.width,
        c.inputs,
        c.padding.max(1),
        |y, x_, ch| x[(ch * c.height + y) * c.width + x_],
    );
    let residual = activation(ho, wo, c.outputs, 1, |y, x_, ch| {
        res[(ch * ho + y) * wo + x_]
    });
    let mut out = packed.output_for(&input, 1);
    packed.run(
        &workers,
        &input,
        &mut out,
        c.residual.then_some(&residual),
        c.relu,
    );
    assert!(
        out.border_is_zero(),
        "the convolution wrote into its output's border"
    );
    let mut worst = 0.0f32;
    let mut largest = 0.0f32;
    for ch in 0..c.outputs {
        for y in 0..ho {
            for x_ in 0..wo {
                let r = reference[(ch * ho + y) * wo + x_];
                worst = worst.max((out.get(y, x_, ch) - r).abs());
                largest = largest.max(r.abs());
            }
        }
    }
    (worst, largest, out)
}

/// [`compare`] on every variant: each within `tolerance(largest)` of
/// candle, and each ISA variant equal to the portable one.
fn compare_everywhere(c: &Case, tolerance: impl Fn(f32) -> f32, what: &str) -> Result<(), String> {
    let mut portable: Option<Activation> = None;
    for isa in isa::variants() {
        let (worst, largest, out) = compare(c, isa);
        if worst > tolerance(largest) {
            return Err(format!(
                "{what} on {}: off by {worst} (largest {largest})",
                isa.name()
            ));
        }
        match &portable {
            None => portable = Some(out),
            Some(p) => assert_same_bits(p, &out, &format!("{what}, portable vs {}", isa.name())),
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// ResNet-18's convolutions: 7x7/2 pad 3 (the stem), 3x3/1 and 3x3/2
    /// pad 1, 1x1/2 pad 0, with any channel counts (partial channel blocks
    /// included; past 64 inputs a 3x3 kernel row is cut into chunks of
    /// channels), sizes down to one pixel (row tiles and, for 3x3/1, flat
    /// tiles across rows), residual and ReLU on or off; the output's
    /// border stays zero.
    #[test]
    fn the_fast_convolution_is_candles(
        (kernel, stride, padding) in prop::sample::select(vec![(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0), (1, 1, 0), (3, 1, 0)]),
        inputs in 1usize..150,
        outputs in 1usize..70,
        height in 1usize..24,
        width in 1usize..33,
        residual in any::<bool>(),
        relu in any::<bool>(),
        seed in any::<u64>(),
    ) {
        prop_assume!(height + 2 * padding >= kernel && width + 2 * padding >= kernel);
        let case = Case { inputs, outputs, kernel, stride, padding, height, width, residual, relu, seed };
        // f32 sums of up to 7 * 7 * 150 terms in another order.
        let checked = compare_everywhere(
            &case,
            |largest| 1e-5 * (1.0 + largest) * (kernel * kernel * inputs) as f32,
            &format!("{kernel}x{kernel}/{stride} pad {padding}, {inputs} -> {outputs}, {height}x{width}"),
        );
        prop_assert!(checked.is_ok(), "{}", checked.unwrap_err());
    }
}

#[test]
fn full_width_layers_agree_with_candle() {
    // The shapes of torchvision's ResNet-18 at 224x224, one conv per stage.
    for (inputs, outputs, kernel, stride, padding, size) in [
        (3, 64, 7, 2, 3, 224),
        (64, 64, 3, 1, 1, 56),
        (64, 128, 3, 2, 1, 56),
        (128, 256, 1, 2, 0, 28),
        (512, 512, 3, 1, 1, 7),
    ] {
        let case = Case {
            inputs,
            outputs,
            kernel,
            stride,
            padding,
            height: size,
            width: size,
            residual: true,
            relu: true,
            seed: 11,
        };
        compare_everywhere(
            &case,
            |largest| 1e-4 * (1.0 + largest),
            &format!("{inputs} -> {outputs} {kernel}x{kernel}/{stride}"),
        )
        .unwrap();
    }
}

#[test]
fn the_fast_network_gives_candles_logits() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (weights, size) in [
        (dir.join("tests/data/resnet/model.safetensors"), 64usize),
        (
            dir.join("../../models/sim-terrain-resnet18.safetensors"),
            96,
        ),
        (
            dir.join("../../models/sim-terrain-resnet18.safetensors"),
            67,
        ),
        // The stem's output 33 rows high (an odd height: the fused pool's
        // last band reads a padding row) and 7 wide (not cut by rows: the
        // stem and the pool run apart).
        (
            dir.join("../../models/sim-terrain-resnet18.safetensors"),
            65,
        ),
        (
            dir.join("../../models/sim-terrain-resnet18.safetensors"),
            13,
        ),
    ] {
        let load = || {
            ResNet18::load(
                exohal_candle::weights::Weights::load(&weights).unwrap(),
                &Device::Cpu,
            )
            .unwrap()
        };
        let net = load();
        let variants = isa::variants();
        let mut fast: Vec<FastResNet18> = variants
            .iter()
            .map(|&isa| FastResNet18::from_net(&net, isa).unwrap())
            .collect();
        for seed in 0..3u64 {
            let x: Vec<f32> = (0..3 * size * size).map(|i| value(seed, i) * 2.0).collect();
            let x = Tensor::from_vec(x, (1, 3, size, size), &Device::Cpu).unwrap();
            let want = net.forward(&x).unwrap().flatten_all().unwrap();
            let mut portable: Option<Vec<f32>> = None;
            for (isa, fast) in variants.iter().zip(&mut fast) {
                let got = fast.forward(&x).unwrap().flatten_all().unwrap();
                let diff = (&want - &got)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max(0)
                    .unwrap()
                    .to_dtype(DType::F32)
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                assert!(
                    diff < 1e-4,
                    "{} at {size} on {}: logits off by {diff}",
                    weights.display(),
                    isa.name()
                );
                let got = got.to_vec1::<f32>().unwrap();
                match &portable {
                    None => portable = Some(got),
                    Some(p) => assert!(
                        p.iter().zip(&got).all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{} at {size}: {} gives {got:?}, portable {p:?}",
                        weights.display(),
                        isa.name()
                    ),
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// The stem with its max pool fused (`run_pooled`) gives what the two
    /// give apart, bit for bit: every band and channel block, partial
    /// blocks, odd and even heights and widths, and inputs whose rows
    /// cannot be cut into bands (run_pooled then declines).
    #[test]
    fn the_fused_pool_is_the_convolution_then_the_pool(
        inputs in 1usize..8,
        outputs in 1usize..70,
        (kernel, stride, padding) in prop_oneof![Just((7usize, 2usize, 3usize)), Just((3, 1, 1)), Just((3, 2, 1))],
        height in 1usize..60,
        width in 1usize..60,
        lines in prop_oneof![Just(1usize), Just(2), Just(4)],
        seed in 0u64..1000,
    ) {
        for isa in isa::variants() {
            fused_pool_case(isa, (inputs, outputs), (kernel, stride, padding), (height, width), lines, seed);
        }
    }
}

/// One case of the fused-pool property on `isa`.
fn fused_pool_case(
    isa: Isa,
    (inputs, outputs): (usize, usize),
    (kernel, stride, padding): (usize, usize, usize),
    (height, width): (usize, usize),
    lines: usize,
    seed: u64,
) {
    {
        let workers = Workers::per_core();
        let n_w = outputs * inputs * kernel * kernel;
        let weight: Vec<f32> = (0..n_w).map(|i| value(seed, i) * 0.3).collect();
        let bias: Vec<f32> = (0..outputs).map(|i| value(seed + 1, i) * 0.5).collect();
        let conv = PackedConv::pack_with_lines(
            &weight,
            &bias,
            (inputs, outputs, kernel),
            (stride, padding),
            isa,
            lines,
        )
        .unwrap();
        let x = activation(height, width, inputs, padding, |y, x, c| {
            value(seed + 2, (y * width + x) * inputs + c)
        });
        let mut stem = conv.output_for(&x, 1);
        conv.run(&workers, &x, &mut stem, None, true);
        let (sh, sw, _) = stem.shape();
        let mut want = activation((sh - 1) / 2 + 1, (sw - 1) / 2 + 1, outputs, 1, |_, _, _| {
            0.0
        });
        max_pool(&workers, &stem, &mut want);
        let mut got = activation((sh - 1) / 2 + 1, (sw - 1) / 2 + 1, outputs, 1, |_, _, _| {
            -1.0
        });
        let mut bands = conv.pool_bands(&x, &workers);
        // Twice: a band buffer reused must not carry one frame into the next.
        for _ in 0..2 {
            let ran = conv.run_pooled(&workers, &x, &mut bands, &mut got);
            assert_eq!(ran, conv.pools_fused(&x));
            if !ran {
                return;
            }
        }
        assert_same_bits(&want, &got, &format!("the fused pool on {}", isa.name()));
        assert!(got.border_is_zero());
    }
}

#[test]
fn winograd_is_candles_convolution() {
    use exohal_candle::fast::winograd::{WinogradConv, WinogradTile};
    let workers = Workers::per_core();
    let dev = Device::Cpu;
    for (inputs, outputs, height, width, residual, seed) in [
        (3usize, 5usize, 1usize, 1usize, false, 1u64),
        (8, 16, 7, 9, true, 2),
        (16, 40, 12, 13, true, 3),
        (64, 64, 56, 56, true, 4),
        (128, 128, 25, 25, false, 5),
        (5, 33, 30, 3, true, 6),
        (256, 256, 14, 14, true, 7),
        (512, 512, 7, 7, true, 8),
        (40, 70, 13, 11, true, 9),
    ] {
        let weight: Vec<f32> = (0..outputs * inputs * 9)
            .map(|i| value(seed, i) * 0.2)
            .collect();
        let bias: Vec<f32> = (0..outputs).map(|i| value(seed + 1, i)).collect();
        let x: Vec<f32> = (0..inputs * height * width)
            .map(|i| value(seed + 2, i))
            .collect();
        let res: Vec<f32> = (0..outputs * height * width)
            .map(|i| value(seed + 3, i))
            .collect();
        let conv = Conv2d::new(
            Tensor::from_vec(weight.clone(), (outputs, inputs, 3, 3), &dev).unwrap(),
            Some(Tensor::from_vec(bias.clone(), outputs, &dev).unwrap()),
            Conv2dConfig {
                padding: 1,
                stride: 1,
                dilation: 1,
                groups: 1,
                ..Default::default()
            },
        );
        let xt = Tensor::from_vec(x.clone(), (1, inputs, height, width), &dev).unwrap();
        let mut reference = conv.forward(&xt).unwrap();
        if residual {
            reference = (reference
                + Tensor::from_vec(res.clone(), (1, outputs, height, width), &dev).unwrap())
            .unwrap();
        }
        let reference = reference
            .relu()
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let input = activation(height, width, inputs, 1, |y, x_, c| {
            x[(c * height + y) * width + x_]
        });
        let r = activation(height, width, outputs, 1, |y, x_, c| {
            res[(c * height + y) * width + x_]
        });
        // Both tiles, every variant, both ways of splitting the work, each
        // run twice (scratch reused).
        for tile in [WinogradTile::F2, WinogradTile::F4] {
            let mut portable: Option<Activation> = None;
            for (isa, by_blocks) in isa::variants()
                .into_iter()
                .flat_map(|isa| [(isa, false), (isa, true)])
            {
                let wino = WinogradConv::with_tile(&weight, &bias, (inputs, outputs), isa, tile)
                    .unwrap()
                    .for_workers(&workers);
                let mut out = activation(height, width, outputs, 1, |_, _, _| -7.0);
                for _ in 0..2 {
                    let residual = residual.then_some(&r);
                    if by_blocks {
                        wino.run_by_blocks(&workers, &input, &mut out, residual, true);
                    } else {
                        wino.run_by_tiles(&workers, &input, &mut out, residual, true);
                    }
                }
                assert!(out.border_is_zero(), "Winograd wrote into the border");
                let mut worst = 0.0f32;
                for c in 0..outputs {
                    for y in 0..height {
                        for x_ in 0..width {
                            worst = worst.max(
                                (out.get(y, x_, c) - reference[(c * height + y) * width + x_])
                                    .abs(),
                            );
                        }
                    }
                }
                // F(4x4, 3x3)'s transforms scale by up to 8 and 1/24: its
                // rounding is a few times F(2x2, 3x3)'s, relative to the
                // output's magnitude.
                let largest = reference.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                let tolerance = match tile {
                    WinogradTile::F2 => 1e-4,
                    WinogradTile::F4 => 2e-5 * (1.0 + largest),
                };
                assert!(
                    worst < tolerance,
                    "{tile:?} {inputs} -> {outputs} at {height}x{width} on {} (by blocks: {by_blocks}): off by {worst} (largest {largest})",
                    isa.name()
                );
                match &portable {
                    None => portable = Some(out),
                    Some(p) => assert_same_bits(
                        p,
                        &out,
                        &format!(
                            "Winograd {tile:?} {inputs} -> {outputs} at {height}x{width}, portable vs {} (by blocks: {by_blocks})",
                            isa.name()
                        ),
                    ),
                }
            }
        }
    }
}

#[test]
fn every_block_shape_computes_the_same_convolution() {
    // The shapes examples/kernel_shapes.rs compares: blocks of 16, 32 and
    // 64 channels per call, on maps wide, flat-tiled and stacked (and
    // inputs past one chunk of channels), on every variant: all the same,
    // bit for bit.
    let workers = Workers::per_core();
    for (inputs, outputs, side) in [
        (20usize, 70usize, 9usize),
        (9, 64, 3),
        (33, 48, 16),
        (64, 64, 1),
        (150, 40, 5),
    ] {
        let weight: Vec<f32> = (0..outputs * inputs * 9)
            .map(|i| value(9, i) * 0.2)
            .collect();
        let bias: Vec<f32> = (0..outputs).map(|i| value(10, i)).collect();
        let input = activation(side, side, inputs, 1, |y, x, c| {
            value(11, (y * side + x) * inputs + c)
        });
        let shapes: Vec<(Isa, usize)> = isa::variants()
            .into_iter()
            .flat_map(|isa| [1usize, 2, 4].map(|lines| (isa, lines)))
            .collect();
        let outs: Vec<_> = shapes
            .iter()
            .map(|&(isa, lines)| {
                let conv = PackedConv::pack_with_lines(
                    &weight,
                    &bias,
                    (inputs, outputs, 3),
                    (1, 1),
                    isa,
                    lines,
                )
                .unwrap();
                let mut out = conv.output_for(&input, 1);
                conv.run(&workers, &input, &mut out, None, true);
                assert!(out.border_is_zero());
                out
            })
            .collect();
        // Every block width on every variant: the same arithmetic (the
        // reduction's chunks do not depend on the block), the same bits.
        for ((isa, lines), out) in shapes.iter().zip(&outs).skip(1) {
            let what = format!(
                "{inputs} -> {outputs} at {side}: portable by 16 vs {} by {}",
                isa.name(),
                lines * 16
            );
            assert_same_bits(&outs[0], out, &what);
        }
    }
}
