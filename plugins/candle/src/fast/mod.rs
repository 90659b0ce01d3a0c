//! The fast CPU path of the ResNet-18: the same network as [`ResNet18`]
//! (batch norm already folded at its load), run by a small direct
//! convolution beside candle instead of candle's `conv2d`.
//!
//! * **Weights are packed once**, when the network is built: per block of
//!   32 output channels (16 where a layer has no more), 64-byte aligned, in
//!   the order the kernel reads them: kernel row by kernel row, and within
//!   a row each chunk of input channels (`chunk_shape`: a chunk's weights
//!   fill about half of L1) as one contiguous stretch.
//! * **Activations are NHWC with a zero border** of one pixel (three for
//!   the stem's input), so a kernel row of one output pixel is a contiguous
//!   run of `kernel * inputs` values and no convolution pads or copies.
//! * **The kernel** ([`kernels`]) holds a tile of output pixels by one
//!   block of channels in accumulator registers: on AVX-512 14 pixels by
//!   32 channels in 28 `zmm`, per step the weights loaded once and each
//!   pixel's input broadcast (28 fused multiply-adds for 16 loads); on
//!   AVX2 6 pixels by 16 channels in 12 `ymm`, the weights in two (12
//!   for 8 loads; MLAS's 3 pixels by 32 channels ran slower here). Direct,
//!   or implicit-GEMM, convolution: no im2col. A chunk of the
//!   reduction runs over several tiles while its weights stay in L1,
//!   partial sums in the output; meanwhile the next chunk's weights are
//!   prefetched into L2, two cache lines per pass of the inner loop, so
//!   they stream at the rate they are used (stage 4 at 224x224 went from
//!   about 168 to 205 GFLOP/s a layer). Bias, ReLU and the residual add
//!   happen on the accumulators before the last store.
//! * **Tiles**: along a row in near-equal parts; for a 3x3/1 layer whose
//!   rows do not fill whole tiles, runs across rows of the padded grid
//!   (the border columns computed and not stored); for maps narrower than
//!   half a tile (7x7), whole rows stacked into a tile.
//! * **Winograd F(4x4, 3x3)** ([`winograd`]) for the 3x3/1 layers on
//!   maps of 11x11 and up: 4 times fewer multiply-adds, the products on
//!   the same kernel (F(2x2, 3x3), 2.25 times fewer, ran 1.1-1.5 times
//!   slower on every map where either pays).
//! * **Fusions**: the stem's convolution and its max pool run by bands of
//!   rows into a per-core buffer ([`PackedConv::run_pooled`]: the stem's
//!   10 MB output at 400x400 is never written), and a downsampling
//!   block's conv1 and 1x1 shortcut share work items
//!   ([`PackedConv::run_with`]: the shortcut reads rows conv1 just read).
//! * **Every core** ([`Workers`]: the calling thread and a helper per other
//!   core, items handed to whichever is free): a convolution whose input
//!   outweighs its weights is cut by output rows (each item reads all
//!   weights), else by channel blocks too (each reads its blocks' weights;
//!   with blocks enough, each block is one item over all rows, read once,
//!   and the last blocks go in halves so no core idles long at the end).
//! * **No allocation in steady state**: every activation and scratch
//!   buffer is made on the first frame of an input size and reused.
//!
//! The code is split along its seams: [`buffers`] (aligned storage,
//! activations), [`conv`] (packing, planning, tiling: no instruction of any
//! ISA), [`kernels`] (the tile, the pool row and the Winograd transforms,
//! written once over [`crate::simd::Simd`] and compiled per ISA) and this
//! module, the network. The ISA is chosen once, when the network is built
//! ([`FastResNet18::from_net`] takes an [`Isa`]: AVX-512F, AVX2 with FMA,
//! or the portable variant the tests run everywhere), and every packed
//! convolution carries it. Summation order differs from candle's and
//! PyTorch's, so outputs agree to rounding (the golden test holds both
//! within 1e-4; `tests/fast_conv.rs` checks each convolution against
//! candle's `conv2d`); between the ISA variants the order is the same, and
//! so are the outputs, bit for bit.
//!
//! Why not candle's `CustomOp`: an op's `cpu_fwd` returns a fresh storage
//! per call and sees NCHW tensors, so activations could be neither reused
//! nor kept NHWC between layers. Tensors stay candle tensors at the edges
//! ([`FastResNet18::forward`]).

