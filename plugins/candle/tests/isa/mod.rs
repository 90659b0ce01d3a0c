//! The fast engine's variants a test runs: the portable one on every CPU,
//! and each ISA variant this CPU has. A variant the CPU lacks is
//! announced as SKIPPED with the CPU's flags; one named in
//! `EXOHAL_REQUIRE_ISA` (a comma list of `avx512f`, `avx2`; `.ci/run` sets
//! it from /proc/cpuinfo) fails the test instead.

use exohal_candle::simd::cpu_flags;
use exohal_candle::{Isa, IsaName};

/// Every variant to run here, portable first.
pub fn variants() -> Vec<Isa> {
    let required = std::env::var("EXOHAL_REQUIRE_ISA").unwrap_or_default();
    let required: Vec<&str> = required
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    for name in &required {
        assert!(
            IsaName::parse(name).is_some(),
            "EXOHAL_REQUIRE_ISA names {name:?}: expected avx512f, avx2 or portable"
        );
    }
    let mut run = vec![Isa::portable()];
    for name in [IsaName::Avx512f, IsaName::Avx2Fma] {
        match Isa::require(name) {
            Ok(isa) => run.push(isa),
            Err(why) => {
                assert!(
                    !required.contains(&name.key()),
                    "EXOHAL_REQUIRE_ISA requires the {} variant, and {why}",
                    name.name()
                );
                announce(name, &why.to_string());
            }
        }
    }
    run
}

/// Says once per test binary and variant that it was skipped.
fn announce(name: IsaName, why: &str) {
    use std::sync::Mutex;
    static SAID: Mutex<Vec<IsaName>> = Mutex::new(Vec::new());
    let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
    if !said.contains(&name) {
        said.push(name);
        eprintln!(
            "SKIPPED {} variant: this CPU has {} ({why})",
            name.name(),
            cpu_flags()
        );
    }
}
