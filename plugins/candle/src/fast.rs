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
//! * **The kernel** computes up to 14 output pixels by 32 channels in 28
//!   accumulator registers: per step it loads the weights once and
//!   broadcasts each pixel's input, 28 fused multiply-adds for 16 loads
//!   (direct, or implicit-GEMM, convolution: no im2col). A chunk of the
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
//! * **Winograd F(2x2, 3x3)** ([`crate::winograd`]) for the 3x3/1 layers on
//!   maps of 11x11 and up: 2.25 times fewer multiply-adds, the products on
//!   the same kernel.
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
//! The kernel needs AVX-512F, detected at run time
//! ([`FastResNet18::cpu_supported`]); without it the plugin runs candle's
//! own path. Summation order differs from candle's and PyTorch's, so
//! outputs agree to rounding (the golden test holds both within 1e-4;
//! `tests/fast_conv.rs` checks each convolution against candle's `conv2d`).
//!
//! Why not candle's `CustomOp`: an op's `cpu_fwd` returns a fresh storage
//! per call and sees NCHW tensors, so activations could be neither reused
//! nor kept NHWC between layers. Tensors stay candle tensors at the edges
//! ([`FastResNet18::forward`]).

use crate::resnet::ResNet18;
use crate::winograd::WinogradConv;
use crate::workers::Workers;
use candle_core::{DType, Device, Tensor};

/// f32 per AVX-512 register.
const LANES: usize = 16;
/// Output pixels per kernel call: at two registers of channels, 28 of the
/// 32 registers hold accumulators, the rest a step's weights and one
/// broadcast input. (Layers of 16 channels or fewer use one register and
/// keep the 14 pixels.)
const MAX_PIXELS: usize = 14;

/// The reduction's chunks of a convolution: kernel rows and input
/// channels whose packed weights (one channel block's) fit in about half of
/// L1. Whole kernel rows when one fits, else one row and some channels.
fn chunk_shape(kernel: usize, inputs: usize, regs: usize) -> (usize, usize) {
    const CHUNK_BYTES: usize = 24 * 1024;
    let lane_bytes = regs * LANES * 4;
    let row_bytes = kernel * inputs * lane_bytes;
    if row_bytes <= CHUNK_BYTES {
        ((CHUNK_BYTES / row_bytes).clamp(1, kernel), inputs)
    } else {
        (1, (CHUNK_BYTES / (kernel * lane_bytes)).clamp(1, inputs))
    }
}

/// Output pixels per kernel call at `regs` registers of channels: 28
/// accumulators at two registers, 24 at four (with the four weight
/// registers and a broadcast, 29 of the 32; 7 pixels would spill).
const fn max_pixels(regs: usize) -> usize {
    if regs > 2 { 24 / regs } else { MAX_PIXELS }
}

/// One register's worth of f32, 64-byte aligned.
#[repr(C, align(64))]
#[derive(Clone, Copy, Default)]
struct Lane([f32; LANES]);

/// f32 storage aligned to 64 bytes.
struct Aligned {
    lanes: Vec<Lane>,
    len: usize,
}

impl Aligned {
    fn zeros(len: usize) -> Self {
        Self {
            lanes: vec![Lane::default(); len.div_ceil(LANES)],
            len,
        }
    }

    fn as_slice(&self) -> &[f32] {
        // SAFETY: `lanes` holds `len.div_ceil(LANES) * LANES >= len`
        // initialised f32, laid out contiguously (`repr(C)` array).
        unsafe { std::slice::from_raw_parts(self.lanes.as_ptr().cast(), self.len) }
    }

    fn as_mut_slice(&mut self) -> &mut [f32] {
        // SAFETY: as in `as_slice`, borrowed mutably.
        unsafe { std::slice::from_raw_parts_mut(self.lanes.as_mut_ptr().cast(), self.len) }
    }
}

/// An NHWC activation (batch 1) with a zero border of `pad` pixels.
pub struct Activation {
    pub(crate) height: usize,
    pub(crate) width: usize,
    pub(crate) channels: usize,
    pub(crate) pad: usize,
    data: Aligned,
}

impl Activation {
    pub(crate) fn new(height: usize, width: usize, channels: usize, pad: usize) -> Self {
        Self {
            height,
            width,
            channels,
            pad,
            data: Aligned::zeros((height + 2 * pad) * (width + 2 * pad) * channels),
        }
    }

    /// Index of channel 0 of pixel (`y`, `x`) in border coordinates (the
    /// first interior pixel is (`pad`, `pad`)).
    pub(crate) fn index(&self, y: usize, x: usize) -> usize {
        (y * (self.width + 2 * self.pad) + x) * self.channels
    }

    pub(crate) fn values(&self) -> &[f32] {
        self.data.as_slice()
    }

    pub(crate) fn values_ptr(&mut self) -> *mut f32 {
        self.data.lanes.as_mut_ptr().cast()
    }

    fn row_len(&self) -> usize {
        (self.width + 2 * self.pad) * self.channels
    }

    /// Height, width, channels.
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.height, self.width, self.channels)
    }

    /// The value at (`y`, `x`, `c`) of the interior.
    pub fn get(&self, y: usize, x: usize, c: usize) -> f32 {
        self.data.as_slice()[self.index(y + self.pad, x + self.pad) + c]
    }

    /// Whether every border value is still zero (the convolutions that read
    /// this activation count on it).
    pub fn border_is_zero(&self) -> bool {
        let (h, w, c, pad) = (self.height, self.width, self.channels, self.pad);
        let data = self.data.as_slice();
        (0..h + 2 * pad).all(|y| {
            (0..w + 2 * pad).all(|x| {
                let inside = (pad..pad + h).contains(&y) && (pad..pad + w).contains(&x);
                inside
                    || data[self.index(y, x)..self.index(y, x) + c]
                        .iter()
                        .all(|v| *v == 0.0)
            })
        })
    }

    /// An NCHW tensor of batch 1 as an activation with border `pad`.
    pub fn from_nchw(x: &Tensor, pad: usize) -> candle_core::Result<Self> {
        let (n, c, h, w) = x.dims4()?;
        if n != 1 {
            candle_core::bail!("the fast path runs batch 1, got a batch of {n}");
        }
        let values = x.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        let mut a = Self::new(h, w, c, pad);
        a.fill(|y, x, ch| values[(ch * h + y) * w + x]);
        Ok(a)
    }

    /// Sets every interior value to `value(y, x, c)`.
    fn fill(&mut self, value: impl Fn(usize, usize, usize) -> f32) {
        let (h, w, c, pad) = (self.height, self.width, self.channels, self.pad);
        for y in 0..h {
            let start = self.index(y + pad, pad);
            let row = &mut self.data.as_mut_slice()[start..start + w * c];
            for (x, px) in row.chunks_exact_mut(c).enumerate() {
                for (ch, v) in px.iter_mut().enumerate() {
                    *v = value(y, x, ch);
                }
            }
        }
    }
}

