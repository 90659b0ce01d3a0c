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
    let mut registry = crate::run::registry();
    registry.forbid_libraries();
    let _ = exohal_hal::Profile::parse("fuzz.toml", toml, &overrides, &registry);
}

/// Target `recording`: the MCAP reading path of `exohal replay` and
/// `exohal eval`. Truncated and corrupted files are errors, never panics;
/// whatever reads is then evaluated and re-run.
pub fn recording(data: &[u8]) {
    let Ok(recording) = exohal_hal::recording::Recording::parse(data) else {
        return;
    };
    let _ = crate::eval::evaluate(&mut recording.cursor(), None, &mut |_| {});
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
    ("plugin_descriptor", plugin_descriptor),
];

/// Target `plugin_descriptor`: the host's reading of a plugin descriptor and
/// its checks of profile parameters against the schema it declares.
///
/// The input builds a descriptor whose every pointer points into memory the
/// harness owns, with the lengths and counts the input says, and any
/// header. When the header is not this ABI's, the descriptor is only the 8
/// bytes of its header, so that reading one byte more is out of bounds
/// (the sanitizer of `cargo fuzz` reports it). What remains of the input,
/// when it is TOML, is checked as a profile section for each kind the
/// descriptor declares. A rejection is fine; a panic or an out-of-bounds
/// read is a bug.
pub fn plugin_descriptor(data: &[u8]) {
    use exohal_plugin::abi::{self, StrRef};
    let mut input = Bytes(data);
    let real_header = input.u8() & 1 == 0;
    let (version, size) = if real_header {
        (abi::ABI_VERSION, abi::DESCRIPTOR_SIZE)
    } else {
        (input.u32(), input.u32())
    };
    if version != abi::ABI_VERSION || size != abi::DESCRIPTOR_SIZE {
        let header: Box<[u32; 2]> = Box::new([version, size]);
        // SAFETY: 8 readable bytes; the header check must stop there.
        let read = unsafe {
            exohal_hal::dynamic::read_descriptor(header.as_ptr() as *const abi::PluginDescriptor)
        };
        assert!(read.is_err(), "a foreign header was accepted");
        return;
    }
    // Strings are cut from a pool copied out of the input; a string may
    // also be a null pointer with a length (a lie the host must catch).
    let pool: Vec<u8> = input.take(64).to_vec();
    let string = |input: &mut Bytes<'_>| -> StrRef {
        let (at, len, null) = (input.u8() as usize, input.u8() as usize, input.u8() == 0xff);
        if null {
            return StrRef {
                ptr: std::ptr::null(),
                len: len.max(1),
            };
        }
        let at = at.min(pool.len());
        let len = len.min(pool.len() - at);
        StrRef {
            ptr: pool[at..].as_ptr(),
            len,
        }
    };
    let name = string(&mut input);
    let version_text = string(&mut input);
    let summary = string(&mut input);
    let kinds = input.u8() as u32 & 0x1f;
    let flags = input.u8() as u32 & 0x7;
    let tables = input.u8();
    let count = (input.u8() % 10) as usize;
    let floats: Vec<f64> = (0..8).map(|_| f64::from_bits(input.u64())).collect();
    let specs: Vec<abi::ParamSpec> = (0..count)
        .map(|_| {
            let name = string(&mut input);
            let doc = string(&mut input);
            let kinds = input.u8() as u32 & 0x1f;
            let ty = input.u8() % 7;
            let boolean = input.u8() % 3;
            let integer = input.u64() as i64;
            let float = f64::from_bits(input.u64());
            let text = string(&mut input);
            let float_count = (input.u8() % 9) as usize;
            let min = f64::from_bits(input.u64());
            let max = f64::from_bits(input.u64());
            abi::ParamSpec {
                name,
                doc,
                kinds,
                default: abi::ParamValue {
                    ty,
                    boolean,
                    integer,
                    float,
                    string: text,
                    floats: if float_count == 0 {
                        std::ptr::null()
                    } else {
                        floats.as_ptr()
                    },
                    float_count,
                },
                min,
                max,
            }
        })
        .collect();
    // A count beyond the host's limit must be refused before it is read.
    let param_count = if input.u8() == 0xee {
        exohal_hal::dynamic::MAX_PARAMS + 1
    } else {
        specs.len()
    };
    let table_of = |bit: u8| tables & bit != 0;
    let descriptor = Box::new(abi::PluginDescriptor {
        abi_version: version,
        struct_size: size,
        name,
        version: version_text,
        summary,
        kinds,
        flags,
        params: if specs.is_empty() {
            std::ptr::null()
        } else {
            specs.as_ptr()
        },
        param_count,
        camera: if table_of(1) {
            &fuzz_tables::CAMERA
        } else {
            std::ptr::null()
        },
        classifier: if table_of(2) {
            &fuzz_tables::CLASSIFIER
        } else {
            std::ptr::null()
        },
        imu: if table_of(4) {
            &fuzz_tables::IMU
        } else {
            std::ptr::null()
        },
        motor: if table_of(8) {
            &fuzz_tables::MOTOR
        } else {
            std::ptr::null()
        },
    });
    // SAFETY: a whole descriptor whose pointers all point into `pool`,
    // `specs`, `floats` and the static tables, within their lengths, except
    // the lies the host must refuse before reading (null strings with a
    // length, a parameter count beyond its limit).
    let Ok(manifest) = (unsafe { exohal_hal::dynamic::read_descriptor(&*descriptor) }) else {
        return;
    };
    assert!(!manifest.kinds.is_empty() && !manifest.name.is_empty());
    for (i, p) in manifest.params.iter().enumerate() {
        assert!(manifest.params[..i].iter().all(|q| q.name != p.name));
        assert!(p.kinds.iter().all(|k| manifest.kinds.contains(k)));
    }
    let Some(section) = std::str::from_utf8(input.rest())
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
    else {
        return;
    };
    for kind in &manifest.kinds {
        if let Ok(values) = exohal_hal::dynamic::check_params(&manifest, *kind, &section) {
            let declared = manifest
                .params
                .iter()
                .filter(|p| p.kinds.contains(kind))
                .count();
            assert_eq!(values.len(), declared, "every declared parameter is passed");
        }
    }
}

