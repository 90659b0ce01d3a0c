//! The fast engine's kernels, each written once over [`Simd`] and
//! compiled per instruction set inside a `#[target_feature]` wrapper: the
//! convolution tile, the stem's pool row and the Winograd transforms.
//! Callers pass the [`Isa`] their convolution was built for, whose
//! existence proves the CPU has the wrapper's features.
//!
//! A tile is `P` output pixels by `V` vectors of output channels
//! (`V * LANES` channels: one packed block), all accumulators held in
//! registers ([`max_pixels`]): 14 pixels by 2 `zmm` on AVX-512 (28 of 32
//! registers), 6 pixels by 2 `ymm` on AVX2 (12 of 16; 3 by 4, ONNX
//! Runtime's MLAS tile, is there too, and ran slower).

use crate::simd::{Isa, Simd, portable::Portable};
#[cfg(target_arch = "x86_64")]
use crate::simd::{
    IsaName,
    x86::{Avx2, Avx512},
};

/// The most pixels a tile holds.
pub(crate) const MAX_TILE: usize = 14;

/// Pixels per tile at `vectors` accumulators per pixel on an ISA of
/// `registers` vector registers: every accumulator in a register, with
/// room for a step's weights (or its broadcasts, whichever are fewer) and
/// one more.
pub(crate) const fn max_pixels(vectors: usize, registers: usize) -> usize {
    let mut p = MAX_TILE;
    while p > 1 {
        let spare = if vectors < p { vectors } else { p };
        if p * vectors + spare < registers {
            break;
        }
        p -= 1;
    }
    p
}

/// Vectors per pixel and pixels per tile for a block of `block_channels`
/// output channels on `isa`.
pub(crate) fn tile_shape(isa: Isa, block_channels: usize) -> (usize, usize) {
    let vectors = block_channels / isa.lanes();
    (vectors, max_pixels(vectors, isa.registers()))
}

/// One kernel call: `pixels` output pixels of one row, one channel block,
/// one chunk of the reduction (kernel rows, and all or some input
/// channels).
pub(crate) struct TileArgs {
    /// The first input value of the chunk (its first kernel row, column 0,
    /// first channel) for the tile's first pixel.
    pub input: *const f32,
    /// Values between kernel rows.
    pub row_stride: usize,
    /// Values between neighbouring output pixels' inputs.
    pub pixel_stride: usize,
    pub kernel_rows: usize,
    /// Kernel columns looped over (1 when `run` spans whole kernel rows).
    pub columns: usize,
    /// Input values between kernel columns.
    pub column_stride: usize,
    /// Contiguous input values per kernel column.
    pub run: usize,
    pub weights: *const f32,
    /// Cache lines to fetch into L2 during the tile (the next chunk's
    /// weights; never dereferenced).
    pub prefetch: *const i8,
    pub prefetch_lines: usize,
    pub weight_row_stride: usize,
    pub weight_column_stride: usize,
    pub bias: *const f32,
    /// Null, or the residual at the tile's first pixel and block (on the
    /// last chunk only).
    pub residual: *const f32,
    pub residual_stride: usize,
    pub out: *mut f32,
    pub out_stride: usize,
    /// Real channels of the block (the rest of its lanes are neither read
    /// nor written).
    pub channels: usize,
    /// Pixels of the tile not to store (bit i: pixel i).
    pub skip: u32,
    /// Pixels per output row of a stacked tile, 0 for a tile in one row.
    pub row_pixels: usize,
    /// Input, output and residual values between output rows (stacked
    /// tiles).
    pub input_row_step: usize,
    pub out_row_step: usize,
    pub residual_row_step: usize,
    /// The reduction's first chunk: start from the bias, not from `out`.
    pub first: bool,
    /// Clamp at zero before storing (the last chunk only).
    pub relu: bool,
}

/// Steps of the reduction per pass of the inner loop.
const UNROLL: usize = 4;
/// Next-chunk cache lines fetched per pass of the inner loop.
const PREFETCH_PER_PASS: usize = 2;