/// A convolution (batch norm folded) with its weights packed for the
/// kernel.
pub struct PackedConv {
    kernel: usize,
    stride: usize,
    padding: usize,
    inputs: usize,
    outputs: usize,
    /// Registers of output channels per block: 2 (32 channels), or 1 for
    /// layers of 16 or fewer.
    regs: usize,
    blocks: usize,
    /// `[block][kh][chunk of inputs][kw][input in the chunk][regs * 16]`
    /// (`chunk_shape`): what one reduction chunk reads is contiguous.
    weights: Aligned,
    /// `[block][regs * 16]`, zero past `outputs`.
    bias: Aligned,
}

impl PackedConv {
    /// Packs PyTorch-layout weights `[outputs][inputs][kernel][kernel]` and
    /// a bias of `outputs`.
    pub fn pack(
        weight: &[f32],
        bias: &[f32],
        (inputs, outputs, kernel): (usize, usize, usize),
        (stride, padding): (usize, usize),
    ) -> Result<Self, String> {
        let regs = if outputs > LANES { 2 } else { 1 };
        Self::pack_with_registers(
            weight,
            bias,
            (inputs, outputs, kernel),
            (stride, padding),
            regs,
        )
    }

    /// [`Self::pack`] with `regs` (1, 2 or 4) registers of output channels
    /// per kernel call, for comparing kernel shapes.
    #[doc(hidden)]
    pub fn pack_with_registers(
        weight: &[f32],
        bias: &[f32],
        (inputs, outputs, kernel): (usize, usize, usize),
        (stride, padding): (usize, usize),
        regs: usize,
    ) -> Result<Self, String> {
        if ![1, 2, 4].contains(&regs) {
            return Err(format!("{regs} registers per block: expected 1, 2 or 4"));
        }
        if weight.len() != outputs * inputs * kernel * kernel || bias.len() != outputs {
            return Err(format!(
                "packing a {kernel}x{kernel} convolution {inputs} -> {outputs}: {} weights and {} biases, expected {} and {outputs}",
                weight.len(),
                bias.len(),
                outputs * inputs * kernel * kernel
            ));
        }
        if kernel == 0 || stride == 0 || padding >= kernel.max(2) {
            return Err(format!(
                "packing a convolution: kernel {kernel}, stride {stride}, padding {padding} is not supported"
            ));
        }
        let block = regs * LANES;
        let blocks = outputs.div_ceil(block);
        let run = kernel * inputs;
        let (_, chunk) = chunk_shape(kernel, inputs, regs);
        let mut weights = Aligned::zeros(blocks * kernel * run * block);
        let w = weights.as_mut_slice();
        for b in 0..blocks {
            for kh in 0..kernel {
                for kw in 0..kernel {
                    for c in 0..inputs {
                        // Within kernel row kh, the chunks of input
                        // channels one after the other, each kernel column
                        // by column: one contiguous stretch per chunk.
                        let (c0, size) =
                            ((c / chunk) * chunk, chunk.min(inputs - (c / chunk) * chunk));
                        let j = c0 * kernel + kw * size + (c - c0);
                        for l in 0..block {
                            let o = b * block + l;
                            if o < outputs {
                                w[((b * kernel + kh) * run + j) * block + l] =
                                    weight[((o * inputs + c) * kernel + kh) * kernel + kw];
                            }
                        }
                    }
                }
            }
        }
        let mut packed_bias = Aligned::zeros(blocks * block);
        packed_bias.as_mut_slice()[..outputs].copy_from_slice(bias);
        Ok(Self {
            kernel,
            stride,
            padding,
            inputs,
            outputs,
            regs,
            blocks,
            weights,
            bias: packed_bias,
        })
    }

    /// Packs a candle convolution (a square kernel, any stride and padding
    /// below the kernel's size, dilation 1, groups 1).
    pub fn from_candle(conv: &candle_nn::Conv2d) -> Result<Self, String> {
        let e = |e: candle_core::Error| e.to_string();
        let cfg = conv.config();
        if cfg.dilation != 1 || cfg.groups != 1 {
            return Err(format!(
                "the fast path packs convolutions of dilation 1 and groups 1, got {} and {}",
                cfg.dilation, cfg.groups
            ));
        }
        let (outputs, inputs, kh, kw) = conv.weight().dims4().map_err(e)?;
        if kh != kw {
            return Err(format!("the fast path packs square kernels, got {kh}x{kw}"));
        }
        let weight = conv
            .weight()
            .to_dtype(DType::F32)
            .and_then(|w| w.flatten_all())
            .and_then(|w| w.to_vec1::<f32>())
            .map_err(e)?;
        let bias = match conv.bias() {
            Some(b) => b
                .to_dtype(DType::F32)
                .and_then(|b| b.to_vec1::<f32>())
                .map_err(e)?,
            None => vec![0.0; outputs],
        };
        Self::pack(
            &weight,
            &bias,
            (inputs, outputs, kh),
            (cfg.stride, cfg.padding),
        )
    }

    /// Output height and width for an input of `height` x `width`.
    pub fn output_size(&self, height: usize, width: usize) -> (usize, usize) {
        let out = |n: usize| (n + 2 * self.padding).saturating_sub(self.kernel) / self.stride + 1;
        (out(height), out(width))
    }

    /// Output channels.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// An activation this convolution can write for `input`, with a border
    /// of `pad`.
    pub fn output_for(&self, input: &Activation, pad: usize) -> Activation {
        let (h, w) = self.output_size(input.height, input.width);
        Activation::new(h, w, self.outputs, pad)
    }

    /// Multiply-adds per output pixel.
    pub fn macs_per_pixel(&self) -> usize {
        self.kernel * self.kernel * self.inputs * self.outputs
    }

    /// `out = relu?(conv(input) + bias + residual?)`, on every part of
    /// `workers`. `input` needs a border of at least `padding`; `out` (and
    /// `residual`) the output's shape.
    pub fn run(
        &self,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
        relu: bool,
    ) {
        if !self.accepts(input, out, residual) {
            return;
        }
        let plan = self.plan(workers, input, out, residual);
        workers.run_items(plan.items, &|_, item| {
            // SAFETY: the shapes were checked above; each item's units and
            // blocks are its own.
            unsafe { self.run_item(&plan, input, residual, relu, item) }
        });
    }

