//! The body of the fuzz target `plugin_descriptor`: the host's reading of
//! a plugin library's descriptor and its checks of profile parameters
//! against the schema the descriptor declares.
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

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
            crate::plugin::dynamic::read_descriptor(header.as_ptr() as *const abi::PluginDescriptor)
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
        crate::plugin::dynamic::MAX_PARAMS + 1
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
    let Ok(manifest) = (unsafe { crate::plugin::dynamic::read_descriptor(&*descriptor) }) else {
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
        if let Ok(values) = crate::plugin::dynamic::check_params(&manifest, *kind, &section) {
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

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("plugin_descriptor", plugin_descriptor)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