pub mod buffers;
pub mod conv;
pub(crate) mod kernels;
pub mod winograd;

pub(crate) use buffers::SharedMut;
pub use buffers::{Activation, PoolBands};
pub use conv::{PackedConv, max_pool};

use crate::error::PackError;
use crate::resnet::ResNet18;
use crate::simd::Isa;
use crate::workers::Workers;
use candle_core::{Device, Tensor};
use winograd::{WinogradConv, WinogradTile};

/// torchvision's names of the eight blocks.
const BLOCK_NAMES: [&str; 8] = [
    "layer1.0", "layer1.1", "layer2.0", "layer2.1", "layer3.0", "layer3.1", "layer4.0", "layer4.1",
];

/// A basic block, packed.
struct FastBlock {
    conv1: PackedConv,
    conv2: PackedConv,
    downsample: Option<PackedConv>,
    /// The 3x3/1 convolutions by F(4x4, 3x3), for the stages where it
    /// pays ([`WinogradConv::pays`]).
    conv1_winograd: Option<WinogradConv>,
    conv2_winograd: Option<WinogradConv>,
}

impl FastBlock {
    /// conv1 or conv2, whichever way pays at this size.
    fn conv(
        direct: &PackedConv,
        winograd: Option<&WinogradConv>,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
    ) {
        match winograd {
            Some(w) if w.pays(out.height, out.width) => w.run(workers, input, out, residual, true),
            _ => direct.run(workers, input, out, residual, true),
        }
    }
}

/// The buffers of one input size.
struct Workspace {
    height: usize,
    width: usize,
    input: Activation,
    /// The stem's output, where its max pool does not run fused
    /// ([`PackedConv::run_pooled`]); else the bands that does.
    stem: Result<PoolBands, Activation>,
    pool: Activation,
    /// Per block: after conv1, the shortcut (when downsampled), the output.
    blocks: Vec<(Activation, Option<Activation>, Activation)>,
    pooled: Vec<f32>,
    logits: Vec<f32>,
}

/// The ResNet-18 on the fast CPU path.
pub struct FastResNet18 {
    stem: PackedConv,
    blocks: Vec<FastBlock>,
    /// `[classes][features]`.
    fc_weight: Vec<f32>,
    fc_bias: Vec<f32>,
    workspace: Option<Workspace>,
    workers: Workers,
    isa: Isa,
}

impl FastResNet18 {
    /// Packs `net` (on the CPU) for `isa`'s kernels. Err names what could
    /// not be packed.
    pub fn from_net(net: &ResNet18, isa: Isa) -> Result<Self, PackError> {
        if !matches!(net.device(), Device::Cpu) {
            return Err(PackError::Unsupported(
                "the fast path runs on the CPU".into(),
            ));
        }
        let (stem, blocks, fc) = net.layers();
        let workers = Workers::per_core();
        let blocks = blocks
            .iter()
            .map(|(conv1, conv2, downsample)| {
                Ok(FastBlock {
                    conv1: PackedConv::from_candle(conv1, isa)?,
                    conv2: PackedConv::from_candle(conv2, isa)?,
                    downsample: downsample
                        .map(|d| PackedConv::from_candle(d, isa))
                        .transpose()?,
                    // F(4x4, 3x3) beats F(2x2, 3x3) on every map where
                    // Winograd pays (examples/winograd_vs_direct.rs).
                    conv1_winograd: WinogradConv::from_candle(
                        conv1,
                        &workers,
                        isa,
                        WinogradTile::F4,
                    )?,
                    conv2_winograd: WinogradConv::from_candle(
                        conv2,
                        &workers,
                        isa,
                        WinogradTile::F4,
                    )?,
                })
            })
            .collect::<Result<Vec<_>, PackError>>()?;
        let fc_weight = fc.weight().flatten_all().and_then(|w| w.to_vec1::<f32>())?;
        let fc_bias = match fc.bias() {
            Some(b) => b.to_vec1::<f32>()?,
            None => vec![0.0; net.classes()],
        };
        Ok(Self {
            stem: PackedConv::from_candle(stem, isa)?,
            blocks,
            fc_weight,
            fc_bias,
            workspace: None,
            workers,
            isa,
        })
    }