    /// [`Self::run`] of this convolution (no residual, ReLU) and of
    /// `second` (no ReLU) on the same input, item by item in one pass: a
    /// block's first convolution and its 1x1 shortcut cut their outputs
    /// alike, so the input rows item `i` of the second reads are the ones
    /// item `i` of the first has just brought into cache.
    pub fn run_with(
        &self,
        second: &PackedConv,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        second_out: &mut Activation,
    ) {
        if !self.accepts(input, out, None) || !second.accepts(input, second_out, None) {
            return;
        }
        let first_plan = self.plan(workers, input, out, None);
        let second_plan = second.plan(workers, input, second_out, None);
        let items = first_plan.items.max(second_plan.items);
        workers.run_items(items, &|_, item| {
            // SAFETY: the shapes were checked above; each item of each
            // convolution is its own, and the two write different buffers.
            unsafe {
                if item < first_plan.items {
                    self.run_item(&first_plan, input, None, true, item);
                }
                if item < second_plan.items {
                    second.run_item(&second_plan, input, None, false, item);
                }
            }
        });
    }

    /// How [`Self::run`] cuts its work into items.
    fn plan(
        &self,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
    ) -> Plan {
        let (ho, _) = self.output_size(input.height, input.width);
        let maxp = max_pixels(self.regs);
        let tiling = self.tiling(input, &Geometry::of(out), residual);
        let (units, group) = match tiling {
            // Rows per group: enough tiles that a chunk's weights, loaded
            // into L1 by the first tile, serve several.
            Tiling::Rows { tiles_per_row } => (ho, 8usize.div_ceil(tiles_per_row)),
            Tiling::Stacked { rows_per_tile } => (ho.div_ceil(rows_per_tile), 8),
            Tiling::Flat { pixels, .. } => (pixels.div_ceil(maxp), 8),
        };
        let target = Target {
            out: SharedMut(out.data.lanes.as_mut_ptr().cast::<f32>()),
            geometry: Geometry::of(out),
        };
        let groups = units.div_ceil(group);
        // Split the units (rows or tiles) when the input outweighs the
        // weights (each part then reads all weights and some of the
        // input), else the channel blocks too (each part reads all the
        // input and some blocks' weights). Items go to whichever part is
        // free.
        let split_units = groups >= 4 * workers.parts() && input.data.len > self.weights.len;
        // Where the blocks alone make items enough, each block's weights
        // are read once: one group of all the units.
        let (group, groups) = if !split_units && self.blocks >= 4 * workers.parts() {
            (units, 1)
        } else {
            (group, groups)
        };
        // Blocks of all the units make long items; the last part's worth
        // of blocks go in halves, so that no part idles long at the end
        // waiting for another's last block.
        let tail_blocks = if !split_units && groups == 1 && units > 1 {
            workers.parts().min(self.blocks)
        } else {
            0
        };
        let items = if split_units {
            groups
        } else {
            self.blocks * groups + tail_blocks
        };
        Plan {
            tiling,
            target,
            units,
            group,
            groups,
            split_units,
            tail_blocks,
            items,
        }
    }

    /// Item `item` of `plan`.
    ///
    /// # Safety
    /// As [`Self::units`]: the buffers have the shapes `accepts` checked,
    /// and no other thread runs this item.
    unsafe fn run_item(
        &self,
        plan: &Plan,
        input: &Activation,
        residual: Option<&Activation>,
        relu: bool,
        item: usize,
    ) {
        let head = self.blocks - plan.tail_blocks;
        let (blocks, range) = if plan.split_units {
            let g = item;
            (
                0..self.blocks,
                g * plan.group..((g + 1) * plan.group).min(plan.units),
            )
        } else if item >= head * plan.groups {
            // A tail block's half (`groups` is 1 here).
            let (block, half) = (head + (item - head) / 2, (item - head) % 2);
            let middle = plan.units / 2;
            let range = if half == 0 {
                0..middle
            } else {
                middle..plan.units
            };
            (block..block + 1, range)
        } else {
            let g = item % plan.groups;
            (
                item / plan.groups..item / plan.groups + 1,
                g * plan.group..((g + 1) * plan.group).min(plan.units),
            )
        };
        for block in blocks {
            // SAFETY: by the caller.
            unsafe {
                self.units(
                    input,
                    plan.target,
                    residual,
                    relu,
                    plan.tiling,
                    block,
                    range.clone(),
                )
            };
        }
    }

    /// How to cut the output into kernel calls: flat tiles where a
    /// stride-1 3x3 convolution's input, output and residual share one
    /// padded width and a row cannot be cut into full tiles, else rows.
    fn tiling(&self, input: &Activation, out: &Geometry, residual: Option<&Activation>) -> Tiling {
        let maxp = max_pixels(self.regs);
        let wo = out.width;
        let tiles_per_row = wo.div_ceil(maxp);
        let shared_width = self.stride == 1
            && self.kernel == 3
            && self.padding == 1
            && input.pad == 1
            && out.pad == 1
            && input.width == wo
            && residual.is_none_or(|r| r.pad == 1);
        // Rows leave tiles short of `maxp` pixels; flat tiles compute the
        // two border columns of every row as well.
        let row_fill = wo as f64 / (tiles_per_row * maxp) as f64;
        let flat_fill = wo as f64 / (wo + 2) as f64;
        if 2 * wo <= maxp {
            // Rows this short: whole rows stacked into each tile.
            Tiling::Stacked {
                rows_per_tile: maxp / wo,
            }
        } else if shared_width && flat_fill > row_fill {
            Tiling::Flat {
                padded_width: wo + 2,
                pixels: (out.height - 1) * (wo + 2) + wo,
            }
        } else {
            Tiling::Rows { tiles_per_row }
        }
    }

    /// Whether the buffers fit this convolution and the CPU runs the
    /// kernel (a wrong shape is a bug of the caller: debug builds stop).
    fn accepts(&self, input: &Activation, out: &Activation, residual: Option<&Activation>) -> bool {
        let (ho, wo) = self.output_size(input.height, input.width);
        let fits = input.channels == self.inputs
            && input.pad >= self.padding
            && (out.height, out.width, out.channels) == (ho, wo, self.outputs)
            && residual.is_none_or(|r| (r.height, r.width, r.channels) == (ho, wo, self.outputs));
        debug_assert!(fits, "a fast convolution got buffers of the wrong shape");
        fits && FastResNet18::cpu_supported()
    }

    /// [`Self::run`] on the calling thread alone, for work its caller has
    /// already split between threads.
    pub fn run_serial(
        &self,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
        relu: bool,
    ) {
        let (ho, _) = self.output_size(input.height, input.width);
        if !self.accepts(input, out, residual) {
            return;
        }
        let tiling = self.tiling(input, &Geometry::of(out), residual);
        let units = match tiling {
            Tiling::Rows { .. } => ho,
            Tiling::Stacked { rows_per_tile } => ho.div_ceil(rows_per_tile),
            Tiling::Flat { pixels, .. } => pixels.div_ceil(max_pixels(self.regs)),
        };
        let target = Target {
            out: SharedMut(out.data.lanes.as_mut_ptr().cast::<f32>()),
            geometry: Geometry::of(out),
        };
        for block in 0..self.blocks {
            // SAFETY: the shapes were checked above; one thread writes all.
            unsafe { self.units(input, target, residual, relu, tiling, block, 0..units) };
        }
    }

