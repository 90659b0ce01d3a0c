//! Winograd's minimal filtering (Lavin and Gray 2016) for the 3x3,
//! stride-1, padding-1 convolutions of ResNet-18 (on maps of 11x11 and up,
//! [`WinogradConv::pays`]), by either tile ([`WinogradTile`]):
//! F(2x2, 3x3), each 2x2 block of output pixels from a 4x4 block of input
//! in 16 products per channel pair instead of 36 (2.25 times fewer
//! multiply-adds), or F(4x4, 3x3), each 4x4 block from 6x6 in 36 instead
//! of 144 (4 times fewer; the network's: `examples/winograd_vs_direct.rs`
//! has it 1.1-1.5 times faster than F(2x2, 3x3) wherever Winograd pays).
//!
//! * At load each 3x3 kernel `g` becomes `U = G g Gᵀ` (4x4 or 6x6); each
//!   position of `U` is a matrix `inputs x outputs`, packed as a 1x1
//!   [`PackedConv`], so the products run on the fast path's kernel.
//! * Per block of tiles on one thread: the input transform `V = Bᵀ d B`
//!   of each tile's input ([`crate::fast::kernels`]), the products
//!   `M = V U` (1x1 convolutions over the block's tiles), the output
//!   transform `Y = Aᵀ M A` with bias, residual and ReLU, stored. A block's
//!   `V` and `M` stay in the core's L2. This split, by tiles, is for many
//!   tiles and small weights (stages 1 and 2).
//! * Few tiles or large weights (stages 3 and 4): the input transform of
//!   every tile once, shared; then per item one block of output
//!   channels, its products over every tile and its output transform,
//!   so each part reads only its share of the transformed weights
//!   ([`WinogradConv::run_by_blocks`]).
//!
//! F(2x2, 3x3)'s transforms (`G` of halves) add rounding of the order of
//! f32's epsilon times the sums' magnitude, F(4x4, 3x3)'s (points 0, ±1,
//! ±2, ∞: factors up to 8 and 1/24) a few times that; `tests/fast_conv.rs`
//! holds both to candle's `conv2d`, and the golden test the network to
//! PyTorch (a full-width one at 400x400 within 1.5e-6).

use crate::error::PackError;
use crate::fast::kernels::{MAX_POSITIONS, WinogradPlace, run_winograd_input, run_winograd_output};
use crate::fast::{Activation, PackedConv, SharedMut};
use crate::simd::Isa;
use crate::workers::Workers;
use std::sync::Mutex;

/// Tiles per block: 8 calls of AVX-512's 14 pixels.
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

/// Winograd's output tile: F(2x2, 3x3) or F(4x4, 3x3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WinogradTile {
    /// 2x2 output pixels from 4x4 input, 16 products: 2.25 times fewer
    /// multiply-adds than direct.
    F2,
    /// 4x4 output pixels from 6x6 input, 36 products: 4 times fewer, with
    /// larger transforms (interpolation points 0, ±1, ±2, ∞) and more
    /// rounding.
    F4,
}

impl WinogradTile {
    /// Output pixels per tile side.
    pub fn side(self) -> usize {
        match self {
            WinogradTile::F2 => 2,
            WinogradTile::F4 => 4,
        }
    }

    /// Input pixels per tile side.
    pub fn input_side(self) -> usize {
        self.side() + 2
    }

    /// Products per tile (positions of the transformed tile).
    pub fn positions(self) -> usize {
        self.input_side() * self.input_side()
    }

