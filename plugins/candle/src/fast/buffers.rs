//! The engine's buffers: 64-byte aligned f32 storage, NHWC activations
//! with a zero border, the stem's per-core band buffers, and the shared
//! output pointer that workers write disjoint parts of.

use candle_core::{DType, Tensor};

/// f32 per 64-byte cache line: the unit of alignment and of the packed
/// weights' channel blocks (16 channels, one AVX-512 register or two AVX2
/// registers).
pub(crate) const LINE: usize = 16;

/// One cache line of f32, 64-byte aligned.
#[repr(C, align(64))]
#[derive(Clone, Copy, Default)]
pub(crate) struct Lane([f32; LINE]);

/// f32 storage aligned to 64 bytes.
pub(crate) struct Aligned {
    pub(crate) lanes: Vec<Lane>,
    pub(crate) len: usize,
}

impl Aligned {
    pub(crate) fn zeros(len: usize) -> Self {
        Self {
            lanes: vec![Lane::default(); len.div_ceil(LINE)],
            len,
        }
    }

    pub(crate) fn as_slice(&self) -> &[f32] {
        // SAFETY: `lanes` holds `len.div_ceil(LINE) * LINE >= len`
        // initialised f32, laid out contiguously (`repr(C)` array).
        unsafe { std::slice::from_raw_parts(self.lanes.as_ptr().cast(), self.len) }
    }

    pub(crate) fn as_mut_slice(&mut self) -> &mut [f32] {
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
    pub(crate) data: Aligned,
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

    pub(crate) fn row_len(&self) -> usize {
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
    pub(crate) fn fill(&mut self, value: impl Fn(usize, usize, usize) -> f32) {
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

/// Per part, a band of a convolution's output rows, for
/// [`super::PackedConv::run_pooled`].
pub struct PoolBands {
    /// Pool rows per band.
    pub(crate) rows: usize,
    /// Values per part.
    pub(crate) band_len: usize,
    pub(crate) data: Aligned,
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