    /// `pool = max_pool(relu(conv(input) + bias))`, fused: each item is
    /// one band of the pool's rows and one channel block, whose
    /// convolution rows (one more than twice the band's, the row above
    /// shared with the band before and computed again) go to the part's
    /// own `bands` buffer, in L2, and are pooled from there. The
    /// convolution's full output is never written: at 400x400, ResNet-18's
    /// stem would write 10 MB and the pool read it back from memory.
    ///
    /// Returns false, having done nothing, where this convolution's output
    /// is not cut by rows (a map too narrow, or a 3x3/1 layer's flat
    /// tiles), or `bands` does not fit ([`Self::pool_bands`]): the caller
    /// then runs the two apart.
    pub fn run_pooled(
        &self,
        workers: &Workers,
        input: &Activation,
        bands: &mut PoolBands,
        pool: &mut Activation,
    ) -> bool {
        let (ho, wo) = self.output_size(input.height, input.width);
        let (ph, pw) = ((ho - 1) / 2 + 1, (wo - 1) / 2 + 1);
        let lanes = self.regs * LANES;
        let fits = input.channels == self.inputs
            && input.pad >= self.padding
            && (pool.height, pool.width, pool.channels) == (ph, pw, self.outputs)
            && (bands.rows, bands.band_len) == self.pool_band_shape(input, workers.parts())
            && bands.data.len >= bands.band_len * workers.parts();
        if !fits || !FastResNet18::cpu_supported() {
            return false;
        }
        let Some(tiling) = self.pooled_tiling(input) else {
            return false;
        };
        let band_rows = bands.rows;
        let band_len = bands.band_len;
        let buffers = SharedMut(bands.data.lanes.as_mut_ptr().cast::<f32>());
        let pool_out = SharedMut(pool.data.lanes.as_mut_ptr().cast::<f32>());
        let pool_geometry = Geometry::of(pool);
        let row_len = (wo + 2) * lanes;
        let work = |part: usize, item: usize| {
            let (band, block) = (item / self.blocks, item % self.blocks);
            let (y0, y1) = (band * band_rows, ((band + 1) * band_rows).min(ph));
            // SAFETY: part `part`'s own buffer (`PoolBands` holds one per
            // part, `band_len` values each).
            let values = unsafe {
                std::slice::from_raw_parts_mut(buffers.get().add(part * band_len), band_len)
            };
            // Convolution rows 2*y0-1 .. 2*y1 (those inside the output)
            // land on buffer rows 0 ..= 2*(y1-y0); the others are zeroed,
            // the pool's padding (a ReLU's output is not negative).
            if y0 == 0 {
                values[..row_len].fill(0.0);
            }
            if 2 * y1 > ho {
                let at = 2 * (y1 - y0) * row_len;
                values[at..at + row_len].fill(0.0);
            }
            let target = Target {
                out: SharedMut(values.as_mut_ptr()),
                geometry: Geometry {
                    height: ho,
                    width: wo,
                    padded_width: wo + 2,
                    channels: lanes,
                    pad: 1,
                    first_row: 2 * y0,
                    first_channel: block * lanes,
                },
            };
            let rows = (2 * y0).saturating_sub(1)..(2 * y1).min(ho);
            // SAFETY: the shapes were checked above; the buffer is this
            // part's alone.
            unsafe { self.units(input, target, None, true, tiling, block, rows) };
            let channels = lanes.min(self.outputs - block * lanes);
            for y in y0..y1 {
                let top = 2 * (y - y0) * row_len;
                let out_at = pool_geometry.index(y, 0) + block * lanes;
                // SAFETY: row y and this block's channels of the pool are
                // this item's alone; the window's three buffer rows lie in
                // the buffer; AVX-512F is present (checked above).
                unsafe {
                    pool_kernel::pool_row(
                        values.as_ptr().add(top),
                        row_len,
                        pool_out.get().add(out_at),
                        pool_geometry.channels,
                        pw,
                        lanes,
                        channels,
                    )
                };
            }
        };
        workers.run_items(ph.div_ceil(band_rows) * self.blocks, &work);
        true
    }

    /// How [`Self::run_pooled`] cuts the convolution's output: by rows,
    /// or None where this input's output is not cut by rows (too narrow a
    /// map, or a 3x3/1 layer's flat tiles).
    fn pooled_tiling(&self, input: &Activation) -> Option<Tiling> {
        let (_, wo) = self.output_size(input.height, input.width);
        let band = Geometry {
            height: 2,
            width: wo,
            padded_width: wo + 2,
            channels: self.regs * LANES,
            pad: 1,
            first_row: 0,
            first_channel: 0,
        };
        let tiling = self.tiling(input, &band, None);
        matches!(tiling, Tiling::Rows { .. }).then_some(tiling)
    }

    /// Whether [`Self::run_pooled`] runs for `input` (else it returns
    /// false).
    pub fn pools_fused(&self, input: &Activation) -> bool {
        self.pooled_tiling(input).is_some() && FastResNet18::cpu_supported()
    }

    /// Pool rows per band, and values per part's buffer: interior rows
    /// 1 ..= 2 * rows, a zero row above and below, a zero column either
    /// side.
    fn pool_band_shape(&self, input: &Activation, parts: usize) -> (usize, usize) {
        let (ho, wo) = self.output_size(input.height, input.width);
        // Three bands per part (six where one block makes each band one
        // item).
        let bands = if self.blocks > 1 {
            3 * parts
        } else {
            6 * parts
        };
        let rows = ((ho - 1) / 2 + 1).div_ceil(bands).max(1);
        (rows, (2 * rows + 2) * (wo + 2) * self.regs * LANES)
    }

    /// The band buffers [`Self::run_pooled`] needs for `input` on
    /// `workers`: one per part, each a band of about a third of a part's
    /// share of the pool's rows, a sixth for a convolution of one channel
    /// block (each band costs one convolution row more).
    pub fn pool_bands(&self, input: &Activation, workers: &Workers) -> PoolBands {
        let (rows, band_len) = self.pool_band_shape(input, workers.parts());
        PoolBands {
            rows,
            band_len,
            data: Aligned::zeros(band_len * workers.parts()),
        }
    }

    /// Channel blocks of the output, and channels per block.
    pub(crate) fn block_shape(&self) -> (usize, usize) {
        (self.blocks, self.regs * LANES)
    }