/// Real channels of vector `r` of a block with `channels` real ones.
#[inline(always)]
fn lanes_of<S: Simd>(channels: usize, r: usize) -> usize {
    channels.saturating_sub(r * S::LANES).min(S::LANES)
}

/// Loads `n` real channels (all of a vector, or its first `n`).
#[inline(always)]
unsafe fn load_channels<S: Simd>(p: *const f32, n: usize) -> S::V {
    // SAFETY: by the caller, `n` values are readable at `p`.
    unsafe {
        if S::CHEAP_PARTIAL {
            S::load_first(p, n)
        } else if n == S::LANES {
            S::load_unaligned(p)
        } else {
            S::load_first(p, n)
        }
    }
}

/// Stores `n` real channels.
#[inline(always)]
unsafe fn store_channels<S: Simd>(p: *mut f32, n: usize, v: S::V) {
    // SAFETY: by the caller, `n` values are writable at `p`.
    unsafe {
        if S::CHEAP_PARTIAL {
            S::store_first(p, n, v)
        } else if n == S::LANES {
            S::store(p, v)
        } else {
            S::store_first(p, n, v)
        }
    }
}

/// One step of the reduction: one input value per pixel times one row of
/// `V` vectors of weights. With registers to spare the weights are loaded
/// once and each pixel's input broadcast in turn; else (AVX2's 3 x 4) the
/// pixels' broadcasts are held and each weight vector loaded in turn.
/// Either way each accumulator gets the same fused multiply-add.
///
/// # Safety
/// The ISA of `S` is present; `weights` holds step `j` and each pixel's
/// run in `x` reaches `j`.
#[inline(always)]
unsafe fn step<S: Simd, const P: usize, const V: usize>(
    acc: &mut [[S::V; V]; P],
    x: *const f32,
    weights: *const f32,
    offsets: &[usize; P],
    j: usize,
) {
    // SAFETY (the loads): packed weights, aligned per vector, and the
    // pixels' input runs, by the caller.
    unsafe {
        S::barrier();
        let row = weights.add(j * V * S::LANES);
        if P * V + V < S::REGISTERS {
            let mut w = [S::zero(); V];
            for (r, w) in w.iter_mut().enumerate() {
                *w = S::load(row.add(r * S::LANES));
            }
            for (i, px) in acc.iter_mut().enumerate() {
                let v = S::splat(*x.add(offsets[i] + j));
                for r in 0..V {
                    px[r] = S::mul_add(v, w[r], px[r]);
                }
            }
        } else {
            let mut v = [S::zero(); P];
            for (i, v) in v.iter_mut().enumerate() {
                *v = S::splat(*x.add(offsets[i] + j));
            }
            for r in 0..V {
                let w = S::load(row.add(r * S::LANES));
                for (i, px) in acc.iter_mut().enumerate() {
                    px[r] = S::mul_add(v[i], w, px[r]);
                }
            }
        }
    }
}

