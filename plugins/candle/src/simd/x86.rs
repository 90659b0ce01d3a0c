//! [`Simd`] for x86_64: AVX-512F and AVX2 with FMA, each a thin layer over
//! `std::arch` (one instruction per method).

use super::Simd;
use std::arch::x86_64::*;

/// AVX-512F: 16 lanes in each of 32 `zmm` registers.
#[derive(Clone, Copy)]
pub(crate) struct Avx512;

/// The lanes below `n` (at most 16).
#[inline(always)]
fn mask16(n: usize) -> u16 {
    if n >= 16 { u16::MAX } else { (1u16 << n) - 1 }
}

impl Simd for Avx512 {
    const LANES: usize = 16;
    const REGISTERS: usize = 32;
    const CHEAP_PARTIAL: bool = true;
    type V = __m512;

    #[inline(always)]
    unsafe fn zero() -> Self::V {
        // SAFETY (every method): the caller runs where AVX-512F is
        // present, and the pointers are valid as the trait says.
        unsafe { _mm512_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self::V {
        unsafe { _mm512_load_ps(p) }
    }
    #[inline(always)]
    unsafe fn load_unaligned(p: *const f32) -> Self::V {
        unsafe { _mm512_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn load_first(p: *const f32, n: usize) -> Self::V {
        unsafe { _mm512_maskz_loadu_ps(mask16(n), p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: Self::V) {
        unsafe { _mm512_storeu_ps(p, v) }
    }
    #[inline(always)]
    unsafe fn store_first(p: *mut f32, n: usize, v: Self::V) {
        unsafe { _mm512_mask_storeu_ps(p, mask16(n), v) }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self::V {
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn mul_add(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        unsafe { _mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V {
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V {
        unsafe { _mm512_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V {
        unsafe { _mm512_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn prefetch_l2(p: *const i8) {
        unsafe { _mm_prefetch::<_MM_HINT_T1>(p) }
    }
}

/// AVX2 with FMA: 8 lanes in each of 16 `ymm` registers.
#[derive(Clone, Copy)]
pub(crate) struct Avx2;

/// `vmaskmovps` masks: lanes below `n` set, from a sliding window.
#[inline(always)]
unsafe fn mask8(n: usize) -> __m256i {
    static WINDOW: [i32; 16] = [-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0];
    // SAFETY: 8 - min(n, 8) + 8 <= 16 values; AVX is present (the caller).
    unsafe { _mm256_loadu_si256(WINDOW.as_ptr().add(8 - n.min(8)).cast()) }
}

impl Simd for Avx2 {
    const LANES: usize = 8;
    const REGISTERS: usize = 16;
    // `vmaskmovps` stores are slow on AMD's cores.
    const CHEAP_PARTIAL: bool = false;
    type V = __m256;

    #[inline(always)]
    unsafe fn zero() -> Self::V {
        // SAFETY (every method): the caller runs where AVX2 and FMA are
        // present, and the pointers are valid as the trait says.
        unsafe { _mm256_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self::V {
        unsafe { _mm256_load_ps(p) }
    }
    #[inline(always)]
    unsafe fn load_unaligned(p: *const f32) -> Self::V {
        unsafe { _mm256_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn load_first(p: *const f32, n: usize) -> Self::V {
        // Masked-off lanes are neither read nor faulted on.
        unsafe { _mm256_maskload_ps(p, mask8(n)) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: Self::V) {
        unsafe { _mm256_storeu_ps(p, v) }
    }
    #[inline(always)]
    unsafe fn store_first(p: *mut f32, n: usize, v: Self::V) {
        unsafe { _mm256_maskstore_ps(p, mask8(n), v) }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self::V {
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn mul_add(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        unsafe { _mm256_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V {
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V {
        unsafe { _mm256_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V {
        unsafe { _mm256_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn prefetch_l2(p: *const i8) {
        unsafe { _mm_prefetch::<_MM_HINT_T1>(p) }
    }
    #[inline(always)]
    unsafe fn barrier() {
        // An empty asm that may touch memory: loads stay on their side.
        unsafe { std::arch::asm!("", options(nostack, preserves_flags)) }
    }
}