    /// Block `block` of the output channels (no residual, no ReLU) over
    /// all of `input`, on the calling thread, into `out`: a buffer of the
    /// output's pixels without border, each [`Self::block_shape`]'s
    /// channels wide, holding this block's alone.
    ///
    /// # Safety
    /// `input` has this convolution's channels and a border of at least
    /// its padding; `out` holds `(output pixels) * lanes` values; no other
    /// thread writes them; AVX-512F is present.
    pub(crate) unsafe fn run_block_serial(&self, input: &Activation, out: *mut f32, block: usize) {
        let (ho, wo) = self.output_size(input.height, input.width);
        let lanes = self.regs * LANES;
        let geometry = Geometry {
            height: ho,
            width: wo,
            padded_width: wo,
            channels: lanes,
            pad: 0,
            first_row: 0,
            first_channel: block * lanes,
        };
        let tiling = self.tiling(input, &geometry, None);
        let units = match tiling {
            Tiling::Rows { .. } => ho,
            Tiling::Stacked { rows_per_tile } => ho.div_ceil(rows_per_tile),
            Tiling::Flat { pixels, .. } => pixels.div_ceil(max_pixels(self.regs)),
        };
        let target = Target {
            out: SharedMut(out),
            geometry,
        };
        // SAFETY: by the caller.
        unsafe { self.units(input, target, None, false, tiling, block, 0..units) };
    }

    /// The reduction's chunks ([`chunk_shape`]).
    fn chunks(&self) -> (usize, usize) {
        chunk_shape(self.kernel, self.inputs, self.regs)
    }

    /// Units `units` (rows or flat tiles) of one channel block, chunk by
    /// chunk of the reduction: each chunk's weights stay in L1 over the
    /// units' tiles.
    ///
    /// # Safety
    /// The buffers have the shapes `run` checked, AVX-512F is present, and
    /// no other thread writes these units and block of `out`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn units(
        &self,
        input: &Activation,
        target: Target,
        residual: Option<&Activation>,
        relu: bool,
        tiling: Tiling,
        block: usize,
        units: std::ops::Range<usize>,
    ) {
        let lanes = self.regs * LANES;
        let full_run = self.kernel * self.inputs;
        let out_height = target.geometry.height;
        let mut masks = [0u16; 4];
        for (r, mask) in masks.iter_mut().enumerate().take(self.regs) {
            let first = block * lanes + r * LANES;
            let n = self.outputs.saturating_sub(first).min(LANES);
            *mask = if n == LANES {
                u16::MAX
            } else {
                (1u16 << n) - 1
            };
        }
        let (chunk_rows, chunk_channels) = self.chunks();
        let block_weights = block * self.kernel * full_run * lanes;
        let input_data = input.data.as_slice().as_ptr();
        let weight_data = self.weights.as_slice().as_ptr();
        let chunk_at =
            |kh0: usize, c0: usize| block_weights + (kh0 * full_run + c0 * self.kernel) * lanes;
        let tiles_per_unit = match tiling {
            Tiling::Rows { tiles_per_row } => tiles_per_row,
            _ => 1,
        };
        let tiles = (units.len() * tiles_per_unit).max(1);
        let mut kh0 = 0;
        while kh0 < self.kernel {
            let kernel_rows = chunk_rows.min(self.kernel - kh0);
            let mut c0 = 0;
            while c0 < self.inputs {
                let channels = chunk_channels.min(self.inputs - c0);
                // The next chunk of this block, fetched into L2 a few
                // lines per kernel step while this chunk's tiles run, so
                // that the weights stream at the rate they are used
                // rather than in bursts at each chunk's first tile.
                let (next_kh, next_c) = if c0 + channels < self.inputs {
                    (kh0, c0 + channels)
                } else {
                    (kh0 + kernel_rows, 0)
                };
                let (next_at, next_len) = if next_kh < self.kernel {
                    let rows = chunk_rows.min(self.kernel - next_kh);
                    let chans = chunk_channels.min(self.inputs - next_c);
                    (
                        chunk_at(next_kh, next_c),
                        rows * self.kernel * chans * lanes,
                    )
                } else {
                    (0, 0)
                };
                let next_lines = (next_len * 4).div_ceil(64);
                let lines_per_tile = next_lines.div_ceil(tiles);
                let mut tile_index = 0;
                let first = kh0 == 0 && c0 == 0;
                let last = kh0 + kernel_rows == self.kernel && c0 + channels == self.inputs;
                // All channels at once: a kernel row is one contiguous run.
                let (columns, run) = if channels == self.inputs {
                    (1, full_run)
                } else {
                    (self.kernel, channels)
                };
                for unit in units.clone() {
                    self.for_each_tile(
                        input,
                        &target.geometry,
                        out_height,
                        residual,
                        tiling,
                        unit,
                        |tile| {
                            let args = TileArgs {
                                // SAFETY (the `add`s): within the buffers, by
                                // the shapes `run` checked.
                                input: unsafe {
                                    input_data.add(tile.input_at + kh0 * input.row_len() + c0)
                                },
                                row_stride: input.row_len(),
                                pixel_stride: self.stride * self.inputs,
                                kernel_rows,
                                columns,
                                column_stride: self.inputs,
                                run,
                                weights: unsafe { weight_data.add(chunk_at(kh0, c0)) },
                                prefetch: weight_data
                                    .wrapping_add(next_at)
                                    .cast::<i8>()
                                    .wrapping_add(tile_index * lines_per_tile * 64),
                                prefetch_lines: lines_per_tile
                                    .min(next_lines.saturating_sub(tile_index * lines_per_tile)),
                                weight_row_stride: full_run * lanes,
                                weight_column_stride: channels * lanes,
                                bias: unsafe { self.bias.as_slice().as_ptr().add(block * lanes) },
                                residual: match (residual, tile.residual_at) {
                                    (Some(r), Some(at)) if last => unsafe {
                                        r.data.as_slice().as_ptr().add(at + block * lanes)
                                    },
                                    _ => std::ptr::null(),
                                },
                                residual_stride: residual.map_or(0, |r| r.channels),
                                out: unsafe {
                                    target.out.0.add(
                                        tile.out_at + block * lanes - target.geometry.first_channel,
                                    )
                                },
                                out_stride: target.geometry.channels,
                                masks,
                                skip: tile.skip,
                                row_pixels: tile.row_pixels,
                                input_row_step: self.stride * input.row_len(),
                                out_row_step: target.geometry.padded_width
                                    * target.geometry.channels,
                                residual_row_step: residual.map_or(0, |r| r.row_len()),
                                first,
                                relu: relu && last,
                            };
                            // SAFETY: AVX-512F is present (checked by `run`),
                            // and the tile's reads and writes lie inside the
                            // buffers.
                            unsafe { dispatch(self.regs, tile.pixels, tile.row_pixels > 0, &args) };
                            tile_index += 1;
                        },
                    );
                }
                c0 += channels;
            }
            kh0 += kernel_rows;
        }
    }

    /// Calls `f` for each tile of `unit`: a row's tiles, or one flat tile.
    #[allow(clippy::too_many_arguments)]
    fn for_each_tile(
        &self,
        input: &Activation,
        out: &Geometry,
        out_height: usize,
        residual: Option<&Activation>,
        tiling: Tiling,
        unit: usize,
        mut f: impl FnMut(TilePlace),
    ) {
        let maxp = max_pixels(self.regs);
        match tiling {
            Tiling::Rows { tiles_per_row } => {
                let y = unit;
                let wo = out.width;
                let off = input.pad - self.padding;
                let (base, extra) = (wo / tiles_per_row, wo % tiles_per_row);
                let mut x0 = 0;
                for tile in 0..tiles_per_row {
                    let pixels = base + usize::from(tile < extra);
                    f(TilePlace {
                        input_at: input.index(y * self.stride + off, x0 * self.stride + off),
                        out_at: out.index(y, x0),
                        residual_at: residual.map(|r| r.index(y + r.pad, x0 + r.pad)),
                        pixels,
                        skip: 0,
                        row_pixels: 0,
                    });
                    x0 += pixels;
                }
            }
            Tiling::Stacked { rows_per_tile } => {
                let y0 = unit * rows_per_tile;
                let rows = rows_per_tile.min(out_height - y0);
                let off = input.pad - self.padding;
                f(TilePlace {
                    input_at: input.index(y0 * self.stride + off, off),
                    out_at: out.index(y0, 0),
                    residual_at: residual.map(|r| r.index(y0 + r.pad, r.pad)),
                    pixels: rows * out.width,
                    skip: 0,
                    row_pixels: out.width,
                });
            }
            Tiling::Flat {
                padded_width,
                pixels,
            } => {
                // Output pixel q = y * padded_width + x reads the input
                // from border pixel q on (kernel row 0, column 0), and
                // lands on border pixel q + padded_width + 1 of the output
                // and the residual; x >= width are border columns.
                let q0 = unit * maxp;
                let n = maxp.min(pixels - q0);
                let mut skip = 0u32;
                for i in 0..n {
                    if (q0 + i) % padded_width >= out.width {
                        skip |= 1 << i;
                    }
                }
                let landing = (q0 + padded_width + 1) * out.channels;
                f(TilePlace {
                    input_at: q0 * input.channels,
                    out_at: landing,
                    residual_at: residual.map(|r| (q0 + padded_width + 1) * r.channels),
                    pixels: n,
                    skip,
                    row_pixels: 0,
                });
            }
        }
    }
}

