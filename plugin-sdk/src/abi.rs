//! The C ABI between exohal and a plugin library, version [`ABI_VERSION`].
//!
//! A library exports one function, [`ENTRY_POINT`], which returns a pointer
//! to a [`PluginDescriptor`] that lives as long as the library is loaded.
//! The descriptor starts with its ABI version and its own size: a host reads
//! those two `u32` first and nothing else unless both are what it expects.
//!
//! Rules on both sides of the boundary:
//!
//! * Only the `#[repr(C)]` types of this module cross it: no Rust trait
//!   objects, no `String`, no `Vec`.
//! * Memory is freed by the side that allocated it. Strings the plugin hands
//!   out ([`StrRef`]) are borrowed: the descriptor's live as long as the
//!   library, a frame's pixels until the next call on the same device. Error
//!   messages are copied into a buffer the host owns ([`ErrorBuf`]).
//! * No panic or unwind crosses the boundary: every function returns a
//!   status ([`STATUS_OK`], ...), and a panic inside the plugin is caught
//!   there and returned as [`STATUS_PANIC`] with its message.
//! * A device handle is used by one thread at a time, but may move between
//!   threads (the host's vision thread, its control thread). `create` may be
//!   called from any thread.
//! * The host never unloads a library while anything made from it lives.

use std::ffi::c_void;

/// The version of this ABI. A host loads only libraries built against the
/// same version; any change to a type of this module changes it.
pub const ABI_VERSION: u32 = 1;

/// The one symbol a plugin library exports, of type [`EntryPoint`].
pub const ENTRY_POINT: &str = "exohal_plugin_descriptor";

/// The type of [`ENTRY_POINT`]: returns the library's descriptor, or null if
/// the plugin could not describe itself.
pub type EntryPoint = unsafe extern "C" fn() -> *const PluginDescriptor;

/// A borrowed UTF-8 string: pointer and length in bytes, no terminating NUL.
/// Null with length 0 is the empty string.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrRef {
    /// The first byte.
    pub ptr: *const u8,
    /// Length in bytes.
    pub len: usize,
}

impl StrRef {
    /// The empty string.
    pub const EMPTY: StrRef = StrRef {
        ptr: std::ptr::null(),
        len: 0,
    };

    /// A reference to `s`, valid as long as `s` is.
    pub fn new(s: &str) -> StrRef {
        StrRef {
            ptr: s.as_ptr(),
            len: s.len(),
        }
    }

    /// The bytes, or `None` for a null pointer with a non-zero length.
    ///
    /// # Safety
    /// `ptr` must point to `len` readable bytes that stay valid and unchanged
    /// for `'a`.
    pub unsafe fn bytes<'a>(&self) -> Option<&'a [u8]> {
        if self.len == 0 {
            return Some(&[]);
        }
        if self.ptr.is_null() || self.len > isize::MAX as usize {
            return None;
        }
        // SAFETY: the caller promises `len` readable bytes at `ptr`.
        Some(unsafe { std::slice::from_raw_parts(self.ptr, self.len) })
    }

    /// The string, or `None` when it is null with a length or not UTF-8.
    ///
    /// # Safety
    /// As [`StrRef::bytes`].
    pub unsafe fn as_str<'a>(&self) -> Option<&'a str> {
        // SAFETY: forwarded to the caller.
        unsafe { self.bytes() }.and_then(|b| std::str::from_utf8(b).ok())
    }
}

/// Device kinds, as bits of [`PluginDescriptor::kinds`] and
/// [`ParamSpec::kinds`].
pub mod kind {
    /// A camera.
    pub const CAMERA: u32 = 1;
    /// A terrain classifier.
    pub const CLASSIFIER: u32 = 2;
    /// A thigh IMU.
    pub const IMU: u32 = 4;
    /// A motor.
    pub const MOTOR: u32 = 8;
    /// Every kind.
    pub const ALL: u32 = CAMERA | CLASSIFIER | IMU | MOTOR;
}

/// Bits of [`PluginDescriptor::flags`].
pub mod flags {
    /// Its classifier reads a frame's pixels (the host renders them).
    pub const READS_PIXELS: u32 = 1;
    /// Its devices are real hardware (or wire-level emulators of it), which
    /// only the real-time runner drives.
    pub const HARDWARE: u32 = 2;
    /// Every flag.
    pub const ALL: u32 = READS_PIXELS | HARDWARE;
}

