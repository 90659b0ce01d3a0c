#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| exohal_bno055::fuzz::bno055(data));
