//! Bodies of the fuzz targets in `fuzz/`, callable on stable Rust: the
//! targets are one-line wrappers, and `tests/fuzz_corpus.rs` replays every
//! committed corpus and crash file through these same functions.
//!
//! Each function must return normally for any input: an error is fine, a
//! panic is a bug.

use crate::phase_csv::{PhaseOptions, run_phase};
use std::io::sink;

/// Target `phase_csv`: the `exohal phase` CSV reader and the estimator
/// behind it.
pub fn phase_csv(data: &[u8]) {
    let _ = run_phase(data, sink(), sink(), &PhaseOptions::default());
}

/// Target `profile`: the profile loader, TOML plus `--set` overrides. The
/// input is the profile text, then optionally a line `---` and one override
/// (`key=value`) per line.
pub fn profile(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (toml, overrides) = text.split_once("\n---\n").unwrap_or((text, ""));
    let overrides: Vec<String> = overrides.lines().map(str::to_string).collect();
    let registry = crate::run::registry();
    let _ = exohal_hal::Profile::parse("fuzz.toml", toml, &overrides, &registry);
}

/// Target `recording`: the MCAP reading path of `exohal replay` and
/// `exohal eval`. Truncated and corrupted files are errors, never panics;
/// whatever reads is then evaluated and re-run.
pub fn recording(data: &[u8]) {
    let Ok(recording) = exohal_hal::recording::Recording::parse(data) else {
        return;
    };
    let _ = crate::eval::evaluate(&recording, None, &mut |_| {});
    let registry = crate::run::registry();
    let _ = crate::replay::check_recording(&recording, "fuzz.mcap", &registry);
}

/// Target `bno055`: the BNO055 UART parsers on both sides of the line.
/// The first byte picks what the driver's reply parser expects (0: a write
/// status; n: a read of n bytes), the rest is what came back; its claims
/// are checked (a reply lies inside the input, after the garbage it
/// reports, and a read's data has the length asked for). The same bytes are
/// then fed to the emulator's request parser in two pieces.
pub fn bno055(data: &[u8]) {
    use exohal_bno055::protocol::{Expect, Parsed, Reply, parse_reply};
    let Some((&selector, received)) = data.split_first() else {
        return;
    };
    let expect = match selector % 129 {
        0 => Expect::Write,
        n => Expect::Read(n),
    };
    match parse_reply(received, expect) {
        Parsed::Incomplete { garbage } => assert!(garbage <= received.len()),
        Parsed::Reply {
            reply,
            garbage,
            consumed,
        } => {
            assert!(garbage < consumed && consumed <= received.len());
            match (reply, expect) {
                (Reply::Data(d), Expect::Read(n)) => {
                    assert_eq!(d.len(), n as usize);
                    assert_eq!(consumed - garbage, 2 + n as usize);
                }
                (Reply::Status(_), _) => assert_eq!(consumed - garbage, 2),
                (Reply::Data(_), Expect::Write) => panic!("data answered a write"),
            }
        }
    }
    let mut emulator = exohal_bno055::emulator::Emulator::new(
        exohal_bno055::emulator::EmulatorConfig::default(),
        Box::new(exohal_bno055::emulator::Swing {
            offset_rad: 0.1,
            amplitude_rad: 0.5,
            frequency_hz: 1.0,
        }),
    );
    let mut out = Vec::new();
    let (a, b) = received.split_at(received.len() / 2);
    emulator.receive(a, 1_000_000, &mut out);
    emulator.receive(b, 30_000_000, &mut out);
    emulator.poll(200_000_000, &mut out);
    for reply in &out {
        assert!(
            matches!(reply.bytes.first(), Some(0xBB | 0xEE)),
            "{:02X?}",
            reply.bytes
        );
    }
}

/// Target `ak60`: the candump line reader and the AK60-6 frame decoders
/// (servo feedback and commands, MIT legacy and V3, in both modes and both
/// position sides) behind `exohal ak60 decode`. Every line of the input is
/// one candump line.
pub fn ak60(data: &[u8]) {
    use crate::ak60_cli::{DecodeOptions, Mode, decode};
    use exohal_ak60::servo::PositionSide;
    for (mode, position_side) in [
        (Mode::Servo, PositionSide::Output),
        (Mode::Mit, PositionSide::Rotor),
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

/// Target `ak60_frame`: one raw CAN frame off the bus, through the
/// driver's feedback decoder and the emulated drive's command parser, for
/// every framing. Byte 0 picks the identifier kind and the driver's
/// options, bytes 1-4 are the identifier (big-endian, masked to its
/// kind), byte 5 the driver id, the rest (up to 8 bytes) the data.
pub fn ak60_frame(data: &[u8]) {
    use exohal_ak60::driver::{DriverConfig, Received, classify};
    use exohal_ak60::emulator::{Ak60Emulator, EmulatorConfig, Firmware};
    use exohal_ak60::servo::PositionSide;
    use exohal_hal::can::{CanFrame, MAX_EXTENDED_ID, MAX_STANDARD_ID};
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

/// Target `camera_frame`: one captured buffer through the camera's frame
/// path: as MJPEG (Huffman tables inserted when missing, decoded, fitted
/// to 64x64) and as a YUYV frame whose size bytes 0-1 give (width, height
/// in 2-pixel and 1-pixel units, at most 64).
pub fn camera_frame(data: &[u8]) {
    use exohal_c920::caps::{Choice, FourCc};
    use exohal_c920::device::decode_and_fit;
    use exohal_c920::resize::Fitter;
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

/// The body of one fuzz target.
pub type Target = fn(&[u8]);

/// Every target, by name, for the corpus replay.
pub const TARGETS: &[(&str, Target)] = &[
    ("phase_csv", phase_csv),
    ("profile", profile),
    ("recording", recording),
    ("bno055", bno055),
    ("ak60", ak60),
    ("ak60_frame", ak60_frame),
    ("camera_frame", camera_frame),
];
