//! The body of the fuzz target `image_decode`: an image file's bytes
//! through the decoders an image folder uses (PNG, and JPEG with the
//! webcam path's Huffman tables), under a memory cap: a header that claims
//! 10^10 pixels once aborted the process for its allocation.
//!
//! The body must return normally for any input: an error is fine, a panic
//! is a bug, and `fuzz/` runs it with libFuzzer's `-malloc_limit_mb`, so an
//! allocation past the cap is a crash. `fuzz/fuzz_targets/image_decode.rs`
//! is a one-line wrapper; this crate's tests replay the committed corpus
//! through it (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests
//! and under the `fuzzing` feature only, never into the shipped library.

use crate::images::decode_png;
use crate::mjpeg::{MAX_IMAGE_PIXELS, decode_rgb};

/// Target `image_decode`: the bytes as a PNG and as a JPEG. What decodes is
/// within the caps, and its pixels are as many as its size says.
pub fn image_decode(data: &[u8]) {
    for (width, height, rgb) in [decode_png(data), decode_rgb(data)].into_iter().flatten() {
        let pixels = u64::from(width) * u64::from(height);
        assert!(pixels <= MAX_IMAGE_PIXELS, "{width}x{height}");
        assert_eq!(rgb.len() as u64, pixels * 3, "{width}x{height}");
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("image_decode", image_decode)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