/// `P` pixels by `V` vectors of output channels: the chunk's products
/// added to the bias (first chunk) or to the partial sums in `out`, then
/// the residual and the ReLU on the last, stored.
///
/// # Safety
/// The ISA of `S` is present, and every pointer of `a` is valid for the
/// reads and writes the tile makes.
#[inline(always)]
unsafe fn tile<S: Simd, const P: usize, const V: usize, const STACKED: bool>(a: &TileArgs) {
    // Where pixel i's values are, from the tile's first pixel: along one
    // row, or row after row of a stacked tile.
    let place = |i: usize, row_step: usize, pixel_step: usize| {
        if STACKED {
            (i / a.row_pixels) * row_step + (i % a.row_pixels) * pixel_step
        } else {
            i * pixel_step
        }
    };
    let mut offsets = [0usize; P];
    let mut out_offsets = [0usize; P];
    let mut residual_offsets = [0usize; P];
    for i in 0..P {
        offsets[i] = place(i, a.input_row_step, a.pixel_stride);
        out_offsets[i] = place(i, a.out_row_step, a.out_stride);
        residual_offsets[i] = place(i, a.residual_row_step, a.residual_stride);
    }
    // SAFETY: every access below is inside the buffers, by the caller.
    unsafe {
        // Three copies of the accumulators: the prologue's and the
        // epilogue's, whose loops (with their branches) may stay rolled and
        // index them at run time, and the reduction's, indexed only by
        // constants, so that LLVM keeps all of it in registers (one array
        // through all three left it in memory, every multiply-add stored:
        // half the speed at 2 zmm by 14 pixels).
        let mut start = [[S::zero(); V]; P];
        for r in 0..V {
            let n = lanes_of::<S>(a.channels, r);
            if a.first {
                // The bias has `V * LANES` values per block, aligned.
                let b = S::load(a.bias.add(r * S::LANES));
                for px in start.iter_mut() {
                    px[r] = b;
                }
            } else {
                for (i, px) in start.iter_mut().enumerate() {
                    // The partial sums the previous chunk stored.
                    px[r] = load_channels::<S>(a.out.add(out_offsets[i] + r * S::LANES), n);
                }
            }
        }
        let mut acc = start;
        let mut prefetched = 0;
        for kh in 0..a.kernel_rows {
            for kw in 0..a.columns {
                let x = a.input.add(kh * a.row_stride + kw * a.column_stride);
                let weights = a
                    .weights
                    .add(kh * a.weight_row_stride + kw * a.weight_column_stride);
                // Four steps per pass, so that the pixels' addresses are
                // computed once for four loads (the steps become
                // displacements).
                let whole = a.run / UNROLL * UNROLL;
                for j0 in (0..whole).step_by(UNROLL) {
                    for _ in 0..PREFETCH_PER_PASS {
                        if prefetched < a.prefetch_lines {
                            // A hint only: the address is never read.
                            S::prefetch_l2(a.prefetch.wrapping_add(prefetched * 64));
                            prefetched += 1;
                        }
                    }
                    for u in 0..UNROLL {
                        step::<S, P, V>(&mut acc, x, weights, &offsets, j0 + u);
                    }
                }
                for j in whole..a.run {
                    step::<S, P, V>(&mut acc, x, weights, &offsets, j);
                }
            }
        }
        let zero = S::zero();
        let sums = acc;
        for (i, px) in sums.iter().enumerate() {
            if a.skip & (1 << i) != 0 {
                continue;
            }
            for r in 0..V {
                let n = lanes_of::<S>(a.channels, r);
                let mut v = px[r];
                if !a.residual.is_null() {
                    // The residual has the output's shape.
                    let res =
                        load_channels::<S>(a.residual.add(residual_offsets[i] + r * S::LANES), n);
                    v = S::add(v, res);
                }
                if a.relu {
                    v = S::max(v, zero);
                }
                store_channels::<S>(a.out.add(out_offsets[i] + r * S::LANES), n, v);
            }
        }
    }
}

/// One row of a 3x3, stride 2 max pool: output pixel x of `width` is the
/// maximum over three rows (`top`, `row_len` values apart) and columns
/// 2x .. 2x+2 (border coordinates; `lanes` values per pixel) of the first
/// `channels` values; written `out_stride` values apart. The maximum
/// starts from zero: the values are a ReLU's, and zero pads as
/// torchvision's -inf does.
///
/// # Safety
/// The ISA of `S` is present; the rows hold columns 0 ..= 2 * width, and
/// `out` the row's pixels.
#[inline(always)]
unsafe fn pool_row<S: Simd>(
    top: *const f32,
    row_len: usize,
    out: *mut f32,
    out_stride: usize,
    (width, lanes, channels): (usize, usize, usize),
) {
    for c0 in (0..channels).step_by(S::LANES) {
        let n = (channels - c0).min(S::LANES);
        for x in 0..width {
            // SAFETY: inside the three rows and the output row, by the
            // caller.
            unsafe {
                let mut m = S::zero();
                for dy in 0..3 {
                    for dx in 0..3 {
                        let at = top.add(dy * row_len + (2 * x + dx) * lanes + c0);
                        m = S::max(m, load_channels::<S>(at, n));
                    }
                }
                store_channels::<S>(out.add(x * out_stride + c0), n, m);
            }
        }
    }
}