/// Types of a parameter ([`ParamValue::ty`]).
pub mod param_type {
    /// `true` or `false` ([`ParamValue::boolean`](super::ParamValue::boolean), 0 or 1).
    pub const BOOL: u8 = 1;
    /// A 64-bit signed integer ([`ParamValue::integer`](super::ParamValue::integer)).
    pub const INT: u8 = 2;
    /// A finite 64-bit float ([`ParamValue::float`](super::ParamValue::float)).
    pub const FLOAT: u8 = 3;
    /// A UTF-8 string ([`ParamValue::string`](super::ParamValue::string)).
    pub const STRING: u8 = 4;
    /// An array of finite floats ([`ParamValue::floats`](super::ParamValue::floats),
    /// [`ParamValue::float_count`](super::ParamValue::float_count)); in a profile, an array of numbers, or
    /// of such arrays, taken row by row (a matrix).
    pub const FLOATS: u8 = 5;
}

/// One parameter value; only the field of its type is meaningful.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ParamValue {
    /// Its type, one of [`param_type`].
    pub ty: u8,
    /// For [`param_type::BOOL`]: 0 or 1.
    pub boolean: u8,
    /// For [`param_type::INT`].
    pub integer: i64,
    /// For [`param_type::FLOAT`].
    pub float: f64,
    /// For [`param_type::STRING`].
    pub string: StrRef,
    /// For [`param_type::FLOATS`]: the first value (null when none).
    pub floats: *const f64,
    /// For [`param_type::FLOATS`]: how many.
    pub float_count: usize,
}

/// One parameter a plugin declares: the host accepts no other key in a
/// profile section, checks the type and range, fills in the default, and
/// passes every declared parameter of the kind to `create`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ParamSpec {
    /// The profile key: `[a-z0-9_]`, at most 64 bytes.
    pub name: StrRef,
    /// One line on what it does, with its unit.
    pub doc: StrRef,
    /// The device kinds it applies to ([`kind`] bits, non-zero).
    pub kinds: u32,
    /// Its type and default.
    pub default: ParamValue,
    /// Least value, for numbers and each number of an array (`-inf` for
    /// none).
    pub min: f64,
    /// Greatest value, likewise (`+inf` for none).
    pub max: f64,
}

/// One parameter as passed to `create`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct Param {
    /// The key.
    pub name: StrRef,
    /// Its value, of the declared type.
    pub value: ParamValue,
}

/// The call succeeded.
pub const STATUS_OK: i32 = 0;
/// A `read` found nothing new since the last call; nothing was written.
pub const STATUS_NONE: i32 = 1;
/// The call failed; the plugin wrote the error into the [`ErrorBuf`].
pub const STATUS_ERROR: i32 = 2;
/// The plugin panicked; the message is in the [`ErrorBuf`]. The device is
/// in error and the host only destroys it.
pub const STATUS_PANIC: i32 = 3;

/// Error kinds, as [`ErrorBuf::kind`]: the order of
/// `exohal_core::ErrorKind`.
pub mod error_kind {
    /// No answer in time; retrying may help.
    pub const TIMEOUT: u8 = 0;
    /// A malformed reply or frame; retrying may help.
    pub const BAD_FRAME: u8 = 1;
    /// A transient device status; retrying may help.
    pub const BUSY: u8 = 2;
    /// The device is gone.
    pub const DISCONNECTED: u8 = 3;
    /// Invalid configuration.
    pub const CONFIG: u8 = 4;
    /// The device reports a fault of its own.
    pub const DEVICE_FAULT: u8 = 5;
    /// Not supported.
    pub const UNSUPPORTED: u8 = 6;
    /// Anything else.
    pub const OTHER: u8 = 7;
}

/// Where a plugin writes an error: the host owns `ptr[..cap]`; the plugin
/// copies at most `cap` bytes of UTF-8 there (cut at a character boundary)
/// and sets `len` and `kind`.
#[repr(C)]
#[derive(Debug)]
pub struct ErrorBuf {
    /// One of [`error_kind`].
    pub kind: u8,
    /// Bytes written.
    pub len: usize,
    /// Room at `ptr`.
    pub cap: usize,
    /// The host's buffer.
    pub ptr: *mut u8,
}