/// Reads the fuzz input front to back; past its end, zeros.
struct Bytes<'a>(&'a [u8]);

impl<'a> Bytes<'a> {
    fn take(&mut self, n: usize) -> &'a [u8] {
        let (head, tail) = self.0.split_at(n.min(self.0.len()));
        self.0 = tail;
        head
    }
    fn u8(&mut self) -> u8 {
        self.take(1).first().copied().unwrap_or(0)
    }
    fn u32(&mut self) -> u32 {
        let mut b = [0u8; 4];
        let t = self.take(4);
        b[..t.len()].copy_from_slice(t);
        u32::from_le_bytes(b)
    }
    fn u64(&mut self) -> u64 {
        let mut b = [0u8; 8];
        let t = self.take(8);
        b[..t.len()].copy_from_slice(t);
        u64::from_le_bytes(b)
    }
    fn rest(&mut self) -> &'a [u8] {
        self.take(usize::MAX)
    }
}

/// Function tables for fuzzed descriptors: the host only checks that they
/// are there; none is called.
mod fuzz_tables {
    use exohal_plugin::abi::{self, ErrorBuf, Handle};

    unsafe extern "C" fn create(
        _: *const abi::Param,
        _: usize,
        _: *const abi::BuildInfo,
        _: *mut Handle,
        _: *mut ErrorBuf,
    ) -> i32 {
        abi::STATUS_ERROR
    }
    unsafe extern "C" fn lifecycle(_: Handle, _: *mut ErrorBuf) -> i32 {
        abi::STATUS_ERROR
    }
    unsafe extern "C" fn destroy(_: Handle) {}
    unsafe extern "C" fn frame(_: Handle, _: *mut abi::FrameView, _: *mut ErrorBuf) -> i32 {
        abi::STATUS_ERROR
    }
    unsafe extern "C" fn classify(
        _: Handle,
        _: *const abi::FrameView,
        _: *mut abi::ClassificationOut,
        _: *mut ErrorBuf,
    ) -> i32 {
        abi::STATUS_ERROR
    }
    unsafe extern "C" fn sample(_: Handle, _: *mut abi::ImuSampleOut, _: *mut ErrorBuf) -> i32 {
        abi::STATUS_ERROR
    }
    unsafe extern "C" fn write(_: Handle, _: abi::MotorCommandIn, _: *mut ErrorBuf) -> i32 {
        abi::STATUS_ERROR
    }
    unsafe extern "C" fn state(_: Handle, _: *mut abi::MotorStateOut, _: *mut ErrorBuf) -> i32 {
        abi::STATUS_ERROR
    }

    pub static CAMERA: abi::CameraTable = abi::CameraTable {
        create,
        start: lifecycle,
        read: frame,
        stop: lifecycle,
        destroy,
    };
    pub static CLASSIFIER: abi::ClassifierTable = abi::ClassifierTable {
        create,
        start: lifecycle,
        classify,
        stop: lifecycle,
        destroy,
    };
    pub static IMU: abi::ImuTable = abi::ImuTable {
        create,
        start: lifecycle,
        read: sample,
        stop: lifecycle,
        destroy,
    };
    pub static MOTOR: abi::MotorTable = abi::MotorTable {
        create,
        start: lifecycle,
        write,
        read: state,
        stop: lifecycle,
        destroy,
    };
}
