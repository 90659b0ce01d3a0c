//! The body of the fuzz target `camera_frame`: a captured buffer through
//! the camera's frame path (MJPEG and YUYV, decoded and fitted).
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

/// Target `camera_frame`: one captured buffer through the camera's frame
/// path: as MJPEG (Huffman tables inserted when missing, decoded, fitted
/// to 64x64) and as a YUYV frame whose size bytes 0-1 give (width, height
/// in 2-pixel and 1-pixel units, at most 64).
pub fn camera_frame(data: &[u8]) {
    use crate::caps::{Choice, FourCc};
    use crate::device::decode_and_fit;
    use exohal_frames::resize::Fitter;
    let mut fitter = Fitter::new();
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mjpg = Choice {
        fourcc: FourCc::MJPG,
        width: 0,
        height: 0,
        fps: 30.0,
    };
    if decode_and_fit(data, &mjpg, &mut fitter, 64, 64, &mut scratch, &mut out).is_ok() {
        assert_eq!(out.len(), 64 * 64 * 3);
    }
    if data.len() >= 2 {
        let yuyv = Choice {
            fourcc: FourCc::YUYV,
            width: 2 * (1 + data[0] as u32 % 32),
            height: 1 + data[1] as u32 % 64,
            fps: 30.0,
        };
        if decode_and_fit(
            &data[2..],
            &yuyv,
            &mut fitter,
            64,
            64,
            &mut scratch,
            &mut out,
        )
        .is_ok()
        {
            assert_eq!(out.len(), 64 * 64 * 3);
        }
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("camera_frame", camera_frame)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
