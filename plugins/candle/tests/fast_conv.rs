//! The fast CPU path against candle's reference: each packed convolution
//! against `candle_nn::Conv2d` (candle's `conv2d`) on random shapes, and the
//! whole network against [`ResNet18::forward`].
//!
//! The kernel needs AVX-512F; on a CPU without it these tests say they were
//! skipped (the plugin then runs candle's path, which the golden test
//! checks).

use candle_core::{DType, Device, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Module};
use exohal_candle::fast::{PackedConv, activation, max_pool};
use exohal_candle::workers::Workers;
use exohal_candle::{FastResNet18, ResNet18};
use proptest::prelude::*;

fn skipped() -> bool {
    if FastResNet18::cpu_supported() {
        return false;
    }
    eprintln!("SKIPPED: this CPU has no AVX-512F, so the fast path is not used here");
    true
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

/// Largest difference between the fast convolution and candle's, and the
/// largest magnitude of candle's output.
fn compare(c: &Case) -> (f32, f32) {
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
    (worst, largest)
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
        if skipped() {
            return Ok(());
        }
        let case = Case { inputs, outputs, kernel, stride, padding, height, width, residual, relu, seed };
        let (worst, largest) = compare(&case);
        // f32 sums of up to 7 * 7 * 40 terms in another order.
        prop_assert!(worst <= 1e-5 * (1.0 + largest) * (kernel * kernel * inputs) as f32,
            "{kernel}x{kernel}/{stride} pad {padding}, {inputs} -> {outputs}, {height}x{width}: off by {worst} (largest {largest})");
    }
}

#[test]
fn full_width_layers_agree_with_candle() {
    if skipped() {
        return;
    }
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
        let (worst, largest) = compare(&case);
        assert!(
            worst <= 1e-4 * (1.0 + largest),
            "{inputs} -> {outputs} {kernel}x{kernel}/{stride}: off by {worst} (largest {largest})"
        );
    }
}

#[test]
fn the_fast_network_gives_candles_logits() {
    if skipped() {
        return;
    }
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
        let mut fast = FastResNet18::from_net(&net).unwrap();
        for seed in 0..3u64 {
            let x: Vec<f32> = (0..3 * size * size).map(|i| value(seed, i) * 2.0).collect();
            let x = Tensor::from_vec(x, (1, 3, size, size), &Device::Cpu).unwrap();
            let want = net.forward(&x).unwrap().flatten_all().unwrap();
            let got = fast.forward(&x).unwrap().flatten_all().unwrap();
            let diff = (want - got)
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
                "{} at {size}: logits off by {diff}",
                weights.display()
            );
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
        regs in prop_oneof![Just(1usize), Just(2), Just(4)],
        seed in 0u64..1000,
    ) {
        if skipped() {
            return Ok(());
        }
        let workers = Workers::per_core();
        let n_w = outputs * inputs * kernel * kernel;
        let weight: Vec<f32> = (0..n_w).map(|i| value(seed, i) * 0.3).collect();
        let bias: Vec<f32> = (0..outputs).map(|i| value(seed + 1, i) * 0.5).collect();
        let conv = PackedConv::pack_with_registers(
            &weight,
            &bias,
            (inputs, outputs, kernel),
            (stride, padding),
            regs,
        )
        .unwrap();
        let x = activation(height, width, inputs, padding, |y, x, c| {
            value(seed + 2, (y * width + x) * inputs + c)
        });
        let mut stem = conv.output_for(&x, 1);
        conv.run(&workers, &x, &mut stem, None, true);
        let (sh, sw, _) = stem.shape();
        let mut want = activation((sh - 1) / 2 + 1, (sw - 1) / 2 + 1, outputs, 1, |_, _, _| 0.0);
        max_pool(&workers, &stem, &mut want);
        let mut got = activation((sh - 1) / 2 + 1, (sw - 1) / 2 + 1, outputs, 1, |_, _, _| -1.0);
        let mut bands = conv.pool_bands(&x, &workers);
        // Twice: a band buffer reused must not carry one frame into the next.
        for _ in 0..2 {
            let ran = conv.run_pooled(&workers, &x, &mut bands, &mut got);
            prop_assert_eq!(ran, conv.pools_fused(&x));
            if !ran {
                return Ok(());
            }
        }
        let (ph, pw, _) = want.shape();
        for y in 0..ph {
            for xx in 0..pw {
                for c in 0..outputs {
                    prop_assert_eq!(got.get(y, xx, c), want.get(y, xx, c), "pool ({}, {}, {})", y, xx, c);
                }
            }
        }
        prop_assert!(got.border_is_zero());
    }
}

#[test]
fn winograd_is_candles_convolution() {
    if skipped() {
        return;
    }
    use exohal_candle::winograd::WinogradConv;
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
        let wino = WinogradConv::new(&weight, &bias, inputs, outputs)
            .unwrap()
            .for_workers(&workers);
        let input = activation(height, width, inputs, 1, |y, x_, c| {
            x[(c * height + y) * width + x_]
        });
        let r = activation(height, width, outputs, 1, |y, x_, c| {
            res[(c * height + y) * width + x_]
        });
        // Both ways of splitting the work, each run twice (scratch reused).
        for by_blocks in [false, true] {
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
                            (out.get(y, x_, c) - reference[(c * height + y) * width + x_]).abs(),
                        );
                    }
                }
            }
            assert!(
                worst < 1e-4,
                "{inputs} -> {outputs} at {height}x{width} (by blocks: {by_blocks}): off by {worst}"
            );
        }
    }
}

#[test]
fn every_register_shape_computes_the_same_convolution() {
    if skipped() {
        return;
    }
    // The shapes examples/kernel_shapes.rs compares: 1, 2 and 4 registers
    // of channels per call, on maps wide, flat-tiled and stacked.
    let workers = Workers::per_core();
    for (inputs, outputs, side) in [
        (20usize, 70usize, 9usize),
        (9, 64, 3),
        (33, 48, 16),
        (64, 64, 1),
    ] {
        let weight: Vec<f32> = (0..outputs * inputs * 9)
            .map(|i| value(9, i) * 0.2)
            .collect();
        let bias: Vec<f32> = (0..outputs).map(|i| value(10, i)).collect();
        let input = activation(side, side, inputs, 1, |y, x, c| {
            value(11, (y * side + x) * inputs + c)
        });
        let outs: Vec<_> = [1usize, 2, 4]
            .iter()
            .map(|&r| {
                let conv = PackedConv::pack_with_registers(
                    &weight,
                    &bias,
                    (inputs, outputs, 3),
                    (1, 1),
                    r,
                )
                .unwrap();
                let mut out = conv.output_for(&input, 1);
                conv.run(&workers, &input, &mut out, None, true);
                assert!(out.border_is_zero());
                out
            })
            .collect();
        for c in 0..outputs {
            for y in 0..side {
                for x in 0..side {
                    let a = outs[0].get(y, x, c);
                    for o in &outs[1..] {
                        assert!(
                            (o.get(y, x, c) - a).abs() < 1e-5,
                            "{inputs} -> {outputs} at {side}: {a} vs {}",
                            o.get(y, x, c)
                        );
                    }
                }
            }
        }
    }
}