/// Per part, a band of a convolution's output rows, for
/// [`PackedConv::run_pooled`].
pub struct PoolBands {
    /// Pool rows per band.
    rows: usize,
    /// Values per part.
    band_len: usize,
    data: Aligned,
}

/// How [`PackedConv::run`] cuts one call into work items: by groups of
/// units (rows or tiles) and, unless `split_units`, by channel block.
struct Plan {
    tiling: Tiling,
    target: Target,
    units: usize,
    group: usize,
    groups: usize,
    split_units: bool,
    /// The last blocks, run as two items each (halves of the units).
    tail_blocks: usize,
    items: usize,
}

/// How a convolution's output is cut into kernel calls.
#[derive(Clone, Copy, Debug)]
enum Tiling {
    /// Each output row in near-equal tiles of at most `max_pixels`.
    Rows { tiles_per_row: usize },
    /// Rows shorter than half a tile, `rows_per_tile` of them per tile.
    Stacked { rows_per_tile: usize },
    /// Runs of consecutive pixels across rows of the border-padded grid
    /// (`padded_width` wide, `pixels` up to the last real one).
    Flat { padded_width: usize, pixels: usize },
}

/// Where one tile reads and writes, as indices into the buffers (channel
/// block 0).
struct TilePlace {
    input_at: usize,
    out_at: usize,
    residual_at: Option<usize>,
    pixels: usize,
    /// Pixels not to store (border columns of a flat tile).
    skip: u32,
    /// Pixels per row of a stacked tile (0: the tile is within one row).
    row_pixels: usize,
}

/// Where a convolution writes.
#[derive(Clone, Copy)]
struct Target {
    out: SharedMut,
    geometry: Geometry,
}

/// A raw pointer to an output buffer that threads write disjoint parts of.
#[derive(Clone, Copy)]
pub(crate) struct SharedMut(pub(crate) *mut f32);
// SAFETY: every user writes disjoint parts from each thread (its own
// items: rows, blocks or tiles).
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

impl SharedMut {
    /// The pointer (a method, so that closures capture the `Sync` wrapper
    /// rather than its field).
    pub(crate) fn get(self) -> *mut f32 {
        self.0
    }
}

/// Where an output activation's interior pixels are.
#[derive(Clone, Copy)]
struct Geometry {
    height: usize,
    width: usize,
    padded_width: usize,
    channels: usize,
    pad: usize,
    /// The output row that lands on the buffer's first interior row (0,
    /// or a band's first row in a band buffer).
    first_row: usize,
    /// The first output channel the buffer holds (0, or a channel block's
    /// first in a buffer of one block).
    first_channel: usize,
}

impl Geometry {
    fn of(a: &Activation) -> Self {
        Self {
            height: a.height,
            width: a.width,
            padded_width: a.width + 2 * a.pad,
            channels: a.channels,
            pad: a.pad,
            first_row: 0,
            first_channel: 0,
        }
    }

    /// Output row `y` (`first_row - pad` at least), column `x`, channel
    /// `first_channel`.
    fn index(&self, y: usize, x: usize) -> usize {
        ((y + self.pad - self.first_row) * self.padded_width + x + self.pad) * self.channels
    }
}

/// One kernel call: `pixels` output pixels of one row, one channel block,
/// one chunk of the reduction (kernel rows, and all or some input
/// channels).
struct TileArgs {
    /// The first input value of the chunk (its first kernel row, column 0,
    /// first channel) for the tile's first pixel.
    input: *const f32,
    /// Values between kernel rows.
    row_stride: usize,
    /// Values between neighbouring output pixels' inputs.
    pixel_stride: usize,
    kernel_rows: usize,
    /// Kernel columns looped over (1 when `run` spans whole kernel rows).
    columns: usize,
    /// Input values between kernel columns.
    column_stride: usize,
    /// Contiguous input values per kernel column.
    run: usize,
    weights: *const f32,
    /// Cache lines to fetch into L2 during the tile (the next chunk's
    /// weights; never dereferenced).
    prefetch: *const i8,
    prefetch_lines: usize,
    weight_row_stride: usize,
    weight_column_stride: usize,
    bias: *const f32,
    /// Null, or the residual at the tile's first pixel and block (on the
    /// last chunk only).
    residual: *const f32,
    residual_stride: usize,
    out: *mut f32,
    out_stride: usize,
    /// Which lanes of each register are real channels.
    masks: [u16; 4],
    /// Pixels of the tile not to store (bit i: pixel i).
    skip: u32,
    /// Pixels per output row of a stacked tile, 0 for a tile in one row.
    row_pixels: usize,
    /// Input, output and residual values between output rows (stacked
    /// tiles).
    input_row_step: usize,
    out_row_step: usize,
    residual_row_step: usize,
    /// The reduction's first chunk: start from the bias, not from `out`.
    first: bool,
    /// Clamp at zero before storing (the last chunk only).
    relu: bool,
}