    /// The kernels it runs on.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Number of outputs.
    pub fn classes(&self) -> usize {
        self.fc_bias.len()
    }

    fn workspace(&mut self, height: usize, width: usize) -> &mut Workspace {
        let fits = self
            .workspace
            .as_ref()
            .is_some_and(|w| (w.height, w.width) == (height, width));
        if !fits {
            let input = Activation::new(height, width, 3, self.stem.padding);
            let (sh, sw) = self.stem.output_size(height, width);
            let (ph, pw) = ((sh - 1) / 2 + 1, (sw - 1) / 2 + 1);
            let pool = Activation::new(ph, pw, self.stem.outputs(), 1);
            let stem = if self.stem.pools_fused(&input) {
                Ok(self.stem.pool_bands(&input, &self.workers))
            } else {
                Err(self.stem.output_for(&input, 1))
            };
            let mut blocks = Vec::with_capacity(self.blocks.len());
            let mut previous = (ph, pw, self.stem.outputs());
            for block in &self.blocks {
                let x = Activation::new(previous.0, previous.1, previous.2, 1);
                let mid = block.conv1.output_for(&x, 1);
                let shortcut = block.downsample.as_ref().map(|d| d.output_for(&x, 1));
                let out = block.conv2.output_for(&mid, 1);
                previous = out.shape();
                blocks.push((mid, shortcut, out));
            }
            self.workspace = Some(Workspace {
                height,
                width,
                input,
                stem,
                pool,
                blocks,
                pooled: vec![0.0; previous.2],
                logits: vec![0.0; self.classes()],
            });
        }
        self.workspace
            .as_mut()
            .unwrap_or_else(|| unreachable!("the workspace was just made"))
    }