    /// `G`, the kernel transform (input side x 3), in f64.
    fn g(self) -> Vec<[f64; 3]> {
        match self {
            // G = [[1, 0, 0], [½, ½, ½], [½, -½, ½], [0, 0, 1]].
            WinogradTile::F2 => vec![
                [1.0, 0.0, 0.0],
                [0.5, 0.5, 0.5],
                [0.5, -0.5, 0.5],
                [0.0, 0.0, 1.0],
            ],
            // Lavin and Gray's F(4x4, 3x3).
            WinogradTile::F4 => vec![
                [1.0 / 4.0, 0.0, 0.0],
                [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
                [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
                [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
                [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
                [0.0, 0.0, 1.0],
            ],
        }
    }
}

/// A 3x3/1 convolution with padding 1, by F(2x2, 3x3) or F(4x4, 3x3).
pub struct WinogradConv {
    /// The kernels of the transforms and the products.
    isa: Isa,
    tile: WinogradTile,
    inputs: usize,
    outputs: usize,
    /// `U` at each of the tile's positions, packed as 1x1 convolutions.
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
    /// From PyTorch-layout weights `[outputs][inputs][3][3]` and a bias,
    /// for `isa`'s kernels, by F(2x2, 3x3).
    pub fn new(
        weight: &[f32],
        bias: &[f32],
        shape: (usize, usize),
        isa: Isa,
    ) -> Result<Self, PackError> {
        Self::with_tile(weight, bias, shape, isa, WinogradTile::F2)
    }

    /// [`Self::new`] with the output tile `tile`.
    pub fn with_tile(
        weight: &[f32],
        bias: &[f32],
        (inputs, outputs): (usize, usize),
        isa: Isa,
        tile: WinogradTile,
    ) -> Result<Self, PackError> {
        if weight.len() != outputs * inputs * 9 || bias.len() != outputs {
            return Err(PackError::Length {
                layer: "Winograd 3x3 convolution".into(),
                inputs,
                outputs,
                weights: weight.len(),
                biases: bias.len(),
                expected_weights: outputs * inputs * 9,
            });
        }
        // U = G g Gᵀ, in f64.
        let big_g = tile.g();
        let n = tile.input_side();
        let mut u = vec![vec![0.0f32; outputs * inputs]; tile.positions()];
        for o in 0..outputs {
            for c in 0..inputs {
                let g = |i: usize, j: usize| f64::from(weight[((o * inputs + c) * 3 + i) * 3 + j]);
                let mut gg = vec![[0.0f64; 3]; n];
                for (a, row) in gg.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = (0..3).map(|i| big_g[a][i] * g(i, j)).sum();
                    }
                }
                for a in 0..n {
                    for b in 0..n {
                        let v: f64 = (0..3).map(|j| gg[a][j] * big_g[b][j]).sum();
                        // As a 1x1 convolution's weight [outputs][inputs].
                        u[a * n + b][o * inputs + c] = v as f32;
                    }
                }
            }
        }
        let zeros = vec![0.0f32; outputs];
        let products = u
            .iter()
            .map(|w| PackedConv::pack(w, &zeros, (inputs, outputs, 1), (1, 0), isa))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            isa,
            tile,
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
        isa: Isa,
        tile: WinogradTile,
    ) -> Result<Option<Self>, PackError> {
        let cfg = conv.config();
        let (outputs, inputs, kh, kw) = conv.weight().dims4()?;
        if (kh, kw, cfg.stride, cfg.padding, cfg.dilation, cfg.groups) != (3, 3, 1, 1, 1, 1) {
            return Ok(None);
        }
        let weight = conv
            .weight()
            .flatten_all()
            .and_then(|w| w.to_vec1::<f32>())?;
        let bias = match conv.bias() {
            Some(b) => b.to_vec1::<f32>()?,
            None => vec![0.0; outputs],
        };
        Ok(Some(
            Self::with_tile(&weight, &bias, (inputs, outputs), isa, tile)?.for_workers(workers),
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

    /// Its output tile.
    pub fn tile(&self) -> WinogradTile {
        self.tile
    }

    /// Tiles down and across an output of `height` x `width`.
    fn tiles(&self, height: usize, width: usize) -> (usize, usize) {
        let m = self.tile.side();
        (height.div_ceil(m), width.div_ceil(m))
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
        let (th, tw) = self.tiles(height, width);
        // F(4x4, 3x3)'s tiles are four times F(2x2, 3x3)'s work each.
        let per_part = match self.tile {
            WinogradTile::F2 => 64,
            WinogradTile::F4 => 24,
        };
        let many_tiles = th * tw >= per_part * workers.parts();
        (many_tiles && self.inputs <= 128) || blocks < 2 * workers.parts()
    }

    /// Whether the buffers fit.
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
        fits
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
        let (th, tw) = self.tiles(h, w);
        let tiles = th * tw;
        let Ok(mut transformed) = self.transformed.lock() else {
            return;
        };
        let (blocks, lanes) = self.products[0].block_shape();
        if transformed.as_ref().is_none_or(|t| t.tiles != tiles) {
            *transformed = Some(Transformed {
                tiles,
                v: (0..self.tile.positions())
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
                        m: (0..self.tile.positions())
                            .map(|_| Activation::new(1, tiles, lanes, 0))
                            .collect(),
                    });
                }
            }
        }
        let Some(transformed) = transformed.as_mut() else {
            return;
        };
        let v: [SharedMut; MAX_POSITIONS] = std::array::from_fn(|p| {
            SharedMut(
                transformed
                    .v
                    .get_mut(p)
                    .map_or(std::ptr::null_mut(), Activation::values_ptr),
            )
        });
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
                // at one block's channels.
                unsafe {
                    product.run_block_serial(&transformed.v[p], scratch.m[p].values_ptr(), block)
                };
            }
            let channels = block * lanes..((block + 1) * lanes).min(self.outputs);
            let m = positions_of(&scratch.m);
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
        let (th, tw) = self.tiles(h, w);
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
                    v: (0..self.tile.positions())
                        .map(|_| Activation::new(1, per_block, self.inputs, 0))
                        .collect(),
                    m: (0..self.tile.positions())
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
            let m = positions_of(&scratch.m);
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
        let v: [*mut f32; MAX_POSITIONS] = std::array::from_fn(|p| {
            s.v.get_mut(p)
                .map_or(std::ptr::null_mut(), Activation::values_ptr)
        });
        // SAFETY: the part's own scratch holds `n` tiles.
        unsafe { self.transform(input, &v, t0, n, tw, 0) };
        for (p, product) in self.products.iter().enumerate() {
            // Past `n` the block's last tiles are stale; their products are
            // never stored.
            product.run_serial(&s.v[p], &mut s.m[p], None, false);
        }
    }

    /// Input transform of tiles `t0..t0 + n` into slots `slot..slot + n`
    /// of the tile's matrices `v` (`inputs` values a slot; the first
    /// `positions` of `v`).
    ///
    /// # Safety
    /// Each `v[p]` holds those slots, and no other thread writes them.
    unsafe fn transform(
        &self,
        input: &Activation,
        v: &[*mut f32; MAX_POSITIONS],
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
            // The tile's input starts one pixel up and left of its first
            // output pixel, in border coordinates; past the border's far
            // edge (a height or width not a multiple of the tile) it reads
            // zeros.
            let m = self.tile.side();
            let (y0, x0) = (m * ty + input.pad - 1, m * tx + input.pad - 1);
            let start = |i: usize, j: usize| {
                (y0 + i < ih && x0 + j < iw).then(|| input.index(y0 + i, x0 + j))
            };
            let at = (slot + k) * c;
            // SAFETY: `self.isa` is this CPU's; the reads are inside the
            // input (or skipped), the writes inside the scratch, at tile k.
            unsafe {
                match self.tile {
                    WinogradTile::F2 => {
                        let starts: [[Option<usize>; 4]; 4] =
                            std::array::from_fn(|i| std::array::from_fn(|j| start(i, j)));
                        run_winograd_input(self.isa, src, &starts, (0, c), v, at)
                    }
                    WinogradTile::F4 => {
                        let starts: [[Option<usize>; 6]; 6] =
                            std::array::from_fn(|i| std::array::from_fn(|j| start(i, j)));
                        run_winograd_input(self.isa, src, &starts, (0, c), v, at)
                    }
                }
            };
        }
    }

