//! Winograd's minimal filtering F(2x2, 3x3) (Lavin and Gray 2016) for the
//! 3x3, stride-1, padding-1 convolutions of ResNet-18 (on maps of 11x11
//! and up, [`WinogradConv::pays`]): each 2x2 block of output pixels from a
//! 4x4 block of input in 16 products per channel pair instead of 36, so
//! 2.25 times fewer multiply-adds.
//!
//! * At load each 3x3 kernel `g` becomes `U = G g Gᵀ` (4x4); the 16
//!   positions of `U` are 16 matrices `inputs x outputs`, each packed as a
//!   1x1 [`PackedConv`], so the products run on the fast path's kernel.
//! * Per block of tiles (2x2 output pixels each) on one thread: the input
//!   transform `V = Bᵀ d B` of each tile's 4x4 input, the 16 products
//!   `M = V U` (1x1 convolutions over the block's tiles), the output
//!   transform `Y = Aᵀ M A` with bias, residual and ReLU, stored. A block's
//!   `V` and `M` stay in the core's L2. This split, by tiles, is for many
//!   tiles and small weights (stages 1 and 2).
//! * Few tiles or large weights (stages 3 and 4): the input transform of
//!   every tile once, shared; then per item one block of 32 output
//!   channels, its 16 products over every tile and its output transform,
//!   so each part reads only its share of the transformed weights
//!   ([`WinogradConv::run_by_blocks`]).
//!
//! With these matrices (`G` of halves) the transforms add rounding of the
//! order of f32's epsilon times the sums' magnitude; `tests/fast_conv.rs`
//! holds the result to candle's `conv2d` as it does the direct path.

use crate::fast::{Activation, PackedConv, SharedMut};
use crate::workers::Workers;
use std::sync::Mutex;

/// f32 per AVX-512 register: the transforms work on 16 channels at once.
const LANES: usize = 16;

/// Tiles per block: 8 calls of the kernel's 14 pixels.
const BLOCK_TILES: usize = 112;

/// One thread's transformed input and products for a block of tiles.
struct Scratch {
    /// Tiles per block it holds.
    tiles: usize,
    v: Vec<Activation>,
    m: Vec<Activation>,
}

/// The transformed input of every tile, for [`WinogradConv::run_by_blocks`].
struct Transformed {
    tiles: usize,
    v: Vec<Activation>,
}

/// One thread's products for one block of output channels over every tile.
struct BlockScratch {
    tiles: usize,
    m: Vec<Activation>,
}

/// A 3x3/1 convolution with padding 1, by F(2x2, 3x3).
pub struct WinogradConv {
    inputs: usize,
    outputs: usize,
    /// `U` at each of the 16 positions, packed as 1x1 convolutions.
    products: Vec<PackedConv>,
    bias: Vec<f32>,
    /// One per worker part, each locked by its part alone.
    scratch: Vec<Mutex<Option<Scratch>>>,
    /// Split by output channels: the input transform, shared by the parts.
    transformed: Mutex<Option<Transformed>>,
    /// Split by output channels: one per worker part.
    block_scratch: Vec<Mutex<Option<BlockScratch>>>,
}