/// What the host offers a device: its clock, and the simulated body when the
/// run has one. Valid until the device is destroyed; callable from any
/// thread.
#[repr(C)]
#[derive(Debug)]
pub struct HostServices {
    /// Passed back to every function of this table.
    pub ctx: *const c_void,
    /// The run's time now, ns: the simulated world's in virtual time.
    pub now_ns: unsafe extern "C" fn(ctx: *const c_void) -> u64,
    /// The simulated body's hip flexion angle (rad) and velocity (rad/s) of
    /// leg 0 (left) or 1 (right) into `out[0]` and `out[1]`; returns 1, or 0
    /// when the run has no simulated body.
    pub body_hip: unsafe extern "C" fn(ctx: *const c_void, leg: u8, out: *mut f64) -> u8,
}

/// No leg ([`BuildInfo::leg`]), for cameras and classifiers.
pub const NO_LEG: u8 = 255;

/// Everything `create` gets besides the parameters.
#[repr(C)]
#[derive(Debug)]
pub struct BuildInfo {
    /// The profile section being built (`imu.left`), for messages.
    pub section: StrRef,
    /// 0 left, 1 right, [`NO_LEG`].
    pub leg: u8,
    /// 1 when anything downstream reads a frame's pixels.
    pub pixels_needed: u8,
    /// The run's seed.
    pub seed: u64,
    /// The host's services.
    pub host: *const HostServices,
}

/// Pixel layouts ([`FrameView::format`]).
pub mod pixel_format {
    /// Packed 8-bit RGB, `width * height * 3` bytes.
    pub const RGB8: u8 = 0;
    /// A JPEG bitstream.
    pub const JPEG: u8 = 1;
}

/// No known terrain ([`FrameView::truth`]).
pub const NO_TERRAIN: u8 = 255;

/// A borrowed camera frame.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FrameView {
    /// Acquisition time, ns.
    pub t_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// One of [`pixel_format`].
    pub format: u8,
    /// The true terrain ahead (0 IS, 1 LG, 2 DS) or [`NO_TERRAIN`].
    pub truth: u8,
    /// The pixels.
    pub data: *const u8,
    /// Their length in bytes.
    pub len: usize,
}

/// A classifier's answer.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct ClassificationOut {
    /// Acquisition time of the classified frame, ns.
    pub t_ns: u64,
    /// The predicted class: 0 IS, 1 LG, 2 DS.
    pub terrain: u8,
    /// Its confidence, in [0, 1].
    pub confidence: f32,
    /// Probabilities per class, IS, LG, DS.
    pub probabilities: [f32; 3],
}

/// An IMU reading.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct ImuSampleOut {
    /// Acquisition time, ns.
    pub t_ns: u64,
    /// Hip flexion angle, rad, flexion positive.
    pub hip_flexion_rad: f64,
    /// Its velocity, rad/s.
    pub hip_velocity_rad_s: f64,
    /// Calibration status 0-3: system, gyroscope, accelerometer, magnetometer.
    pub calibration: [u8; 4],
}

/// Motor command kinds ([`MotorCommandIn::kind`]).
pub mod motor_command {
    /// Zero assistance.
    pub const RELEASE: u8 = 0;
    /// Track [`super::MotorCommandIn::velocity_rad_s`].
    pub const VELOCITY: u8 = 1;
}

/// A command for a motor.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct MotorCommandIn {
    /// One of [`motor_command`].
    pub kind: u8,
    /// Output-shaft velocity, rad/s, for [`motor_command::VELOCITY`].
    pub velocity_rad_s: f64,
}

/// A motor's feedback.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct MotorStateOut {
    /// Time it was received, ns.
    pub t_ns: u64,
    /// Output-shaft position, rad.
    pub position_rad: f64,
    /// Output-shaft velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Phase current, A.
    pub current_a: f64,
    /// Drive temperature, °C.
    pub temperature_c: f64,
    /// The drive's error code (0 none, the AK-series codes otherwise).
    pub fault: u8,
}

/// A device made by `create`, owned by the host until `destroy`.
pub type Handle = *mut c_void;

/// Makes a device from `count` parameters at `params` (every declared one of
/// the kind) into `*out`.
pub type CreateFn = unsafe extern "C" fn(
    params: *const Param,
    count: usize,
    info: *const BuildInfo,
    out: *mut Handle,
    error: *mut ErrorBuf,
) -> i32;
/// `start` or `stop`.
pub type LifecycleFn = unsafe extern "C" fn(device: Handle, error: *mut ErrorBuf) -> i32;
/// Frees a device; the handle is not used again.
pub type DestroyFn = unsafe extern "C" fn(device: Handle);