    /// Output transform of tiles `t0..t0 + n` at output channels
    /// `channels`, with bias, residual, ReLU, from the products `m`
    /// (tile `t0 + k` at `k * m_stride`, channel `channels.start` first).
    ///
    /// # Safety
    /// `m` holds those tiles and channels; `out` points at an activation
    /// of `geometry` (padded width, border) holding `size`, and no other
    /// thread writes these tiles' pixels at these channels.
    #[allow(clippy::too_many_arguments)]
    unsafe fn store(
        &self,
        m: &[*const f32; MAX_POSITIONS],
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
            // The tile's pixels, where they exist.
            let side = self.tile.side();
            let place = |dy: usize, dx: usize| {
                let (y, x) = (side * ty + dy, side * tx + dx);
                (y < h && x < w).then(|| {
                    (
                        ((y + pad) * padded_width + x + pad) * co,
                        residual.map(|r| r.index(y + r.pad, x + r.pad)),
                    )
                })
            };
            let places: [WinogradPlace; 16] =
                std::array::from_fn(|i| place(i / side, i % side).filter(|_| i < side * side));
            let places = &places[..side * side];
            let (at, bias) = (k * m_stride, self.bias[channels.start..].as_ptr());
            let residual = residual.map_or(std::ptr::null(), |r| r.values().as_ptr());
            let lanes = (channels.start, channels.len());
            // SAFETY: `self.isa` is this CPU's; the reads are inside the
            // scratch and the residual, the writes inside `out` at this
            // part's pixels.
            unsafe {
                match self.tile {
                    WinogradTile::F2 => run_winograd_output::<4, 2>(
                        self.isa,
                        m,
                        at,
                        bias,
                        residual,
                        out.get(),
                        places,
                        lanes,
                        relu,
                    ),
                    WinogradTile::F4 => run_winograd_output::<6, 4>(
                        self.isa,
                        m,
                        at,
                        bias,
                        residual,
                        out.get(),
                        places,
                        lanes,
                        relu,
                    ),
                }
            };
        }
    }
}

/// The products' first values, one pointer per position (null past the
/// tile's).
fn positions_of(m: &[Activation]) -> [*const f32; MAX_POSITIONS] {
    std::array::from_fn(|p| m.get(p).map_or(std::ptr::null(), |a| a.values().as_ptr()))
}