/// Calls the kernel for `regs` registers of channels and `pixels` pixels
/// (`stacked`: from several output rows).
///
/// # Safety
/// AVX-512F is present and `args` points inside its buffers.
unsafe fn dispatch(regs: usize, pixels: usize, stacked: bool, args: &TileArgs) {
    macro_rules! kernels {
        ($($p:literal)*) => {
            match (regs, pixels, stacked) {
                $(
                    (1, $p, false) => unsafe { kernel::tile::<$p, 1, false>(args) },
                    (2, $p, false) => unsafe { kernel::tile::<$p, 2, false>(args) },
                    (1, $p, true) => unsafe { kernel::tile::<$p, 1, true>(args) },
                    (2, $p, true) => unsafe { kernel::tile::<$p, 2, true>(args) },
                )*
                (4, 1, false) => unsafe { kernel::tile::<1, 4, false>(args) },
                (4, 2, false) => unsafe { kernel::tile::<2, 4, false>(args) },
                (4, 3, false) => unsafe { kernel::tile::<3, 4, false>(args) },
                (4, 4, false) => unsafe { kernel::tile::<4, 4, false>(args) },
                (4, 5, false) => unsafe { kernel::tile::<5, 4, false>(args) },
                (4, 6, false) => unsafe { kernel::tile::<6, 4, false>(args) },
                (4, 1, true) => unsafe { kernel::tile::<1, 4, true>(args) },
                (4, 2, true) => unsafe { kernel::tile::<2, 4, true>(args) },
                (4, 3, true) => unsafe { kernel::tile::<3, 4, true>(args) },
                (4, 4, true) => unsafe { kernel::tile::<4, 4, true>(args) },
                (4, 5, true) => unsafe { kernel::tile::<5, 4, true>(args) },
                (4, 6, true) => unsafe { kernel::tile::<6, 4, true>(args) },
                _ => debug_assert!(false, "no kernel for {regs} registers and {pixels} pixels"),
            }
        };
    }
    kernels!(1 2 3 4 5 6 7 8 9 10 11 12 13 14);
}

#[cfg(target_arch = "x86_64")]
mod kernel {
    use super::{LANES, TileArgs};
    use std::arch::x86_64::*;

    /// `P` pixels by `R` registers of output channels.
    ///
    /// # Safety
    /// AVX-512F is present, and every pointer of `a` is valid for the
    /// reads and writes the tile makes.
    /// Steps of the reduction per pass of the inner loop.
    const UNROLL: usize = 4;
    /// Next-chunk cache lines fetched per pass of the inner loop.
    const PREFETCH_PER_PASS: usize = 2;