impl WinogradConv {
    /// From PyTorch-layout weights `[outputs][inputs][3][3]` and a bias.
    pub fn new(
        weight: &[f32],
        bias: &[f32],
        inputs: usize,
        outputs: usize,
    ) -> Result<Self, String> {
        if weight.len() != outputs * inputs * 9 || bias.len() != outputs {
            return Err(format!(
                "Winograd 3x3 convolution {inputs} -> {outputs}: {} weights and {} biases",
                weight.len(),
                bias.len()
            ));
        }
        // U = G g Gᵀ, G = [[1, 0, 0], [½, ½, ½], [½, -½, ½], [0, 0, 1]],
        // in f64.
        const G: [[f64; 3]; 4] = [
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.0, 1.0],
        ];
        let mut u = vec![vec![0.0f32; outputs * inputs]; 16];
        for o in 0..outputs {
            for c in 0..inputs {
                let g = |i: usize, j: usize| f64::from(weight[((o * inputs + c) * 3 + i) * 3 + j]);
                let mut gg = [[0.0f64; 3]; 4];
                for (a, row) in gg.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = (0..3).map(|i| G[a][i] * g(i, j)).sum();
                    }
                }
                for a in 0..4 {
                    for b in 0..4 {
                        let v: f64 = (0..3).map(|j| gg[a][j] * G[b][j]).sum();
                        // As a 1x1 convolution's weight [outputs][inputs].
                        u[a * 4 + b][o * inputs + c] = v as f32;
                    }
                }
            }
        }
        let zeros = vec![0.0f32; outputs];
        let products = u
            .iter()
            .map(|w| PackedConv::pack(w, &zeros, (inputs, outputs, 1), (1, 0)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            inputs,
            outputs,
            products,
            bias: bias.to_vec(),
            scratch: Vec::new(),
            transformed: Mutex::new(None),
            block_scratch: Vec::new(),
        })
    }

    /// For a candle convolution that is 3x3, stride 1, padding 1, else
    /// None.
    pub fn from_candle(
        conv: &candle_nn::Conv2d,
        workers: &Workers,
    ) -> Result<Option<Self>, String> {
        let cfg = conv.config();
        let e = |e: candle_core::Error| e.to_string();
        let (outputs, inputs, kh, kw) = conv.weight().dims4().map_err(e)?;
        if (kh, kw, cfg.stride, cfg.padding, cfg.dilation, cfg.groups) != (3, 3, 1, 1, 1, 1) {
            return Ok(None);
        }
        let weight = conv
            .weight()
            .flatten_all()
            .and_then(|w| w.to_vec1::<f32>())
            .map_err(e)?;
        let bias = match conv.bias() {
            Some(b) => b.to_vec1::<f32>().map_err(e)?,
            None => vec![0.0; outputs],
        };
        Ok(Some(
            Self::new(&weight, &bias, inputs, outputs)?.for_workers(workers),
        ))
    }

    /// Whether F(2x2, 3x3) beats the direct kernel on an output of
    /// `height` x `width`: where it has 36 tiles or more (11x11 up). In
    /// the network (the resnet bench's per-layer figures, two cores), the
    /// 13x13 maps of stage 4 at 400x400 take 2.06-2.16 ms a layer against
    /// the direct kernel's 2.8-2.9, but the 7x7 maps at 224x224 1.1-1.2
    /// against 0.95: there each of the 16.8 MB of transformed weights a
    /// layer serves only 16 tiles, and reading them costs more than the
    /// multiply-adds saved (alone, with the weights in cache,
    /// `examples/winograd_vs_direct.rs` has Winograd ahead even at 7x7).
    pub fn pays(&self, height: usize, width: usize) -> bool {
        height.div_ceil(2) * width.div_ceil(2) >= 36
    }

    /// Gives each of `workers`' parts its scratch (made on first use).
    pub fn for_workers(mut self, workers: &Workers) -> Self {
        self.scratch = (0..workers.parts()).map(|_| Mutex::new(None)).collect();
        self.block_scratch = (0..workers.parts()).map(|_| Mutex::new(None)).collect();
        self
    }

    /// `out = relu?(conv(input) + bias + residual?)`. `input` needs a
    /// border of at least 1; `out` and `residual` its height and width.
    /// Split by tiles where each part gets 64 or more and the layer has
    /// at most 128 inputs (or too few output blocks to share out), else by
    /// blocks of output channels ([`Self::run_by_blocks`]).
    pub fn run(
        &self,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
        relu: bool,
    ) {
        if self.by_tiles(input.height, input.width, workers) {
            self.run_by_tiles(workers, input, out, residual, relu);
        } else {
            self.run_by_blocks(workers, input, out, residual, relu);
        }
    }

    /// Split by tiles where each part gets 64 tiles or more and the
    /// transformed weights are small (128 inputs or fewer: 1 MB), else by
    /// blocks of output channels. `examples/winograd_vs_direct.rs`, best
    /// ms on two cores: by tiles wins at 28x28 128 -> 128 (0.47 against
    /// 0.60) and above; by blocks at 25x25 256 -> 256 (1.59 against 1.84),
    /// 14x14 256 -> 256 (0.48 against 0.61) and stage 4's 512 channels.
    /// A layer of fewer than two blocks per part (a narrow network's) goes
    /// by tiles too, so that every part has work.
    fn by_tiles(&self, height: usize, width: usize, workers: &Workers) -> bool {
        let (blocks, _) = self.products[0].block_shape();
        let many_tiles = height.div_ceil(2) * width.div_ceil(2) >= 64 * workers.parts();
        (many_tiles && self.inputs <= 128) || blocks < 2 * workers.parts()
    }

    /// Whether the buffers fit and the CPU runs the transforms.
    fn accepts(
        &self,
        workers: &Workers,
        input: &Activation,
        out: &Activation,
        residual: Option<&Activation>,
    ) -> bool {
        let (h, w) = (input.height, input.width);
        let fits = input.channels == self.inputs
            && input.pad >= 1
            && (out.height, out.width, out.channels) == (h, w, self.outputs)
            && residual.is_none_or(|r| (r.height, r.width, r.channels) == (h, w, self.outputs))
            && self.scratch.len() == workers.parts()
            && self.block_scratch.len() == workers.parts();
        debug_assert!(
            fits,
            "a Winograd convolution got buffers of the wrong shape"
        );
        // The transforms and the kernel are AVX-512F code.
        fits && crate::FastResNet18::cpu_supported()
    }

    /// [`Self::run`] split by output channels, for maps with few tiles
    /// (14x14): the input transform of every tile once, shared, then per
    /// item one block of output channels, its 16 products over every tile
    /// and its output transform. Each part reads only its blocks' share of
    /// the transformed weights (split by tiles, every part would read all
    /// of them for a few tiles).
    #[doc(hidden)]
    pub fn run_by_blocks(
        &self,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
        relu: bool,
    ) {
        if !self.accepts(workers, input, out, residual) {
            return;
        }
        let (h, w) = (input.height, input.width);
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        let tiles = th * tw;
        let Ok(mut transformed) = self.transformed.lock() else {
            return;
        };
        let (blocks, lanes) = self.products[0].block_shape();
        if transformed.as_ref().is_none_or(|t| t.tiles != tiles) {
            *transformed = Some(Transformed {
                tiles,
                v: (0..16)
                    .map(|_| Activation::new(1, tiles, self.inputs, 0))
                    .collect(),
            });
            // Every part's scratch now, not on its first item: which
            // part takes which item varies, and a part first used frames
            // later would allocate then.
            for slot in &self.block_scratch {
                if let Ok(mut slot) = slot.lock() {
                    *slot = Some(BlockScratch {
                        tiles,
                        m: (0..16)
                            .map(|_| Activation::new(1, tiles, lanes, 0))
                            .collect(),
                    });
                }
            }
        }
        let Some(transformed) = transformed.as_mut() else {
            return;
        };
        let v: [SharedMut; 16] = std::array::from_fn(|p| SharedMut(transformed.v[p].values_ptr()));
        const TRANSFORM_TILES: usize = 8;
        workers.run_items(tiles.div_ceil(TRANSFORM_TILES), &|_, item| {
            let t0 = item * TRANSFORM_TILES;
            let n = TRANSFORM_TILES.min(tiles - t0);
            let v = v.map(SharedMut::get);
            // SAFETY: these tiles' slots of the shared transform belong to
            // this item.
            unsafe { self.transform(input, &v, t0, n, tw, t0) };
        });
        let out_ptr = SharedMut(out.values_ptr());
        let out_geometry = (out.width + 2 * out.pad, out.pad);
        let transformed = &*transformed;
        workers.run_items(blocks, &|part, block| {
            let Ok(mut slot) = self.block_scratch[part].lock() else {
                return;
            };
            let Some(scratch) = slot.as_mut().filter(|s| s.tiles == tiles) else {
                debug_assert!(false, "the block scratch was made above");
                return;
            };
            for (p, product) in self.products.iter().enumerate() {
                // SAFETY: the transform holds every tile at the products'
                // input channels; the part's own scratch holds every tile
                // at one block's channels; AVX-512F (checked above).
                unsafe {
                    product.run_block_serial(&transformed.v[p], scratch.m[p].values_ptr(), block)
                };
            }
            let channels = block * lanes..((block + 1) * lanes).min(self.outputs);
            let m: [*const f32; 16] = std::array::from_fn(|p| scratch.m[p].values().as_ptr());
            // SAFETY: this block's channels of every pixel belong to this
            // item.
            unsafe {
                self.store(
                    &m,
                    lanes,
                    channels,
                    out_ptr,
                    out_geometry,
                    residual,
                    relu,
                    0,
                    tiles,
                    tw,
                    (h, w),
                )
            };
        });
    }

    /// [`Self::run`] split by blocks of tiles.
    #[doc(hidden)]
    pub fn run_by_tiles(
        &self,
        workers: &Workers,
        input: &Activation,
        out: &mut Activation,
        residual: Option<&Activation>,
        relu: bool,
    ) {
        if !self.accepts(workers, input, out, residual) {
            return;
        }
        let (h, w) = (input.height, input.width);
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        let tiles = th * tw;
        // Blocks of tiles, small enough for a few per part.
        let per_block = (tiles / (4 * workers.parts()))
            .next_multiple_of(14)
            .clamp(14, BLOCK_TILES);
        // Every part's scratch, made for this block size before the step
        // (and again only when an input of another size changes it): which
        // part takes which item varies, and a part first used frames later
        // would allocate then.
        for slot in &self.scratch {
            let Ok(mut slot) = slot.lock() else {
                return;
            };
            if slot.as_ref().is_none_or(|s| s.tiles != per_block) {
                *slot = Some(Scratch {
                    tiles: per_block,
                    v: (0..16)
                        .map(|_| Activation::new(1, per_block, self.inputs, 0))
                        .collect(),
                    m: (0..16)
                        .map(|_| Activation::new(1, per_block, self.outputs, 0))
                        .collect(),
                });
            }
        }
        let out_ptr = SharedMut(out.values_ptr());
        let out_geometry = (out.width + 2 * out.pad, out.pad);
        workers.run_items(tiles.div_ceil(per_block), &|part, item| {
            let Ok(mut slot) = self.scratch[part].lock() else {
                return;
            };
            let Some(scratch) = slot.as_mut().filter(|s| s.tiles == per_block) else {
                debug_assert!(false, "the scratch was made above");
                return;
            };
            let t0 = item * per_block;
            let n = per_block.min(tiles - t0);
            self.block(input, scratch, t0, n, tw);
            let m: [*const f32; 16] = std::array::from_fn(|p| scratch.m[p].values().as_ptr());
            // SAFETY: these tiles' output pixels belong to this item.
            unsafe {
                self.store(
                    &m,
                    self.outputs,
                    0..self.outputs,
                    out_ptr,
                    out_geometry,
                    residual,
                    relu,
                    t0,
                    n,
                    tw,
                    (h, w),
                )
            };
        });
    }

    /// Input transform and products of tiles `t0..t0 + n`.
    fn block(&self, input: &Activation, s: &mut Scratch, t0: usize, n: usize, tw: usize) {
        let v: [*mut f32; 16] = std::array::from_fn(|p| s.v[p].values_ptr());
        // SAFETY: the part's own scratch holds `n` tiles.
        unsafe { self.transform(input, &v, t0, n, tw, 0) };
        for (p, product) in self.products.iter().enumerate() {
            // Past `n` the block's last tiles are stale; their products are
            // never stored.
            product.run_serial(&s.v[p], &mut s.m[p], None, false);
        }
    }

    /// Input transform of tiles `t0..t0 + n` into slots `slot..slot + n`
    /// of the 16 matrices `v` (`inputs` values a slot).
    ///
    /// # Safety
    /// Each `v[p]` holds those slots, and no other thread writes them.
    unsafe fn transform(
        &self,
        input: &Activation,
        v: &[*mut f32; 16],
        t0: usize,
        n: usize,
        tw: usize,
        slot: usize,
    ) {
        let c = self.inputs;
        let src = input.values().as_ptr();
        let (ih, iw) = (input.height + 2 * input.pad, input.width + 2 * input.pad);
        for k in 0..n {
            let (ty, tx) = ((t0 + k) / tw, (t0 + k) % tw);
            // The tile's 4x4 input starts one pixel up and left of its
            // first output pixel, in border coordinates; past the border's
            // far edge (an odd height or width) it reads zeros.
            let (y0, x0) = (2 * ty + input.pad - 1, 2 * tx + input.pad - 1);
            let starts: [[Option<usize>; 4]; 4] = std::array::from_fn(|i| {
                std::array::from_fn(|j| {
                    (y0 + i < ih && x0 + j < iw).then(|| input.index(y0 + i, x0 + j))
                })
            });
            for ch0 in (0..c).step_by(LANES) {
                let mask = lane_mask(c - ch0);
                // SAFETY: AVX-512F is present (the fast path runs only
                // then); the 16 reads are inside the input (or skipped),
                // the 16 writes inside the scratch, at tile k, channel ch0.
                unsafe {
                    kernel::input_transform(src, &starts, ch0, mask, v, (slot + k) * c + ch0)
                };
            }
        }
    }

    /// Output transform of tiles `t0..t0 + n` at output channels
    /// `channels`, with bias, residual, ReLU, from the 16 products `m`
    /// (tile `t0 + k` at `k * m_stride`, channel `channels.start` first).
    ///
    /// # Safety
    /// `m` holds those tiles and channels; `out` points at an activation
    /// of `geometry` (padded width, border) holding `size`, and no other
    /// thread writes these tiles' pixels at these channels.
    #[allow(clippy::too_many_arguments)]
    unsafe fn store(
        &self,
        m: &[*const f32; 16],
        m_stride: usize,
        channels: std::ops::Range<usize>,
        out: SharedMut,
        (padded_width, pad): (usize, usize),
        residual: Option<&Activation>,
        relu: bool,
        t0: usize,
        n: usize,
        tw: usize,
        (h, w): (usize, usize),
    ) {
        let co = self.outputs;
        for k in 0..n {
            let (ty, tx) = ((t0 + k) / tw, (t0 + k) % tw);
            // The tile's four pixels, where they exist.
            let place = |dy: usize, dx: usize| {
                let (y, x) = (2 * ty + dy, 2 * tx + dx);
                (y < h && x < w).then(|| {
                    (
                        ((y + pad) * padded_width + x + pad) * co,
                        residual.map(|r| r.index(y + r.pad, x + r.pad)),
                    )
                })
            };
            let places = [place(0, 0), place(0, 1), place(1, 0), place(1, 1)];
            for ch0 in channels.clone().step_by(LANES) {
                let mask = lane_mask(channels.end - ch0);
                // SAFETY: AVX-512F is present; the reads are inside the
                // scratch and the residual, the writes inside `out` at this
                // part's pixels.
                unsafe {
                    kernel::output_transform(
                        m,
                        k * m_stride + ch0 - channels.start,
                        self.bias.as_ptr().add(ch0),
                        residual.map_or(std::ptr::null(), |r| r.values().as_ptr()),
                        out.get(),
                        &places,
                        ch0,
                        mask,
                        relu,
                    )
                };
            }
        }
    }
}

