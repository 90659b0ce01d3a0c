#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| exohal_hal::plugin::dynamic::fuzz::plugin_descriptor(data));
