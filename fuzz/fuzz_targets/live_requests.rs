#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| exohal_live::fuzz::live_requests(data));
