#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| exohal_core::fuzz::controller_tick(data));
