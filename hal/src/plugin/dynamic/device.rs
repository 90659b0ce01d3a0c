//! A device made by a plugin library, behind the core device traits: the
//! handle, the error buffer it owns, the host services it was given, and
//! the library, kept loaded as long as the device lives.

use super::Library;
use crate::plugin::BodyMotion;
use crate::transport::clock::RunClock;
use exohal_core::{
    CalibrationStatus, Camera, Classification, Classifier, DeviceError, ErrorKind, Frame, Imu,
    ImuSample, Leg, Motor, MotorCommand, MotorFault, MotorState, PixelFormat, Terrain,
};
use exohal_plugin::abi;
use std::ffi::c_void;
use std::fmt;
use std::sync::Arc;

/// Room for a plugin's error message, bytes.
pub const ERROR_CAPACITY: usize = 1024;

/// What a device's host services read.
pub(super) struct HostState {
    pub(super) clock: RunClock,
    pub(super) body: Option<Arc<dyn BodyMotion>>,
}

pub(super) unsafe extern "C" fn host_now_ns(ctx: *const c_void) -> u64 {
    // SAFETY: `ctx` is the device's HostState, alive until it is destroyed.
    let Some(host) = (unsafe { (ctx as *const HostState).as_ref() }) else {
        return 0;
    };
    host.body
        .as_ref()
        .and_then(|b| b.t_ns())
        .unwrap_or_else(|| host.clock.now_ns())
}

pub(super) unsafe extern "C" fn host_body_hip(ctx: *const c_void, leg: u8, out: *mut f64) -> u8 {
    // SAFETY: as in host_now_ns.
    let Some(host) = (unsafe { (ctx as *const HostState).as_ref() }) else {
        return 0;
    };
    let leg = match leg {
        0 => Leg::Left,
        1 => Leg::Right,
        _ => return 0,
    };
    match (&host.body, out.is_null()) {
        (Some(body), false) => {
            let (angle, velocity) = body.hip(leg);
            // SAFETY: the ABI gives `out` room for two values.
            unsafe {
                *out = angle;
                *out.add(1) = velocity;
            }
            1
        }
        _ => 0,
    }
}

/// Which device, for messages.
#[derive(Clone, Debug)]
pub(super) struct Label {
    pub(super) section: String,
    pub(super) plugin: String,
}

impl fmt::Display for Label {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}] plugin {}", self.section, self.plugin)
    }
}

/// The buffer a device's errors are copied into, made once per device so
/// that calls in the control loop do not allocate.
pub(super) struct ErrorSlot {
    bytes: Box<[u8; ERROR_CAPACITY]>,
    raw: abi::ErrorBuf,
}

// SAFETY: `raw.ptr` points into `bytes`, owned alongside it.
unsafe impl Send for ErrorSlot {}

impl ErrorSlot {
    pub(super) fn new() -> Self {
        let mut bytes = Box::new([0u8; ERROR_CAPACITY]);
        let raw = abi::ErrorBuf {
            kind: abi::error_kind::OTHER,
            len: 0,
            cap: ERROR_CAPACITY,
            ptr: bytes.as_mut_ptr(),
        };
        Self { bytes, raw }
    }

    pub(super) fn as_raw(&mut self) -> *mut abi::ErrorBuf {
        self.raw.len = 0;
        self.raw.cap = ERROR_CAPACITY;
        self.raw.ptr = self.bytes.as_mut_ptr();
        self.raw.kind = abi::error_kind::OTHER;
        &mut self.raw
    }

    pub(super) fn to_device_error(&self, status: i32, label: &Label, call: &str) -> DeviceError {
        let len = self.raw.len.min(ERROR_CAPACITY);
        let message = String::from_utf8_lossy(&self.bytes[..len]);
        let message = if message.is_empty() {
            "no message".into()
        } else {
            message
        };
        match status {
            abi::STATUS_ERROR => {
                DeviceError::new(kind_of(self.raw.kind), format!("{label}: {message}"))
            }
            abi::STATUS_PANIC => {
                DeviceError::new(ErrorKind::Other, format!("{label}: {call}: {message}"))
            }
            other => DeviceError::new(
                ErrorKind::Other,
                format!("{label}: {call} returned unknown status {other}"),
            ),
        }
    }
}

fn kind_of(code: u8) -> ErrorKind {
    use abi::error_kind::*;
    match code {
        TIMEOUT => ErrorKind::Timeout,
        BAD_FRAME => ErrorKind::BadFrame,
        BUSY => ErrorKind::Busy,
        DISCONNECTED => ErrorKind::Disconnected,
        CONFIG => ErrorKind::Config,
        DEVICE_FAULT => ErrorKind::DeviceFault,
        UNSUPPORTED => ErrorKind::Unsupported,
        _ => ErrorKind::Other,
    }
}

