//! Packed convolutions: weights packed once per channel block for the
//! kernels, each call planned into work items for the workers and cut
//! into kernel tiles; the stem's convolution fused with its max pool, and
//! the unfused max pool.

use super::buffers::{Activation, Aligned, LINE, PoolBands, SharedMut};
use super::kernels::{TileArgs, run_pool_row, run_tile, tile_shape};
use crate::error::PackError;
use crate::simd::Isa;
use crate::workers::Workers;
use candle_core::DType;

/// The reduction's chunks of a convolution: kernel rows and input
/// channels whose packed weights, for a block of 32 channels, fit in about
/// half of L1. Whole kernel rows when one fits, else one row and some
/// channels. The same for every block width and ISA, so that every variant
/// sums in the same order (chunks of channels reorder the sum) and gives
/// the same bits; a block of 16 channels fills a quarter of L1.
fn chunk_shape(kernel: usize, inputs: usize) -> (usize, usize) {
    const CHUNK_BYTES: usize = 24 * 1024;
    let lane_bytes = 2 * LINE * 4;
    let row_bytes = kernel * inputs * lane_bytes;
    if row_bytes <= CHUNK_BYTES {
        ((CHUNK_BYTES / row_bytes).clamp(1, kernel), inputs)
    } else {
        (1, (CHUNK_BYTES / (kernel * lane_bytes)).clamp(1, inputs))
    }
}

/// A convolution (batch norm folded) with its weights packed for the
/// kernel.
pub struct PackedConv {
    kernel: usize,
    stride: usize,
    pub(crate) padding: usize,
    inputs: usize,
    outputs: usize,
    /// The kernels this convolution runs on (proof the CPU has them).
    isa: Isa,
    /// Cache lines (16 channels) of output channels per block: 2 (32
    /// channels), or 1 for layers of 16 or fewer.
    lines: usize,
    /// Vectors of the ISA per block, and pixels per tile ([`tile_shape`]).
    vectors: usize,
    tile_pixels: usize,
    blocks: usize,
    /// `[block][kh][chunk of inputs][kw][input in the chunk][lines * 16]`
    /// (`chunk_shape`): what one reduction chunk reads is contiguous.
    weights: Aligned,
    /// `[block][lines * 16]`, zero past `outputs`.
    bias: Aligned,
}

impl PackedConv {
    /// Packs PyTorch-layout weights `[outputs][inputs][kernel][kernel]` and
    /// a bias of `outputs`, for `isa`'s kernels.
    pub fn pack(
        weight: &[f32],
        bias: &[f32],
        (inputs, outputs, kernel): (usize, usize, usize),
        (stride, padding): (usize, usize),
        isa: Isa,
    ) -> Result<Self, PackError> {
        // Blocks of 32 channels on AVX-512: 14 pixels by 2 zmm. Blocks of
        // 16 on AVX2 (and the portable variant, its shape): 6 pixels by 2
        // ymm, the weights in registers, ran 1.5-1.9 times MLAS's 3 pixels
        // by 4 ymm (examples/kernel_shapes.rs, on a Zen 4 EPYC).
        let lines = if outputs > LINE && isa.lanes() == LINE {
            2
        } else {
            1
        };
        Self::pack_with_lines(
            weight,
            bias,
            (inputs, outputs, kernel),
            (stride, padding),
            isa,
            lines,
        )
    }

    /// [`Self::pack`] with blocks of `lines` (1, 2 or 4) times 16 output
    /// channels per kernel call, for comparing kernel shapes.
    #[doc(hidden)]
    pub fn pack_with_lines(
        weight: &[f32],
        bias: &[f32],
        (inputs, outputs, kernel): (usize, usize, usize),
        (stride, padding): (usize, usize),
        isa: Isa,
        lines: usize,
    ) -> Result<Self, PackError> {
        if ![1, 2, 4].contains(&lines) {
            return Err(PackError::Unsupported(format!(
                "blocks of {lines} x 16 channels: expected 1, 2 or 4"
            )));
        }
        if weight.len() != outputs * inputs * kernel * kernel || bias.len() != outputs {
            return Err(PackError::Length {
                layer: format!("packing a {kernel}x{kernel} convolution"),
                inputs,
                outputs,
                weights: weight.len(),
                biases: bias.len(),
                expected_weights: outputs * inputs * kernel * kernel,
            });
        }
        if kernel == 0 || stride == 0 || padding >= kernel.max(2) {
            return Err(PackError::Unsupported(format!(
                "packing a convolution: kernel {kernel}, stride {stride}, padding {padding} is not supported"
            )));
        }
        let block = lines * LINE;
        let blocks = outputs.div_ceil(block);
        let run = kernel * inputs;
        let (_, chunk) = chunk_shape(kernel, inputs);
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
        let (vectors, tile_pixels) = tile_shape(isa, block);
        let mut packed_bias = Aligned::zeros(blocks * block);
        packed_bias.as_mut_slice()[..outputs].copy_from_slice(bias);
        Ok(Self {
            kernel,
            stride,
            padding,
            inputs,
            outputs,
            isa,
            lines,
            vectors,
            tile_pixels,
            blocks,
            weights,
            bias: packed_bias,
        })
    }