    /// One step of the reduction: one input value per pixel times one
    /// register row of weights.
    ///
    /// # Safety
    /// AVX-512F is present; `weights` holds step `j` and each pixel's run
    /// in `x` reaches `j`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn step<const P: usize, const R: usize>(
        acc: &mut [[__m512; R]; P],
        x: *const f32,
        weights: *const f32,
        offsets: &[usize; P],
        j: usize,
    ) {
        let lanes = R * LANES;
        let mut w = [_mm512_setzero_ps(); R];
        for r in 0..R {
            // SAFETY: packed weights, 64-byte aligned per register.
            w[r] = unsafe { _mm512_load_ps(weights.add(j * lanes + r * LANES)) };
        }
        for (i, px) in acc.iter_mut().enumerate() {
            // SAFETY: pixel i's input run lies in the input.
            let v = _mm512_set1_ps(unsafe { *x.add(offsets[i] + j) });
            for r in 0..R {
                px[r] = _mm512_fmadd_ps(v, w[r], px[r]);
            }
        }
    }

    #[target_feature(enable = "avx512f")]
    pub unsafe fn tile<const P: usize, const R: usize, const STACKED: bool>(a: &TileArgs) {
        // Where pixel i's values are, from the tile's first pixel: along
        // one row, or row after row of a stacked tile.
        let place = |i: usize, row_step: usize, pixel_step: usize| {
            if STACKED {
                (i / a.row_pixels) * row_step + (i % a.row_pixels) * pixel_step
            } else {
                i * pixel_step
            }
        };
        let offsets: [usize; P] =
            std::array::from_fn(|i| place(i, a.input_row_step, a.pixel_stride));
        let out_offsets: [usize; P] =
            std::array::from_fn(|i| place(i, a.out_row_step, a.out_stride));
        let residual_offsets: [usize; P] =
            std::array::from_fn(|i| place(i, a.residual_row_step, a.residual_stride));
        let mut acc = [[_mm512_setzero_ps(); R]; P];
        for r in 0..R {
            if a.first {
                // SAFETY: the bias has `R * 16` values per block, aligned.
                let b = unsafe { _mm512_load_ps(a.bias.add(r * LANES)) };
                for px in acc.iter_mut() {
                    px[r] = b;
                }
            } else {
                for (i, px) in acc.iter_mut().enumerate() {
                    // SAFETY: the partial sums the previous chunk stored.
                    px[r] = unsafe {
                        _mm512_maskz_loadu_ps(a.masks[r], a.out.add(out_offsets[i] + r * LANES))
                    };
                }
            }
        }
        let mut prefetched = 0;
        for kh in 0..a.kernel_rows {
            for kw in 0..a.columns {
                // SAFETY: the chunk's rows and weights, within their buffers.
                let x = unsafe { a.input.add(kh * a.row_stride + kw * a.column_stride) };
                let weights = unsafe {
                    a.weights
                        .add(kh * a.weight_row_stride + kw * a.weight_column_stride)
                };
                // Four steps per pass, so that the pixels' addresses are
                // computed once for four loads (the steps become
                // displacements).
                let whole = a.run / UNROLL * UNROLL;
                for j0 in (0..whole).step_by(UNROLL) {
                    for _ in 0..PREFETCH_PER_PASS {
                        if prefetched < a.prefetch_lines {
                            // A hint only: the address is never read.
                            _mm_prefetch::<_MM_HINT_T1>(a.prefetch.wrapping_add(prefetched * 64));
                            prefetched += 1;
                        }
                    }
                    for u in 0..UNROLL {
                        // SAFETY: as below.
                        unsafe { step::<P, R>(&mut acc, x, weights, &offsets, j0 + u) };
                    }
                }
                for j in whole..a.run {
                    // SAFETY: within the run, as the loop above.
                    unsafe { step::<P, R>(&mut acc, x, weights, &offsets, j) };
                }
            }
        }
        let zero = _mm512_setzero_ps();
        for (i, px) in acc.iter().enumerate() {
            if a.skip & (1 << i) != 0 {
                continue;
            }
            for r in 0..R {
                let mut v = px[r];
                if !a.residual.is_null() {
                    // SAFETY: the residual has the output's shape.
                    let res = unsafe {
                        _mm512_maskz_loadu_ps(
                            a.masks[r],
                            a.residual.add(residual_offsets[i] + r * LANES),
                        )
                    };
                    v = _mm512_add_ps(v, res);
                }
                if a.relu {
                    v = _mm512_max_ps(v, zero);
                }
                // SAFETY: masked to the real channels of this pixel.
                unsafe {
                    _mm512_mask_storeu_ps(a.out.add(out_offsets[i] + r * LANES), a.masks[r], v)
                };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod pool_kernel {
    use super::LANES;
    use std::arch::x86_64::*;

    /// One row of a 3x3, stride 2 max pool: output pixel x of `width` is
    /// the maximum over three rows (`top`, `row_len` values apart) and
    /// columns 2x .. 2x+2 (border coordinates; `lanes` values per pixel)
    /// of the first `channels` values; written `out_stride` values apart.
    /// The maximum starts from zero: the values are a ReLU's, and zero
    /// pads as torchvision's -inf does.
    ///
    /// # Safety
    /// AVX-512F is present; the rows hold columns 0 ..= 2 * width, and
    /// `out` the row's pixels.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn pool_row(
        top: *const f32,
        row_len: usize,
        out: *mut f32,
        out_stride: usize,
        width: usize,
        lanes: usize,
        channels: usize,
    ) {
        for c0 in (0..channels).step_by(LANES) {
            let n = (channels - c0).min(LANES);
            let mask = if n == LANES {
                u16::MAX
            } else {
                (1u16 << n) - 1
            };
            for x in 0..width {
                let mut m = _mm512_setzero_ps();
                for dy in 0..3 {
                    for dx in 0..3 {
                        // SAFETY: inside the three rows, by the caller.
                        let v = unsafe {
                            _mm512_maskz_loadu_ps(
                                mask,
                                top.add(dy * row_len + (2 * x + dx) * lanes + c0),
                            )
                        };
                        m = _mm512_max_ps(m, v);
                    }
                }
                // SAFETY: the row's pixel x, channels c0 .. c0 + n.
                unsafe { _mm512_mask_storeu_ps(out.add(x * out_stride + c0), mask, m) };
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod pool_kernel {
    /// Never called: [`super::FastResNet18::cpu_supported`] is false here.
    pub unsafe fn pool_row(
        _: *const f32,
        _: usize,
        _: *mut f32,
        _: usize,
        _: usize,
        _: usize,
        _: usize,
    ) {
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod kernel {
    use super::TileArgs;

    /// Never called: [`super::FastResNet18::cpu_supported`] is false here.
    pub unsafe fn tile<const P: usize, const R: usize, const STACKED: bool>(_: &TileArgs) {}
}

/// 3x3 max pool, stride 2, padding 1, of a ReLU's output (so the zero
/// border pads as torchvision's -inf does).
pub fn max_pool(workers: &Workers, input: &Activation, out: &mut Activation) {
    let (ho, wo) = (
        (input.height + 2 - 3) / 2 + 1,
        (input.width + 2 - 3) / 2 + 1,
    );
    if input.pad < 1 || (out.height, out.width, out.channels) != (ho, wo, input.channels) {
        debug_assert!(false, "max pool buffers of the wrong shape");
        return;
    }
    let c = input.channels;
    let src = input.data.as_slice();
    let row_len = out.row_len();
    let (pad, ipad) = (out.pad, input.pad);
    const ROWS: usize = 4;
    let target = SharedMut(out.data.lanes.as_mut_ptr().cast::<f32>());
    workers.run_items(ho.div_ceil(ROWS), &|_, item| {
        for y in item * ROWS..((item + 1) * ROWS).min(ho) {
            // SAFETY: row y of the interior belongs to this item alone, and
            // lies inside `out` (its shape was checked above).
            let row = unsafe {
                std::slice::from_raw_parts_mut(target.get().add((y + pad) * row_len), row_len)
            };
            for x in 0..wo {
                let px = &mut row[(x + pad) * c..(x + pad + 1) * c];
                let first = input.index(2 * y + ipad - 1, 2 * x + ipad - 1);
                px.copy_from_slice(&src[first..first + c]);
                for dy in 0..3 {
                    for dx in 0..3 {
                        let at = input.index(2 * y + ipad - 1 + dy, 2 * x + ipad - 1 + dx);
                        // A compare and select (one `vmaxps` per 16
                        // channels); a ReLU's output has no NaN to order.
                        for (m, v) in px.iter_mut().zip(&src[at..at + c]) {
                            *m = if *v > *m { *v } else { *m };
                        }
                    }
                }
            }
        }
    });
}

/// torchvision's names of the eight blocks.
const BLOCK_NAMES: [&str; 8] = [
    "layer1.0", "layer1.1", "layer2.0", "layer2.1", "layer3.0", "layer3.1", "layer4.0", "layer4.1",
];

/// A basic block, packed.
struct FastBlock {
    conv1: PackedConv,
    conv2: PackedConv,
    downsample: Option<PackedConv>,
    /// The 3x3/1 convolutions by F(2x2, 3x3), for the stages where it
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
}

impl FastResNet18 {
    /// Whether this CPU runs the kernel (AVX-512F, detected at run time).
    pub fn cpu_supported() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx512f")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    /// Packs `net` (on the CPU). Err names what could not be packed.
    pub fn from_net(net: &ResNet18) -> Result<Self, String> {
        if !matches!(net.device(), Device::Cpu) {
            return Err("the fast path runs on the CPU".into());
        }
        let e = |e: candle_core::Error| e.to_string();
        let (stem, blocks, fc) = net.layers();
        let workers = Workers::per_core();
        let blocks = blocks
            .iter()
            .map(|(conv1, conv2, downsample)| {
                Ok(FastBlock {
                    conv1: PackedConv::from_candle(conv1)?,
                    conv2: PackedConv::from_candle(conv2)?,
                    downsample: downsample.map(PackedConv::from_candle).transpose()?,
                    conv1_winograd: WinogradConv::from_candle(conv1, &workers)?,
                    conv2_winograd: WinogradConv::from_candle(conv2, &workers)?,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let fc_weight = fc
            .weight()
            .flatten_all()
            .and_then(|w| w.to_vec1::<f32>())
            .map_err(e)?;
        let fc_bias = match fc.bias() {
            Some(b) => b.to_vec1::<f32>().map_err(e)?,
            None => vec![0.0; net.classes()],
        };
        Ok(Self {
            stem: PackedConv::from_candle(stem)?,
            blocks,
            fc_weight,
            fc_bias,
            workspace: None,
            workers,
        })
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