/// The most positions a Winograd tile has (F(4x4, 3x3)'s 6x6).
pub(crate) const MAX_POSITIONS: usize = 36;

/// `Bᵀ x` of one column or row of a Winograd tile's input: F(2x2, 3x3)'s
/// 4 points (`N` 4) or F(4x4, 3x3)'s 6.
#[inline(always)]
unsafe fn winograd_bt<S: Simd, const N: usize>(x: [S::V; N]) -> [S::V; N] {
    let mut r = [x[0]; N];
    // SAFETY: the caller's ISA (plain vector arithmetic).
    unsafe {
        if N == 4 {
            // Bᵀ = [[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]].
            r[0] = S::sub(x[0], x[2]);
            r[1] = S::add(x[1], x[2]);
            r[2] = S::sub(x[2], x[1]);
            r[3] = S::sub(x[1], x[3]);
        } else {
            // Bᵀ = [[4, 0, -5, 0, 1, 0], [0, -4, -4, 1, 1, 0],
            //       [0, 4, -4, -1, 1, 0], [0, -2, -1, 2, 1, 0],
            //       [0, 2, -1, -2, 1, 0], [0, 4, 0, -5, 0, 1]].
            let (four, minus_four) = (S::splat(4.0), S::splat(-4.0));
            let (minus_five, two, minus_two) = (S::splat(-5.0), S::splat(2.0), S::splat(-2.0));
            r[0] = S::mul_add(four, x[0], S::mul_add(minus_five, x[2], x[4]));
            r[1] = S::mul_add(minus_four, S::add(x[1], x[2]), S::add(x[3], x[4]));
            r[2] = S::mul_add(four, S::sub(x[1], x[2]), S::sub(x[4], x[3]));
            r[3] = S::mul_add(minus_two, S::sub(x[1], x[3]), S::sub(x[4], x[2]));
            r[4] = S::mul_add(two, S::sub(x[1], x[3]), S::sub(x[4], x[2]));
            r[5] = S::mul_add(four, x[1], S::mul_add(minus_five, x[3], x[5]));
        }
    }
    r
}

/// `Aᵀ x` of one column or row of a tile's products: `N` 4 to `M` 2
/// (F(2x2, 3x3)), or 6 to 4.
#[inline(always)]
unsafe fn winograd_at<S: Simd, const N: usize, const M: usize>(x: [S::V; N]) -> [S::V; M] {
    let mut y = [x[0]; M];
    // SAFETY: the caller's ISA (plain vector arithmetic).
    unsafe {
        if N == 4 {
            // Aᵀ = [[1, 1, 1, 0], [0, 1, -1, -1]].
            y[0] = S::add(S::add(x[0], x[1]), x[2]);
            y[1] = S::sub(S::sub(x[1], x[2]), x[3]);
        } else {
            // Aᵀ = [[1, 1, 1, 1, 1, 0], [0, 1, -1, 2, -2, 0],
            //       [0, 1, 1, 4, 4, 0], [0, 1, -1, 8, -8, 1]].
            let (a, b) = (S::add(x[1], x[2]), S::sub(x[1], x[2]));
            let (c, d) = (S::add(x[3], x[4]), S::sub(x[3], x[4]));
            y[0] = S::add(S::add(x[0], a), c);
            y[1] = S::mul_add(S::splat(2.0), d, b);
            y[2] = S::mul_add(S::splat(4.0), c, a);
            y[3] = S::add(S::mul_add(S::splat(8.0), d, b), x[5]);
        }
    }
    y
}