/// The lanes of a register holding the last `n` (or 16) channels.
fn lane_mask(n: usize) -> u16 {
    if n >= LANES {
        u16::MAX
    } else {
        (1u16 << n) - 1
    }
}

#[cfg(target_arch = "x86_64")]
mod kernel {
    use std::arch::x86_64::*;

    /// `V = Bᵀ d B` of one tile, 16 channels from `ch0`, into the 16
    /// scratch matrices at `at`.
    ///
    /// # Safety
    /// AVX-512F is present; each `starts` index plus `ch0` and the masked
    /// lanes lies inside `src`; each `v[p] + at` has the masked lanes.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn input_transform(
        src: *const f32,
        starts: &[[Option<usize>; 4]; 4],
        ch0: usize,
        mask: u16,
        v: &[*mut f32; 16],
        at: usize,
    ) {
        let mut d = [[_mm512_setzero_ps(); 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                if let Some(start) = starts[i][j] {
                    // SAFETY: inside the input, by the caller.
                    d[i][j] = unsafe { _mm512_maskz_loadu_ps(mask, src.add(start + ch0)) };
                }
            }
        }
        // Bᵀ = [[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]].
        let mut t = [[_mm512_setzero_ps(); 4]; 4];
        for j in 0..4 {
            t[0][j] = _mm512_sub_ps(d[0][j], d[2][j]);
            t[1][j] = _mm512_add_ps(d[1][j], d[2][j]);
            t[2][j] = _mm512_sub_ps(d[2][j], d[1][j]);
            t[3][j] = _mm512_sub_ps(d[1][j], d[3][j]);
        }
        for i in 0..4 {
            let row = [
                _mm512_sub_ps(t[i][0], t[i][2]),
                _mm512_add_ps(t[i][1], t[i][2]),
                _mm512_sub_ps(t[i][2], t[i][1]),
                _mm512_sub_ps(t[i][1], t[i][3]),
            ];
            for (j, value) in row.into_iter().enumerate() {
                // SAFETY: inside the scratch, by the caller.
                unsafe { _mm512_mask_storeu_ps(v[i * 4 + j].add(at), mask, value) };
            }
        }
    }

    /// `Y = Aᵀ M A` of one tile, 16 channels from `ch0`, plus the bias and
    /// the residual, through the ReLU, into the tile's pixels that exist
    /// (`places`: output index and residual index).
    ///
    /// # Safety
    /// AVX-512F is present; every index with the masked lanes lies inside
    /// its buffer.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub unsafe fn output_transform(
        m: &[*const f32; 16],
        at: usize,
        bias: *const f32,
        residual: *const f32,
        out: *mut f32,
        places: &[Option<(usize, Option<usize>)>; 4],
        ch0: usize,
        mask: u16,
        relu: bool,
    ) {
        // SAFETY (the loads): inside the scratch and the bias.
        let mv: [__m512; 16] =
            std::array::from_fn(|p| unsafe { _mm512_maskz_loadu_ps(mask, m[p].add(at)) });
        let bias = unsafe { _mm512_maskz_loadu_ps(mask, bias) };
        // Aᵀ = [[1, 1, 1, 0], [0, 1, -1, -1]]: each row's columns, then
        // the rows.
        let mut r = [[_mm512_setzero_ps(); 2]; 4];
        for (i, r) in r.iter_mut().enumerate() {
            let (a, b, c, d) = (mv[i * 4], mv[i * 4 + 1], mv[i * 4 + 2], mv[i * 4 + 3]);
            r[0] = _mm512_add_ps(_mm512_add_ps(a, b), c);
            r[1] = _mm512_sub_ps(_mm512_sub_ps(b, c), d);
        }
        let zero = _mm512_setzero_ps();
        for dy in 0..2 {
            for dx in 0..2 {
                let Some((out_at, residual_at)) = places[dy * 2 + dx] else {
                    continue;
                };
                let mut y = if dy == 0 {
                    _mm512_add_ps(_mm512_add_ps(r[0][dx], r[1][dx]), r[2][dx])
                } else {
                    _mm512_sub_ps(_mm512_sub_ps(r[1][dx], r[2][dx]), r[3][dx])
                };
                y = _mm512_add_ps(y, bias);
                if let (false, Some(at)) = (residual.is_null(), residual_at) {
                    // SAFETY: inside the residual, by the caller.
                    y = _mm512_add_ps(y, unsafe {
                        _mm512_maskz_loadu_ps(mask, residual.add(at + ch0))
                    });
                }
                if relu {
                    y = _mm512_max_ps(y, zero);
                }
                // SAFETY: inside `out`, this part's pixel.
                unsafe { _mm512_mask_storeu_ps(out.add(out_at + ch0), mask, y) };
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod kernel {
    /// Never called: the fast path runs only with AVX-512F.
    pub unsafe fn input_transform(
        _: *const f32,
        _: &[[Option<usize>; 4]; 4],
        _: usize,
        _: u16,
        _: &[*mut f32; 16],
        _: usize,
    ) {
    }

    /// Never called: the fast path runs only with AVX-512F.
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn output_transform(
        _: &[*const f32; 16],
        _: usize,
        _: *const f32,
        _: *const f32,
        _: *mut f32,
        _: &[Option<(usize, Option<usize>)>; 4],
        _: usize,
        _: u16,
        _: bool,
    ) {
    }
}