    /// Packs a candle convolution (a square kernel, any stride and padding
    /// below the kernel's size, dilation 1, groups 1) for `isa`.
    pub fn from_candle(conv: &candle_nn::Conv2d, isa: Isa) -> Result<Self, PackError> {
        let cfg = conv.config();
        if cfg.dilation != 1 || cfg.groups != 1 {
            return Err(PackError::Unsupported(format!(
                "the fast path packs convolutions of dilation 1 and groups 1, found {} and {}",
                cfg.dilation, cfg.groups
            )));
        }
        let (outputs, inputs, kh, kw) = conv.weight().dims4()?;
        if kh != kw {
            return Err(PackError::Unsupported(format!(
                "the fast path packs square kernels, found {kh}x{kw}"
            )));
        }
        let weight = conv
            .weight()
            .to_dtype(DType::F32)
            .and_then(|w| w.flatten_all())
            .and_then(|w| w.to_vec1::<f32>())?;
        let bias = match conv.bias() {
            Some(b) => b.to_dtype(DType::F32).and_then(|b| b.to_vec1::<f32>())?,
            None => vec![0.0; outputs],
        };
        Self::pack(
            &weight,
            &bias,
            (inputs, outputs, kh),
            (cfg.stride, cfg.padding),
            isa,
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
        let maxp = self.tile_pixels;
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
        let maxp = self.tile_pixels;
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
        fits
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
            Tiling::Flat { pixels, .. } => pixels.div_ceil(self.tile_pixels),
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
        let lanes = self.lines * LINE;
        let fits = input.channels == self.inputs
            && input.pad >= self.padding
            && (pool.height, pool.width, pool.channels) == (ph, pw, self.outputs)
            && (bands.rows, bands.band_len) == self.pool_band_shape(input, workers.parts())
            && bands.data.len >= bands.band_len * workers.parts();
        if !fits {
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
                // the buffer; `self.isa` is this CPU's.
                unsafe {
                    run_pool_row(
                        self.isa,
                        values.as_ptr().add(top),
                        row_len,
                        pool_out.get().add(out_at),
                        pool_geometry.channels,
                        (pw, lanes, channels),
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
            channels: self.lines * LINE,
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
        self.pooled_tiling(input).is_some()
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
        (rows, (2 * rows + 2) * (wo + 2) * self.lines * LINE)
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
        (self.blocks, self.lines * LINE)
    }

    /// Block `block` of the output channels (no residual, no ReLU) over
    /// all of `input`, on the calling thread, into `out`: a buffer of the
    /// output's pixels without border, each [`Self::block_shape`]'s
    /// channels wide, holding this block's alone.
    ///
    /// # Safety
    /// `input` has this convolution's channels and a border of at least
    /// its padding; `out` holds `(output pixels) * lanes` values; no other
    /// thread writes them.
    pub(crate) unsafe fn run_block_serial(&self, input: &Activation, out: *mut f32, block: usize) {
        let (ho, wo) = self.output_size(input.height, input.width);
        let lanes = self.lines * LINE;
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
            Tiling::Flat { pixels, .. } => pixels.div_ceil(self.tile_pixels),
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
        chunk_shape(self.kernel, self.inputs)
    }

    /// Units `units` (rows or flat tiles) of one channel block, chunk by
    /// chunk of the reduction: each chunk's weights stay in L1 over the
    /// units' tiles.
    ///
    /// # Safety
    /// The buffers have the shapes `run` checked, and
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
        let lanes = self.lines * LINE;
        let full_run = self.kernel * self.inputs;
        let out_height = target.geometry.height;
        let block_channels = self.outputs.saturating_sub(block * lanes).min(lanes);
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
                                channels: block_channels,
                                skip: tile.skip,
                                row_pixels: tile.row_pixels,
                                input_row_step: self.stride * input.row_len(),
                                out_row_step: target.geometry.padded_width
                                    * target.geometry.channels,
                                residual_row_step: residual.map_or(0, |r| r.row_len()),
                                first,
                                relu: relu && last,
                            };
                            // SAFETY: `self.isa` is this CPU's, the tile's
                            // shape is `tile_shape`'s, and its reads and
                            // writes lie inside the buffers.
                            unsafe {
                                run_tile(
                                    self.isa,
                                    self.vectors,
                                    tile.pixels,
                                    tile.row_pixels > 0,
                                    &args,
                                )
                            };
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
        let maxp = self.tile_pixels;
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