/// `V = Bᵀ d B` of one Winograd tile of `N` x `N` input pixels, `n`
/// channels from `ch0` (at most one vector), into the tile's `N * N`
/// scratch matrices at `at`; a `None` start is a zero of the padding.
///
/// # Safety
/// The ISA of `S` is present; each start plus `ch0` and `n` values lies
/// inside `src`; each of the first `N * N` of `v`, plus `at`, has `n`
/// values.
#[inline(always)]
unsafe fn winograd_input<S: Simd, const N: usize>(
    src: *const f32,
    starts: &[[Option<usize>; N]; N],
    (ch0, n): (usize, usize),
    v: &[*mut f32; MAX_POSITIONS],
    at: usize,
) {
    // SAFETY: inside the input and the scratch, by the caller.
    unsafe {
        let mut d = [[S::zero(); N]; N];
        for i in 0..N {
            for j in 0..N {
                if let Some(start) = starts[i][j] {
                    d[i][j] = load_channels::<S>(src.add(start + ch0), n);
                }
            }
        }
        // Each column, then each row.
        let mut t = [[S::zero(); N]; N];
        for j in 0..N {
            let mut column = [S::zero(); N];
            for i in 0..N {
                column[i] = d[i][j];
            }
            let column = winograd_bt::<S, N>(column);
            for i in 0..N {
                t[i][j] = column[i];
            }
        }
        for i in 0..N {
            let row = winograd_bt::<S, N>(t[i]);
            for (j, value) in row.into_iter().enumerate() {
                store_channels::<S>(v[i * N + j].add(at), n, value);
            }
        }
    }
}

/// Where a Winograd tile's output transform writes: per output pixel of
/// the tile (row-major) that exists, its output index and residual index.
pub(crate) type WinogradPlace = Option<(usize, Option<usize>)>;

/// `Y = Aᵀ M A` of one Winograd tile, `N` x `N` products to `M` x `M`
/// pixels, `n` channels from `ch0` (at most one vector), plus the bias and
/// the residual, through the ReLU, into the tile's pixels that exist.
///
/// # Safety
/// The ISA of `S` is present; `places` has `M * M` entries; every index
/// with `n` values lies inside its buffer.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn winograd_output<S: Simd, const N: usize, const M: usize>(
    m: &[*const f32; MAX_POSITIONS],
    at: usize,
    bias: *const f32,
    residual: *const f32,
    out: *mut f32,
    places: &[WinogradPlace],
    (ch0, n): (usize, usize),
    relu: bool,
) {
    // SAFETY: inside the scratch, the bias, the residual and `out`, by
    // the caller.
    unsafe {
        let bias = load_channels::<S>(bias, n);
        // Each row's columns, then the rows.
        let mut r = [[S::zero(); M]; N];
        for (i, r) in r.iter_mut().enumerate() {
            let mut row = [S::zero(); N];
            for (j, v) in row.iter_mut().enumerate() {
                *v = load_channels::<S>(m[i * N + j].add(at), n);
            }
            *r = winograd_at::<S, N, M>(row);
        }
        let zero = S::zero();
        for dx in 0..M {
            let mut column = [S::zero(); N];
            for i in 0..N {
                column[i] = r[i][dx];
            }
            let column = winograd_at::<S, N, M>(column);
            for (dy, y) in column.into_iter().enumerate() {
                let Some(Some((out_at, residual_at))) = places.get(dy * M + dx) else {
                    continue;
                };
                let mut y = S::add(y, bias);
                if let (false, Some(at)) = (residual.is_null(), residual_at) {
                    y = S::add(y, load_channels::<S>(residual.add(at + ch0), n));
                }
                if relu {
                    y = S::max(y, zero);
                }
                store_channels::<S>(out.add(out_at + ch0), n, y);
            }
        }
    }
}