/// One device made by a library: its handle, its error buffer, and the
/// library itself, kept loaded while the device lives.
pub(super) struct Instance {
    pub(super) handle: abi::Handle,
    pub(super) error: ErrorSlot,
    pub(super) label: Label,
    /// Set when the plugin panicked: the device is in error for good.
    pub(super) poisoned: bool,
    pub(super) _host: (Box<HostState>, Box<abi::HostServices>),
    pub(super) _library: Arc<Library>,
}

// SAFETY: the ABI lets a handle move between threads (one at a time), and
// the host services it points to are callable from any thread.
unsafe impl Send for Instance {}

impl Instance {
    /// Runs `call` with the handle and the error buffer, and maps its status.
    /// Returns `Ok(true)` for OK, `Ok(false)` for NONE.
    fn call(
        &mut self,
        name: &str,
        call: impl FnOnce(abi::Handle, *mut abi::ErrorBuf) -> i32,
    ) -> Result<bool, DeviceError> {
        if self.poisoned {
            return Err(DeviceError::new(
                ErrorKind::Other,
                format!(
                    "{}: the plugin panicked earlier; the device is in error",
                    self.label
                ),
            ));
        }
        let status = call(self.handle, self.error.as_raw());
        match status {
            abi::STATUS_OK => Ok(true),
            abi::STATUS_NONE => Ok(false),
            other => {
                if other != abi::STATUS_ERROR {
                    self.poisoned = true;
                }
                Err(self.error.to_device_error(other, &self.label, name))
            }
        }
    }

    fn bad_output(&self, what: String) -> DeviceError {
        DeviceError::new(ErrorKind::BadFrame, format!("{}: {what}", self.label))
    }
}

/// What every kind's function table has: `create` and `destroy`.
pub(super) trait KindTable: 'static {
    /// Its `create`.
    fn create(&self) -> abi::CreateFn;
    /// Its `destroy`.
    fn destroy(&self) -> abi::DestroyFn;
}

macro_rules! kind_table {
    ($($t:ty),*) => {$(
        impl KindTable for $t {
            fn create(&self) -> abi::CreateFn {
                self.create
            }
            fn destroy(&self) -> abi::DestroyFn {
                self.destroy
            }
        }
    )*};
}
kind_table!(
    abi::CameraTable,
    abi::ClassifierTable,
    abi::ImuTable,
    abi::MotorTable
);

/// A device of one kind: its instance and its kind's table. The table is
/// `'static` in type only: it lives as long as the library, which
/// `instance` keeps loaded.
pub(super) struct DynamicDevice<T: KindTable> {
    pub(super) instance: Instance,
    pub(super) table: &'static T,
}

impl<T: KindTable> Drop for DynamicDevice<T> {
    fn drop(&mut self) {
        // SAFETY: the handle came from this table's `create` and is
        // destroyed once; the library is still loaded (`instance` holds it).
        unsafe { (self.table.destroy())(self.instance.handle) };
    }
}

/// The table of `kind` from the descriptor, as a reference valid while the
/// library is loaded (the device holds the library).
///
/// # Safety
/// `ptr` is the descriptor's non-null table pointer.
pub(super) unsafe fn table<T>(ptr: *const T) -> &'static T {
    // SAFETY: tables live as long as the library, which every device holds.
    unsafe { &*ptr }
}

macro_rules! lifecycle {
    () => {
        fn start(&mut self) -> Result<(), DeviceError> {
            let f = self.table.start;
            // SAFETY: the handle is this table's, valid until destroy.
            self.instance
                .call("start", |h, e| unsafe { f(h, e) })
                .map(|_| ())
        }

        fn stop(&mut self) -> Result<(), DeviceError> {
            let f = self.table.stop;
            // SAFETY: as in start.
            self.instance
                .call("stop", |h, e| unsafe { f(h, e) })
                .map(|_| ())
        }
    };
}

