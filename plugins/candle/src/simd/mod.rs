//! The vector instructions the fast engine is written in: one small trait,
//! [`Simd`], that every kernel ([`crate::fast::kernels`], the Winograd
//! transforms) is generic over, and one implementation per instruction
//! set.
//!
//! * [`x86::Avx512`]: 16 lanes, 32 registers, masked loads and stores.
//! * [`x86::Avx2`]: 8 lanes, 16 registers (AVX2 and FMA), masked through
//!   `vmaskmovps`.
//! * [`portable::Portable`]: plain `[f32; 8]` arrays with 16 "registers",
//!   the tiles of AVX2: every machine runs it in the tests, and other
//!   architectures build it (no x86 item in it). Its multiply-add is
//!   `f32::mul_add`, fused as the hardware's is, so for the same order of
//!   arithmetic its results equal the ISA variants' bit for bit.
//!
//! The methods are `#[inline(always)]` and carry no target feature: they
//! are inlined into the `#[target_feature]` wrappers of
//! [`crate::fast::kernels`], where the intrinsics compile to single
//! instructions. Which implementation runs is chosen once, when a network
//! is built, as an [`Isa`]: a token only [`Isa::detect`] and
//! [`Isa::require`] make, so holding one proves the CPU has its features.

pub(crate) mod portable;
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86;

/// One instruction set's vectors of f32.
///
/// # Safety
/// Every method may use instructions of the implementation's ISA: call it
/// only where an [`Isa`] of that kind proves the CPU has them (inside the
/// kernels' `#[target_feature]` wrappers). Pointers are read and written
/// as the method says, and must be valid for it.
pub(crate) trait Simd: Copy {
    /// f32 per vector.
    const LANES: usize;
    /// Vector registers: a kernel tile keeps its accumulators, a step's
    /// weights or broadcasts, and one more within them.
    const REGISTERS: usize;
    /// Whether [`Self::load_first`] and [`Self::store_first`] cost what a
    /// whole load and store do (AVX-512's masks): then kernels use them
    /// for every vector, with no branch on the count.
    const CHEAP_PARTIAL: bool;
    /// One vector.
    type V: Copy;
    /// All lanes zero.
    unsafe fn zero() -> Self::V;
    /// `LANES` values at `p`, aligned to the vector's size.
    unsafe fn load(p: *const f32) -> Self::V;
    /// `LANES` values at `p`, any alignment.
    unsafe fn load_unaligned(p: *const f32) -> Self::V;
    /// The first `n` (at most `LANES`) values at `p`, zero in the other
    /// lanes; nothing past them is read.
    unsafe fn load_first(p: *const f32, n: usize) -> Self::V;
    /// All lanes to `p`, any alignment.
    unsafe fn store(p: *mut f32, v: Self::V);
    /// The first `n` (at most `LANES`) lanes to `p`; nothing past them is
    /// written.
    unsafe fn store_first(p: *mut f32, n: usize, v: Self::V);
    /// `x` in every lane.
    unsafe fn splat(x: f32) -> Self::V;
    /// `a * b + c`, rounded once.
    unsafe fn mul_add(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V;
    /// Lane-wise maximum (no NaN reaches it: the values are finite).
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
    /// A hint to bring the cache line at `p` into L2; `p` is never read.
    unsafe fn prefetch_l2(p: *const i8);
    /// Where an implementation says so, keeps the compiler from moving
    /// loads across this point (emitting nothing): called between the
    /// steps of a kernel tile. AVX2's is an empty `asm!` (its 6 x 2 tile
    /// ran no slower with it, within this machine's drift); the default,
    /// AVX-512's, does nothing (there it slowed the 14 x 2 tile by a
    /// third).
    #[inline(always)]
    unsafe fn barrier() {}
}

/// An instruction set the fast engine has kernels for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum IsaName {
    /// AVX-512F: 16 lanes, 32 registers.
    Avx512f,
    /// AVX2 with FMA: 8 lanes, 16 registers.
    Avx2Fma,
    /// Plain arrays, any CPU: for the tests and other architectures.
    Portable,
}

impl IsaName {
    /// Every variant, fastest first.
    pub const ALL: [IsaName; 3] = [IsaName::Avx512f, IsaName::Avx2Fma, IsaName::Portable];