/// The kernels of one ISA: each generic kernel inlined into a function
/// compiled with the ISA's features.
macro_rules! instantiate {
    ($module:ident, $simd:ty $(, $feature:literal)?) => {
        mod $module {
            use super::*;

            /// # Safety
            /// As [`super::tile`], the features being present.
            $(#[target_feature(enable = $feature)])?
            pub(super) unsafe fn tile<const P: usize, const V: usize, const STACKED: bool>(
                a: &TileArgs,
            ) {
                unsafe { super::tile::<$simd, P, V, STACKED>(a) }
            }

            /// # Safety
            /// As [`super::pool_row`], the features being present.
            $(#[target_feature(enable = $feature)])?
            pub(super) unsafe fn pool_row(
                top: *const f32,
                row_len: usize,
                out: *mut f32,
                out_stride: usize,
                shape: (usize, usize, usize),
            ) {
                unsafe { super::pool_row::<$simd>(top, row_len, out, out_stride, shape) }
            }

            /// # Safety
            /// As [`super::winograd_input`], the features being present.
            $(#[target_feature(enable = $feature)])?
            pub(super) unsafe fn winograd_input<const N: usize>(
                src: *const f32,
                starts: &[[Option<usize>; N]; N],
                channels: (usize, usize),
                v: &[*mut f32; MAX_POSITIONS],
                at: usize,
            ) {
                unsafe { super::winograd_input::<$simd, N>(src, starts, channels, v, at) }
            }

            /// # Safety
            /// As [`super::winograd_output`], the features being present.
            #[allow(clippy::too_many_arguments)]
            $(#[target_feature(enable = $feature)])?
            pub(super) unsafe fn winograd_output<const N: usize, const M: usize>(
                m: &[*const f32; MAX_POSITIONS],
                at: usize,
                bias: *const f32,
                residual: *const f32,
                out: *mut f32,
                places: &[WinogradPlace],
                channels: (usize, usize),
                relu: bool,
            ) {
                unsafe {
                    super::winograd_output::<$simd, N, M>(
                        m, at, bias, residual, out, places, channels, relu,
                    )
                }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
instantiate!(avx512, Avx512, "avx512f");
#[cfg(target_arch = "x86_64")]
instantiate!(avx2, Avx2, "avx2,fma");
instantiate!(portable, Portable);

/// Calls one ISA's tile for every shape [`max_pixels`] gives it.
macro_rules! tiles {
    ($module:ident, $vectors:expr, $pixels:expr, $stacked:expr, $args:expr;
     $($v:literal => [$($p:literal)*]),*) => {
        match ($vectors, $pixels, $stacked) {
            $($(
                ($v, $p, false) => unsafe { $module::tile::<$p, $v, false>($args) },
                ($v, $p, true) => unsafe { $module::tile::<$p, $v, true>($args) },
            )*)*
            (v, p, _) => debug_assert!(false, "no {} tile of {p} pixels by {v} vectors", stringify!($module)),
        }
    };
}

/// Runs one tile of `pixels` pixels by `vectors` vectors (`stacked`: from
/// several output rows) on `isa`'s kernel.
///
/// # Safety
/// `args` points inside its buffers as [`tile`] needs; the shape is one
/// [`tile_shape`] allows for `isa`.
pub(crate) unsafe fn run_tile(
    isa: Isa,
    vectors: usize,
    pixels: usize,
    stacked: bool,
    args: &TileArgs,
) {
    // SAFETY (the calls): `isa` proves the CPU has the features.
    match isa.name() {
        #[cfg(target_arch = "x86_64")]
        IsaName::Avx512f => tiles!(avx512, vectors, pixels, stacked, args;
            1 => [1 2 3 4 5 6 7 8 9 10 11 12 13 14],
            2 => [1 2 3 4 5 6 7 8 9 10 11 12 13 14],
            4 => [1 2 3 4 5 6]),
        #[cfg(target_arch = "x86_64")]
        IsaName::Avx2Fma => tiles!(avx2, vectors, pixels, stacked, args;
            2 => [1 2 3 4 5 6], 4 => [1 2 3], 8 => [1]),
        // No other ISA's token can be made on this architecture.
        _ => tiles!(portable, vectors, pixels, stacked, args;
            2 => [1 2 3 4 5 6], 4 => [1 2 3], 8 => [1]),
    }
}

/// [`pool_row`] on `isa`.
///
/// # Safety
/// As [`pool_row`].
pub(crate) unsafe fn run_pool_row(
    isa: Isa,
    top: *const f32,
    row_len: usize,
    out: *mut f32,
    out_stride: usize,
    shape: (usize, usize, usize),
) {
    // SAFETY (the calls): `isa` proves the CPU has the features.
    unsafe {
        match isa.name() {
            #[cfg(target_arch = "x86_64")]
            IsaName::Avx512f => avx512::pool_row(top, row_len, out, out_stride, shape),
            #[cfg(target_arch = "x86_64")]
            IsaName::Avx2Fma => avx2::pool_row(top, row_len, out, out_stride, shape),
            _ => portable::pool_row(top, row_len, out, out_stride, shape),
        }
    }
}

/// [`winograd_input`] on `isa`, for every vector of `channels` channels
/// from `ch0`.
///
/// # Safety
/// As [`winograd_input`], for the whole range.
pub(crate) unsafe fn run_winograd_input<const N: usize>(
    isa: Isa,
    src: *const f32,
    starts: &[[Option<usize>; N]; N],
    (ch0, channels): (usize, usize),
    v: &[*mut f32; MAX_POSITIONS],
    at: usize,
) {
    let lanes = isa.lanes();
    for c in (0..channels).step_by(lanes) {
        let part = (ch0 + c, (channels - c).min(lanes));
        // SAFETY (the calls): `isa` proves the CPU has the features; the
        // range is inside the buffers, by the caller.
        unsafe {
            match isa.name() {
                #[cfg(target_arch = "x86_64")]
                IsaName::Avx512f => avx512::winograd_input(src, starts, part, v, at + c),
                #[cfg(target_arch = "x86_64")]
                IsaName::Avx2Fma => avx2::winograd_input(src, starts, part, v, at + c),
                _ => portable::winograd_input(src, starts, part, v, at + c),
            }
        }
    }
}

/// [`winograd_output`] on `isa`, for every vector of `channels` channels
/// from `ch0` (`m` and `bias` at `ch0` already).
///
/// # Safety
/// As [`winograd_output`], for the whole range.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn run_winograd_output<const N: usize, const M: usize>(
    isa: Isa,
    m: &[*const f32; MAX_POSITIONS],
    at: usize,
    bias: *const f32,
    residual: *const f32,
    out: *mut f32,
    places: &[WinogradPlace],
    (ch0, channels): (usize, usize),
    relu: bool,
) {
    let lanes = isa.lanes();
    for c in (0..channels).step_by(lanes) {
        let part = (ch0 + c, (channels - c).min(lanes));
        // SAFETY (the calls): as in `run_winograd_input`.
        unsafe {
            let bias = bias.add(c);
            match isa.name() {
                #[cfg(target_arch = "x86_64")]
                IsaName::Avx512f => avx512::winograd_output::<N, M>(
                    m,
                    at + c,
                    bias,
                    residual,
                    out,
                    places,
                    part,
                    relu,
                ),
                #[cfg(target_arch = "x86_64")]
                IsaName::Avx2Fma => avx2::winograd_output::<N, M>(
                    m,
                    at + c,
                    bias,
                    residual,
                    out,
                    places,
                    part,
                    relu,
                ),
                _ => portable::winograd_output::<N, M>(
                    m,
                    at + c,
                    bias,
                    residual,
                    out,
                    places,
                    part,
                    relu,
                ),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_fill_the_registers_they_have() {
        // AVX-512: 14 x 2 (28 of 32), 6 x 4 (24 + 4 weights + 1).
        assert_eq!(max_pixels(1, 32), 14);
        assert_eq!(max_pixels(2, 32), 14);
        assert_eq!(max_pixels(4, 32), 6);
        // AVX2: 6 x 2 (12 + 2 weights + 1), 3 x 4 (12 + 3 broadcasts + 1).
        assert_eq!(max_pixels(2, 16), 6);
        assert_eq!(max_pixels(4, 16), 3);
        assert_eq!(max_pixels(8, 16), 1);
    }
}
