//! The bodies of the fuzz targets `ak60_frame` (one raw CAN frame through
//! the driver's feedback decoder and the emulated drive's command parser)
//! and `ak60` (a candump log through the decoders of `exohal ak60
//! decode`).
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

/// Target `ak60_frame`: one raw CAN frame off the bus, through the
/// driver's feedback decoder and the emulated drive's command parser, for
/// every framing. Byte 0 picks the identifier kind and the driver's
/// options, bytes 1-4 are the identifier (big-endian, masked to its
/// kind), byte 5 the driver id, the rest (up to 8 bytes) the data.
pub fn ak60_frame(data: &[u8]) {
    use crate::driver::{DriverConfig, Received, classify};
    use crate::emulator::{Ak60Emulator, EmulatorConfig};
    use crate::firmware::Firmware;
    use crate::servo::PositionSide;
    use exohal_hal::transport::can::{CanFrame, MAX_EXTENDED_ID, MAX_STANDARD_ID};
    if data.len() < 6 {
        return;
    }
    let flags = data[0];
    let extended = flags & 1 != 0;
    let raw_id = u32::from_be_bytes([data[1], data[2], data[3], data[4]]);
    let id = raw_id
        & if extended {
            MAX_EXTENDED_ID
        } else {
            MAX_STANDARD_ID
        };
    let payload = &data[6..data.len().min(14)];
    let Some(frame) = CanFrame::new(id, extended, payload) else {
        return;
    };
    for firmware in [Firmware::Servo, Firmware::MitLegacy, Firmware::MitV3] {
        let config = DriverConfig {
            firmware,
            reversed: flags & 2 != 0,
            position_side: if flags & 4 != 0 {
                PositionSide::Rotor
            } else {
                PositionSide::Output
            },
            ..DriverConfig::servo("fuzz", data[5])
        };
        if let Received::Feedback(f) = classify(&frame, &config) {
            assert!(
                f.position_rad.is_finite()
                    && f.velocity_rad_s.is_finite()
                    && f.current_a.is_finite(),
                "{f:?}"
            );
            assert!(f.temperature_c.is_none_or(f64::is_finite), "{f:?}");
        }
        let mut drive = Ak60Emulator::new(EmulatorConfig {
            driver_id: data[5],
            firmware,
            ..EmulatorConfig::default()
        });
        drive.receive(&frame, 0);
        drive.receive(&frame, 1_000_000);
        let _ = drive.advance(50_000_000);
        assert!(drive.position_rad().is_finite() && drive.velocity_rad_s().is_finite());
    }
}

/// Target `ak60`: the candump line reader and the AK60-6 frame decoders
/// (servo feedback and commands, MIT legacy and V3, in both modes and both
/// position sides) behind `exohal ak60 decode`. Every line of the input is
/// one candump line.
pub fn ak60(data: &[u8]) {
    use crate::candump::{DecodeOptions, decode};
    use crate::firmware::ControlMode;
    use crate::servo::PositionSide;
    for (mode, position_side) in [
        (ControlMode::Servo, PositionSide::Output),
        (ControlMode::Mit, PositionSide::Rotor),
    ] {
        let options = DecodeOptions {
            mode,
            position_side,
            ..DecodeOptions::default()
        };
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let counts = decode(data, &mut out, &mut err, &options).unwrap_or_default();
        // One JSON line per frame decoded, one stderr line per one not.
        assert_eq!(
            out.iter().filter(|&&b| b == b'\n').count() as u64,
            counts.decoded
        );
        assert_eq!(
            err.iter().filter(|&&b| b == b'\n').count() as u64,
            counts.not_understood
        );
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("ak60_frame", ak60_frame), ("ak60", ak60)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
