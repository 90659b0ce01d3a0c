#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| exohal_analysis::fuzz::phase_csv(data));