    /// The input buffer for a `height` x `width` picture, for
    /// [`Self::logits_of_input`]: NHWC, write the interior.
    pub fn input_mut(&mut self, height: usize, width: usize) -> InputWriter<'_> {
        InputWriter(&mut self.workspace(height, width).input)
    }

    /// The logits of what [`Self::input_mut`] wrote last.
    pub fn logits_of_input(&mut self) -> &[f32] {
        self.logits_timed(|_, _| {})
    }

    /// [`Self::logits_of_input`], calling `after(name, multiply_adds)` as
    /// each stage ends (the stem's convolution, the max pool, each
    /// convolution of each block as [`Self::layers`] names it, the head):
    /// what the per-layer benchmark times.
    pub fn logits_timed(&mut self, mut after: impl FnMut(&str, usize)) -> &[f32] {
        let Some(ws) = self.workspace.as_mut() else {
            return &[];
        };
        let pixels = |a: &Activation| a.height * a.width;
        let (sh, sw) = self.stem.output_size(ws.input.height, ws.input.width);
        let stem_macs = self.stem.macs_per_pixel() * sh * sw;
        match &mut ws.stem {
            Ok(bands) => {
                // Fused: the pool's time counts in conv1's.
                let ran = self
                    .stem
                    .run_pooled(&self.workers, &ws.input, bands, &mut ws.pool);
                debug_assert!(ran, "the stem's bands were made for this input");
                after("conv1", stem_macs);
            }
            Err(stem) => {
                self.stem.run(&self.workers, &ws.input, stem, None, true);
                after("conv1", stem_macs);
                max_pool(&self.workers, stem, &mut ws.pool);
            }
        }
        after("maxpool", 0);
        let mut x = &ws.pool;
        for (i, (block, (mid, shortcut, out))) in
            self.blocks.iter().zip(ws.blocks.iter_mut()).enumerate()
        {
            let name = BLOCK_NAMES.get(i).copied().unwrap_or("layer");
            let w = &self.workers;
            let residual = match (&block.downsample, shortcut.as_mut()) {
                (Some(d), Some(s)) => {
                    // conv1 (strided, so never Winograd) and the 1x1
                    // shortcut in one pass over the input: the shortcut's
                    // time counts in conv1's.
                    block.conv1.run_with(d, w, x, mid, s);
                    after(name, block.conv1.macs_per_pixel() * pixels(mid));
                    after(name, d.macs_per_pixel() * pixels(s));
                    &*s
                }
                _ => {
                    FastBlock::conv(&block.conv1, block.conv1_winograd.as_ref(), w, x, mid, None);
                    after(name, block.conv1.macs_per_pixel() * pixels(mid));
                    x
                }
            };
            FastBlock::conv(
                &block.conv2,
                block.conv2_winograd.as_ref(),
                w,
                mid,
                out,
                Some(residual),
            );
            after(name, block.conv2.macs_per_pixel() * pixels(out));
            x = out;
        }
        // Global average pool, then the head.
        let (h, w, c) = x.shape();
        ws.pooled.fill(0.0);
        let data = x.data.as_slice();
        for y in 0..h {
            let start = x.index(y + x.pad, x.pad);
            for px in data[start..start + w * c].chunks_exact(c) {
                for (s, v) in ws.pooled.iter_mut().zip(px) {
                    *s += v;
                }
            }
        }
        let n = (h * w) as f32;
        for s in &mut ws.pooled {
            *s /= n;
        }
        for (k, logit) in ws.logits.iter_mut().enumerate() {
            let row = &self.fc_weight[k * c..(k + 1) * c];
            *logit = self.fc_bias[k] + row.iter().zip(&ws.pooled).map(|(a, b)| a * b).sum::<f32>();
        }
        after("head", self.fc_weight.len());
        &ws.logits
    }

    /// Logits for an NCHW batch-1 input tensor, as [`ResNet18::forward`].
    pub fn forward(&mut self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (_, _, h, w) = x.dims4()?;
        let pad = self.stem.padding;
        let input = Activation::from_nchw(x, pad)?;
        self.workspace(h, w).input = input;
        let logits = self.logits_of_input().to_vec();
        let n = logits.len();
        Tensor::from_vec(logits, (1, n), &Device::Cpu)
    }

    /// The packed convolutions in order, named as torchvision names them
    /// (for tests and the per-layer benchmark).
    pub fn layers(&self) -> Vec<(String, &PackedConv)> {
        let mut layers = vec![("conv1".to_string(), &self.stem)];
        for (i, b) in self.blocks.iter().enumerate() {
            let name = format!("layer{}.{}", i / 2 + 1, i % 2);
            layers.push((format!("{name}.conv1"), &b.conv1));
            layers.push((format!("{name}.conv2"), &b.conv2));
            if let Some(d) = &b.downsample {
                layers.push((format!("{name}.downsample"), d));
            }
        }
        layers
    }
}

/// Writes a picture into the network's input buffer.
pub struct InputWriter<'a>(&'a mut Activation);

impl InputWriter<'_> {
    /// Sets every interior value to `value(y, x, channel)`.
    pub fn fill(&mut self, value: impl Fn(usize, usize, usize) -> f32) {
        self.0.fill(value);
    }

    /// The interior, row by row: row `y` is `width * 3` values, RGB per
    /// pixel.
    pub fn rows(&mut self) -> impl Iterator<Item = &mut [f32]> {
        let (h, w, c, pad) = (self.0.height, self.0.width, self.0.channels, self.0.pad);
        let row_len = self.0.row_len();
        self.0
            .data
            .as_mut_slice()
            .chunks_exact_mut(row_len)
            .skip(pad)
            .take(h)
            .map(move |row| &mut row[pad * c..(pad + w) * c])
    }
}

/// An activation for tests and benchmarks: `value(y, x, c)` inside a zero
/// border of `pad`.
pub fn activation(
    height: usize,
    width: usize,
    channels: usize,
    pad: usize,
    value: impl Fn(usize, usize, usize) -> f32,
) -> Activation {
    let mut a = Activation::new(height, width, channels, pad);
    a.fill(value);
    a
}