impl Classifier for DynamicDevice<abi::ClassifierTable> {
    lifecycle!();

    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        let view = abi::FrameView {
            t_ns: frame.t_ns,
            width: frame.width,
            height: frame.height,
            format: match frame.format {
                PixelFormat::Rgb8 => abi::pixel_format::RGB8,
                PixelFormat::Jpeg => abi::pixel_format::JPEG,
            },
            truth: frame.truth.map_or(abi::NO_TERRAIN, |t| t as u8),
            data: frame.data.as_ptr(),
            len: frame.data.len(),
        };
        let mut out = abi::ClassificationOut::default();
        let f = self.table.classify;
        // SAFETY: the frame and `out` outlive the call.
        self.instance
            .call("classify", |h, e| unsafe { f(h, &view, &mut out, e) })?;
        let terrain = Terrain::from_index(usize::from(out.terrain)).ok_or_else(|| {
            self.instance.bad_output(format!(
                "answered terrain {}, expected 0 (IS), 1 (LG) or 2 (DS)",
                out.terrain
            ))
        })?;
        let probabilities_ok = out
            .probabilities
            .iter()
            .chain(std::iter::once(&out.confidence))
            .all(|p| p.is_finite() && (0.0..=1.0).contains(p));
        if !probabilities_ok {
            return Err(self.instance.bad_output(format!(
                "answered confidence {} and probabilities {:?}, expected numbers in [0, 1]",
                out.confidence, out.probabilities
            )));
        }
        Ok(Classification {
            t_ns: out.t_ns,
            terrain,
            confidence: out.confidence,
            probabilities: out.probabilities,
        })
    }
}

impl Imu for DynamicDevice<abi::ImuTable> {
    lifecycle!();

    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let mut out = abi::ImuSampleOut::default();
        let f = self.table.read;
        // SAFETY: `out` outlives the call.
        if !self
            .instance
            .call("read", |h, e| unsafe { f(h, &mut out, e) })?
        {
            return Ok(None);
        }
        let [system, gyro, accel, mag] = out.calibration.map(|c| c.min(3));
        Ok(Some(ImuSample {
            t_ns: out.t_ns,
            hip_flexion_rad: out.hip_flexion_rad,
            hip_velocity_rad_s: out.hip_velocity_rad_s,
            calibration: CalibrationStatus {
                system,
                gyro,
                accel,
                mag,
            },
        }))
    }
}

impl Camera for DynamicDevice<abi::CameraTable> {
    lifecycle!();

    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        let mut out = abi::FrameView {
            t_ns: 0,
            width: 0,
            height: 0,
            format: 0,
            truth: abi::NO_TERRAIN,
            data: std::ptr::null(),
            len: 0,
        };
        let f = self.table.read;
        // SAFETY: `out` outlives the call.
        if !self
            .instance
            .call("read", |h, e| unsafe { f(h, &mut out, e) })?
        {
            return Ok(None);
        }
        let format = match out.format {
            abi::pixel_format::RGB8 => PixelFormat::Rgb8,
            abi::pixel_format::JPEG => PixelFormat::Jpeg,
            other => {
                return Err(self
                    .instance
                    .bad_output(format!("lent a frame of unknown format {other}")));
            }
        };
        let expected = out.width as usize * out.height as usize * 3;
        if format == PixelFormat::Rgb8 && out.len != expected {
            return Err(self.instance.bad_output(format!(
                "lent an RGB frame of {} bytes for {}x{}, expected {expected}",
                out.len, out.width, out.height
            )));
        }
        let data = match (out.len, out.data.is_null()) {
            (0, _) => Vec::new(),
            (_, true) => {
                return Err(self
                    .instance
                    .bad_output(format!("lent {} bytes at a null pointer", out.len)));
            }
            // SAFETY: the plugin lends `len` bytes until its next call on
            // this device; they are copied now.
            (len, false) => unsafe { std::slice::from_raw_parts(out.data, len) }.to_vec(),
        };
        Ok(Some(Frame {
            t_ns: out.t_ns,
            width: out.width,
            height: out.height,
            format,
            data,
            truth: Terrain::from_index(usize::from(out.truth)),
            truth_changes: None,
        }))
    }
}

impl Motor for DynamicDevice<abi::MotorTable> {
    lifecycle!();

    fn write(&mut self, command: MotorCommand) -> Result<(), DeviceError> {
        let command = match command {
            MotorCommand::Release => abi::MotorCommandIn {
                kind: abi::motor_command::RELEASE,
                velocity_rad_s: 0.0,
            },
            MotorCommand::Velocity { velocity_rad_s } => abi::MotorCommandIn {
                kind: abi::motor_command::VELOCITY,
                velocity_rad_s,
            },
        };
        let f = self.table.write;
        // SAFETY: the command is passed by value.
        self.instance
            .call("write", |h, e| unsafe { f(h, command, e) })
            .map(|_| ())
    }

    fn read(&mut self) -> Result<Option<MotorState>, DeviceError> {
        let mut out = abi::MotorStateOut::default();
        let f = self.table.read;
        // SAFETY: `out` outlives the call.
        if !self
            .instance
            .call("read", |h, e| unsafe { f(h, &mut out, e) })?
        {
            return Ok(None);
        }
        Ok(Some(MotorState {
            t_ns: out.t_ns,
            position_rad: out.position_rad,
            velocity_rad_s: out.velocity_rad_s,
            current_a: out.current_a,
            temperature_c: out.temperature_c,
            fault: MotorFault::from_code(out.fault),
        }))
    }
}