    /// Its name in reports: `avx512f`, `avx2+fma`, `portable`.
    pub fn name(self) -> &'static str {
        match self {
            IsaName::Avx512f => "avx512f",
            IsaName::Avx2Fma => "avx2+fma",
            IsaName::Portable => "portable",
        }
    }

    /// Its name in `classifier.isa` and `EXOHAL_REQUIRE_ISA`: `avx512f`,
    /// `avx2`, `portable`.
    pub fn key(self) -> &'static str {
        match self {
            IsaName::Avx512f => "avx512f",
            IsaName::Avx2Fma => "avx2",
            IsaName::Portable => "portable",
        }
    }

    /// From [`Self::key`] (or [`Self::name`]).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|isa| s == isa.key() || s == isa.name())
    }

    /// Whether this CPU has the features the variant needs.
    pub fn on_this_cpu(self) -> bool {
        match self {
            IsaName::Portable => true,
            #[cfg(target_arch = "x86_64")]
            IsaName::Avx512f => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            IsaName::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

impl std::fmt::Display for IsaName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A proof that this CPU runs one [`IsaName`]'s kernels: made only by
/// checking the CPU, carried by every packed convolution, so that no
/// kernel call checks (or silently skips) again.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Isa(IsaName);

impl Isa {
    /// The fastest vector ISA this CPU has (AVX-512F, else AVX2 with
    /// FMA), or None: then the plugin runs candle's stock path, as the
    /// portable variant is for the tests (and asked for by name).
    pub fn detect() -> Option<Isa> {
        [IsaName::Avx512f, IsaName::Avx2Fma]
            .into_iter()
            .find(|isa| isa.on_this_cpu())
            .map(Isa)
    }

    /// `name`'s kernels, or an error naming what this CPU has.
    pub fn require(name: IsaName) -> Result<Isa, crate::error::PackError> {
        if name.on_this_cpu() {
            Ok(Isa(name))
        } else {
            Err(crate::error::PackError::Isa {
                isa: name.name(),
                needs: match name {
                    IsaName::Avx512f => "AVX-512F",
                    IsaName::Avx2Fma => "AVX2 and FMA",
                    IsaName::Portable => "nothing",
                },
                cpu: cpu_flags(),
            })
        }
    }

    /// The portable variant, which every CPU runs.
    pub fn portable() -> Isa {
        Isa(IsaName::Portable)
    }

    /// Every variant this CPU runs, fastest first (portable last).
    pub fn all_on_this_cpu() -> Vec<Isa> {
        IsaName::ALL
            .into_iter()
            .filter(|isa| isa.on_this_cpu())
            .map(Isa)
            .collect()
    }

    /// Which it is.
    pub fn name(self) -> IsaName {
        self.0
    }

    /// f32 per vector.
    pub fn lanes(self) -> usize {
        match self.0 {
            IsaName::Avx512f => 16,
            IsaName::Avx2Fma => 8,
            IsaName::Portable => portable::Portable::LANES,
        }
    }

    /// Vector registers a kernel tile may fill.
    pub fn registers(self) -> usize {
        match self.0 {
            IsaName::Avx512f => 32,
            IsaName::Avx2Fma => 16,
            IsaName::Portable => portable::Portable::REGISTERS,
        }
    }
}

/// The vector features of this CPU that the engine cares about, as
/// `/proc/cpuinfo` spells them (`avx512f, avx2, fma`; `none` without any).
pub fn cpu_flags() -> String {
    #[cfg(target_arch = "x86_64")]
    let flags: Vec<&str> = [
        ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
        ("avx2", std::arch::is_x86_feature_detected!("avx2")),
        ("fma", std::arch::is_x86_feature_detected!("fma")),
    ]
    .into_iter()
    .filter_map(|(name, has)| has.then_some(name))
    .collect();
    #[cfg(not(target_arch = "x86_64"))]
    let flags: Vec<&str> = Vec::new();
    if flags.is_empty() {
        format!("none of avx512f, avx2, fma ({})", std::env::consts::ARCH)
    } else {
        flags.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_isa_token_describes_its_implementation() {
        assert_eq!(Isa::portable().lanes(), portable::Portable::LANES);
        assert_eq!(Isa::portable().registers(), portable::Portable::REGISTERS);
        #[cfg(target_arch = "x86_64")]
        {
            let (avx512, avx2) = (Isa(IsaName::Avx512f), Isa(IsaName::Avx2Fma));
            assert_eq!(avx512.lanes(), x86::Avx512::LANES);
            assert_eq!(avx512.registers(), x86::Avx512::REGISTERS);
            assert_eq!(avx2.lanes(), x86::Avx2::LANES);
            assert_eq!(avx2.registers(), x86::Avx2::REGISTERS);
        }
    }

    #[test]
    fn names_read_back_and_a_missing_isa_names_the_cpus_flags() {
        for isa in IsaName::ALL {
            assert_eq!(IsaName::parse(isa.key()), Some(isa));
            assert_eq!(IsaName::parse(isa.name()), Some(isa));
        }
        assert_eq!(IsaName::parse("neon"), None);
        // The portable variant runs anywhere; the others where detected.
        assert!(Isa::require(IsaName::Portable).is_ok());
        for isa in [IsaName::Avx512f, IsaName::Avx2Fma] {
            match Isa::require(isa) {
                Ok(token) => assert!(isa.on_this_cpu() && token.name() == isa),
                Err(e) => assert!(
                    matches!(e, crate::error::PackError::Isa { .. }) && !isa.on_this_cpu(),
                    "{e}"
                ),
            }
        }
        let all = Isa::all_on_this_cpu();
        assert_eq!(all.last(), Some(&Isa::portable()));
        assert_eq!(
            Isa::detect(),
            all.first().copied().filter(|i| *i != Isa::portable())
        );
    }

    /// Every method of every implementation this CPU runs, lane by lane,
    /// against plain f32 arithmetic (FMA against `mul_add`, bit for bit).
    #[test]
    fn every_implementation_computes_what_its_lanes_say() {
        fn check<S: Simd>(name: &str) {
            let a: Vec<f32> = (0..S::LANES).map(|i| i as f32 * 0.37 - 1.1).collect();
            let b: Vec<f32> = (0..S::LANES).map(|i| 2.3 - i as f32 * 0.51).collect();
            let c: Vec<f32> = (0..S::LANES).map(|i| (i as f32).sin()).collect();
            let lanes = |v: S::V| {
                let mut out = vec![0.0f32; S::LANES];
                // SAFETY: `out` has LANES values; the CPU runs S (checked by
                // the caller).
                unsafe { S::store(out.as_mut_ptr(), v) };
                out
            };
            // 64-byte aligned copies for the aligned load.
            #[repr(align(64))]
            struct Line([f32; 16]);
            let mut aligned = Line([0.0; 16]);
            aligned.0[..S::LANES].copy_from_slice(&a);
            // SAFETY: the CPU runs S; every pointer has LANES values.
            unsafe {
                let (va, vb, vc) = (
                    S::load(aligned.0.as_ptr()),
                    S::load_unaligned(b.as_ptr()),
                    S::load_unaligned(c.as_ptr()),
                );
                let fused: Vec<f32> = (0..S::LANES).map(|i| a[i].mul_add(b[i], c[i])).collect();
                assert_eq!(lanes(S::mul_add(va, vb, vc)), fused, "{name} mul_add");
                let sum: Vec<f32> = (0..S::LANES).map(|i| a[i] + b[i]).collect();
                assert_eq!(lanes(S::add(va, vb)), sum, "{name} add");
                let difference: Vec<f32> = (0..S::LANES).map(|i| a[i] - b[i]).collect();
                assert_eq!(lanes(S::sub(va, vb)), difference, "{name} sub");
                let max: Vec<f32> = (0..S::LANES).map(|i| a[i].max(b[i])).collect();
                assert_eq!(lanes(S::max(va, vb)), max, "{name} max");
                assert_eq!(lanes(S::splat(0.5)), vec![0.5; S::LANES], "{name} splat");
                assert_eq!(lanes(S::zero()), vec![0.0; S::LANES], "{name} zero");
                for n in 0..=S::LANES {
                    let first = lanes(S::load_first(a.as_ptr(), n));
                    let want: Vec<f32> = (0..S::LANES)
                        .map(|i| if i < n { a[i] } else { 0.0 })
                        .collect();
                    assert_eq!(first, want, "{name} load_first {n}");
                    let mut out = vec![-9.0f32; S::LANES];
                    S::store_first(out.as_mut_ptr(), n, va);
                    let want: Vec<f32> = (0..S::LANES)
                        .map(|i| if i < n { a[i] } else { -9.0 })
                        .collect();
                    assert_eq!(out, want, "{name} store_first {n}");
                }
                S::prefetch_l2(a.as_ptr().cast());
            }
        }
        check::<portable::Portable>("portable");
        #[cfg(target_arch = "x86_64")]
        {
            if IsaName::Avx512f.on_this_cpu() {
                #[target_feature(enable = "avx512f")]
                fn avx512() {
                    check::<x86::Avx512>("avx512f");
                }
                // SAFETY: AVX-512F was detected.
                unsafe { avx512() };
            }
            if IsaName::Avx2Fma.on_this_cpu() {
                #[target_feature(enable = "avx2,fma")]
                fn avx2() {
                    check::<x86::Avx2>("avx2");
                }
                // SAFETY: AVX2 and FMA were detected.
                unsafe { avx2() };
            }
        }
    }
}