/// The functions of a camera.
#[repr(C)]
#[derive(Debug)]
pub struct CameraTable {
    /// Makes one.
    pub create: CreateFn,
    /// Opens it; may block.
    pub start: LifecycleFn,
    /// The newest frame into `*out` ([`STATUS_OK`]) or [`STATUS_NONE`];
    /// never blocks. The pixels stay valid until the next call on `device`.
    pub read:
        unsafe extern "C" fn(device: Handle, out: *mut FrameView, error: *mut ErrorBuf) -> i32,
    /// Closes it.
    pub stop: LifecycleFn,
    /// Frees it.
    pub destroy: DestroyFn,
}

/// The functions of a classifier.
#[repr(C)]
#[derive(Debug)]
pub struct ClassifierTable {
    /// Makes one.
    pub create: CreateFn,
    /// Loads the model; may block.
    pub start: LifecycleFn,
    /// Classifies `*frame` into `*out`; blocks for the inference.
    pub classify: unsafe extern "C" fn(
        device: Handle,
        frame: *const FrameView,
        out: *mut ClassificationOut,
        error: *mut ErrorBuf,
    ) -> i32,
    /// Releases the model.
    pub stop: LifecycleFn,
    /// Frees it.
    pub destroy: DestroyFn,
}

/// The functions of an IMU.
#[repr(C)]
#[derive(Debug)]
pub struct ImuTable {
    /// Makes one.
    pub create: CreateFn,
    /// Brings the sensor up; may block.
    pub start: LifecycleFn,
    /// The newest sample into `*out` ([`STATUS_OK`]) or [`STATUS_NONE`];
    /// never blocks.
    pub read:
        unsafe extern "C" fn(device: Handle, out: *mut ImuSampleOut, error: *mut ErrorBuf) -> i32,
    /// Stops the sensor.
    pub stop: LifecycleFn,
    /// Frees it.
    pub destroy: DestroyFn,
}

/// The functions of a motor.
#[repr(C)]
#[derive(Debug)]
pub struct MotorTable {
    /// Makes one.
    pub create: CreateFn,
    /// Enables it, released; may block.
    pub start: LifecycleFn,
    /// Sends one command; never blocks.
    pub write:
        unsafe extern "C" fn(device: Handle, command: MotorCommandIn, error: *mut ErrorBuf) -> i32,
    /// The newest feedback into `*out` ([`STATUS_OK`]) or [`STATUS_NONE`];
    /// never blocks.
    pub read:
        unsafe extern "C" fn(device: Handle, out: *mut MotorStateOut, error: *mut ErrorBuf) -> i32,
    /// Releases the motor, then closes it.
    pub stop: LifecycleFn,
    /// Frees it.
    pub destroy: DestroyFn,
}

/// What a library provides. `abi_version` and `struct_size` come first and
/// never move.
#[repr(C)]
#[derive(Debug)]
pub struct PluginDescriptor {
    /// [`ABI_VERSION`] of the library's build.
    pub abi_version: u32,
    /// `size_of::<PluginDescriptor>()` of the library's build.
    pub struct_size: u32,
    /// The name profiles use: `[a-z0-9_-]`, 1 to 64 bytes.
    pub name: StrRef,
    /// Its version.
    pub version: StrRef,
    /// One line on what it is.
    pub summary: StrRef,
    /// The kinds it provides ([`kind`] bits); each has its table below.
    pub kinds: u32,
    /// [`flags`] bits.
    pub flags: u32,
    /// Its parameters.
    pub params: *const ParamSpec,
    /// How many.
    pub param_count: usize,
    /// Camera functions, or null.
    pub camera: *const CameraTable,
    /// Classifier functions, or null.
    pub classifier: *const ClassifierTable,
    /// IMU functions, or null.
    pub imu: *const ImuTable,
    /// Motor functions, or null.
    pub motor: *const MotorTable,
}

/// The size a host of this version expects in
/// [`PluginDescriptor::struct_size`].
pub const DESCRIPTOR_SIZE: u32 = std::mem::size_of::<PluginDescriptor>() as u32;
