//! The plugin's side of the C ABI: a [`Plugin`] turned into a descriptor
//! and function tables. Every function catches panics, so none unwinds into
//! the host.

use crate::abi::{self, ErrorBuf, Handle, StrRef};
use crate::{Context, HostRef, Kind, ParamValue, Params, Plugin};
use exohal_core::{
    CalibrationStatus, Camera, Classifier, DeviceError, ErrorKind, Frame, Imu, ImuSample, Leg,
    Motor, MotorCommand, MotorFault, PixelFormat, Terrain,
};
use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};

/// A plugin's descriptor with everything it points to. Built once per
/// library (by [`export_plugin!`](crate::export_plugin)) and never moved or
/// freed while the library is loaded.
pub struct Exported {
    descriptor: Box<abi::PluginDescriptor>,
    _strings: Vec<Box<str>>,
    _floats: Vec<Box<[f64]>>,
    _specs: Vec<abi::ParamSpec>,
    _tables: Tables,
}

struct Tables {
    _camera: Option<Box<abi::CameraTable>>,
    _classifier: Option<Box<abi::ClassifierTable>>,
    _imu: Option<Box<abi::ImuTable>>,
    _motor: Option<Box<abi::MotorTable>>,
}

// SAFETY: after construction nothing in an `Exported` is written; its raw
// pointers point into its own boxes and into static strings.
unsafe impl Send for Exported {}
// SAFETY: as above.
unsafe impl Sync for Exported {}

fn table_ptr<T>(table: &Option<Box<T>>) -> *const T {
    table.as_deref().map_or(std::ptr::null(), |t| t as *const T)
}

impl Exported {
    /// The descriptor of `P`.
    pub fn new<P: Plugin>() -> Exported {
        let mut strings: Vec<Box<str>> = Vec::new();
        let mut floats: Vec<Box<[f64]>> = Vec::new();
        let mut keep = |s: &str| -> StrRef {
            let boxed: Box<str> = s.into();
            let r = StrRef::new(&boxed);
            strings.push(boxed);
            r
        };
        let provided: u32 = P::KINDS.iter().fold(0, |bits, k| bits | k.bit());
        let specs: Vec<abi::ParamSpec> = P::parameters()
            .iter()
            .map(|d| {
                let kinds = if d.kinds.is_empty() {
                    provided
                } else {
                    d.kinds.iter().fold(0, |bits, k| bits | k.bit())
                };
                let default = match &d.default {
                    ParamValue::Str(s) => abi::ParamValue {
                        string: keep(s),
                        ..value_to_abi(&d.default)
                    },
                    ParamValue::Floats(v) => {
                        let kept: Box<[f64]> = v.clone().into_boxed_slice();
                        let value = abi::ParamValue {
                            floats: if kept.is_empty() {
                                std::ptr::null()
                            } else {
                                kept.as_ptr()
                            },
                            float_count: kept.len(),
                            ..value_to_abi(&d.default)
                        };
                        floats.push(kept);
                        value
                    }
                    other => value_to_abi(other),
                };
                abi::ParamSpec {
                    name: keep(d.name),
                    doc: keep(d.doc),
                    kinds,
                    default,
                    min: d.min,
                    max: d.max,
                }
            })
            .collect();
        let has = |k: Kind| P::KINDS.contains(&k);
        let tables = Tables {
            _camera: has(Kind::Camera).then(|| {
                Box::new(abi::CameraTable {
                    create: camera_create::<P>,
                    start: start::<dyn Camera + Send>,
                    read: camera_read,
                    stop: stop::<dyn Camera + Send>,
                    destroy: destroy::<dyn Camera + Send>,
                })
            }),
            _classifier: has(Kind::Classifier).then(|| {
                Box::new(abi::ClassifierTable {
                    create: classifier_create::<P>,
                    start: start::<dyn Classifier + Send>,
                    classify: classifier_classify,
                    stop: stop::<dyn Classifier + Send>,
                    destroy: destroy::<dyn Classifier + Send>,
                })
            }),
            _imu: has(Kind::Imu).then(|| {
                Box::new(abi::ImuTable {
                    create: imu_create::<P>,
                    start: start::<dyn Imu + Send>,
                    read: imu_read,
                    stop: stop::<dyn Imu + Send>,
                    destroy: destroy::<dyn Imu + Send>,
                })
            }),
            _motor: has(Kind::Motor).then(|| {
                Box::new(abi::MotorTable {
                    create: motor_create::<P>,
                    start: start::<dyn Motor + Send>,
                    write: motor_write,
                    read: motor_read,
                    stop: stop::<dyn Motor + Send>,
                    destroy: destroy::<dyn Motor + Send>,
                })
            }),
        };
        let mut flags = 0;
        if P::READS_PIXELS {
            flags |= abi::flags::READS_PIXELS;
        }
        if P::HARDWARE {
            flags |= abi::flags::HARDWARE;
        }
        let descriptor = Box::new(abi::PluginDescriptor {
            abi_version: abi::ABI_VERSION,
            struct_size: abi::DESCRIPTOR_SIZE,
            name: StrRef::new(P::NAME),
            version: StrRef::new(P::VERSION),
            summary: StrRef::new(P::SUMMARY),
            kinds: provided,
            flags,
            params: specs.as_ptr(),
            param_count: specs.len(),
            camera: table_ptr(&tables._camera),
            classifier: table_ptr(&tables._classifier),
            imu: table_ptr(&tables._imu),
            motor: table_ptr(&tables._motor),
        });
        Exported {
            descriptor,
            _strings: strings,
            _floats: floats,
            _specs: specs,
            _tables: tables,
        }
    }

    /// [`Exported::new`], or `None` if `P::parameters` panicked (the entry
    /// point then returns null).
    pub fn catching<P: Plugin>() -> Option<Exported> {
        catch_unwind(Exported::new::<P>).ok()
    }

    /// The descriptor, valid as long as `self`.
    pub fn descriptor(&self) -> *const abi::PluginDescriptor {
        &*self.descriptor
    }
}

fn value_to_abi(value: &ParamValue) -> abi::ParamValue {
    let mut v = abi::ParamValue {
        ty: 0,
        boolean: 0,
        integer: 0,
        float: 0.0,
        string: StrRef::EMPTY,
        floats: std::ptr::null(),
        float_count: 0,
    };
    match value {
        ParamValue::Bool(b) => {
            v.ty = abi::param_type::BOOL;
            v.boolean = u8::from(*b);
        }
        ParamValue::Int(i) => {
            v.ty = abi::param_type::INT;
            v.integer = *i;
        }
        ParamValue::Float(f) => {
            v.ty = abi::param_type::FLOAT;
            v.float = *f;
        }
        ParamValue::Str(_) => v.ty = abi::param_type::STRING,
        ParamValue::Floats(_) => v.ty = abi::param_type::FLOATS,
    }
    v
}

/// One device behind a handle. After a panic it is poisoned: every later
/// call fails, and only `destroy` frees it.
struct Device<T: ?Sized> {
    inner: Box<T>,
    poisoned: bool,
    /// A camera's last frame, which its `read` lends to the host.
    frame: Option<Frame>,
}

fn panic_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// Writes `message` into the host's buffer, cut at a character boundary.
///
/// # Safety
/// `error` is null or points to a valid [`ErrorBuf`] whose `ptr[..cap]` is
/// writable.
unsafe fn write_error(error: *mut ErrorBuf, kind: u8, message: &str) {
    // SAFETY: per the function's contract.
    let Some(buf) = (unsafe { error.as_mut() }) else {
        return;
    };
    buf.kind = kind;
    let mut n = message.len().min(buf.cap);
    while !message.is_char_boundary(n) {
        n -= 1;
    }
    if !buf.ptr.is_null() {
        // SAFETY: `n <= cap` bytes fit the host's buffer.
        unsafe { std::ptr::copy_nonoverlapping(message.as_ptr(), buf.ptr, n) };
        buf.len = n;
    } else {
        buf.len = 0;
    }
}

fn kind_code(kind: ErrorKind) -> u8 {
    use abi::error_kind::*;
    match kind {
        ErrorKind::Timeout => TIMEOUT,
        ErrorKind::BadFrame => BAD_FRAME,
        ErrorKind::Busy => BUSY,
        ErrorKind::Disconnected => DISCONNECTED,
        ErrorKind::Config => CONFIG,
        ErrorKind::DeviceFault => DEVICE_FAULT,
        ErrorKind::Unsupported => UNSUPPORTED,
        _ => OTHER,
    }
}

/// Runs `body`, turning its error or panic into a status.
///
/// # Safety
/// As [`write_error`].
unsafe fn guarded(error: *mut ErrorBuf, body: impl FnOnce() -> Result<i32, DeviceError>) -> i32 {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(status)) => status,
        Ok(Err(e)) => {
            // SAFETY: forwarded.
            unsafe { write_error(error, kind_code(e.kind), &e.message) };
            abi::STATUS_ERROR
        }
        Err(payload) => {
            let message = format!("the plugin panicked: {}", panic_message(&*payload));
            // SAFETY: forwarded.
            unsafe { write_error(error, abi::error_kind::OTHER, &message) };
            abi::STATUS_PANIC
        }
    }
}

/// Runs `body` on the device behind `handle`, poisoning it on a panic.
///
/// # Safety
/// `handle` came from this library's `create` for a device of type `T` and
/// was not destroyed; `error` as [`write_error`].
unsafe fn on_device<T: ?Sized>(
    handle: Handle,
    error: *mut ErrorBuf,
    body: impl FnOnce(&mut Device<T>) -> Result<i32, DeviceError>,
) -> i32 {
    // SAFETY: per the contract, the handle is a live Box<Device<T>>, used by
    // one thread at a time.
    let Some(device) = (unsafe { (handle as *mut Device<T>).as_mut() }) else {
        // SAFETY: forwarded.
        unsafe { write_error(error, abi::error_kind::OTHER, "null device handle") };
        return abi::STATUS_ERROR;
    };
    if device.poisoned {
        // SAFETY: forwarded.
        unsafe {
            write_error(
                error,
                abi::error_kind::OTHER,
                "the device panicked earlier and is in error",
            )
        };
        return abi::STATUS_PANIC;
    }
    // SAFETY: forwarded.
    let status = unsafe { guarded(error, || body(device)) };
    if status == abi::STATUS_PANIC {
        device.poisoned = true;
    }
    status
}

/// The parameters and context of a `create` call.
///
/// # Safety
/// `params[..count]` and `info` are valid per the ABI.
unsafe fn inputs(
    params: *const abi::Param,
    count: usize,
    info: *const abi::BuildInfo,
) -> Result<(Params, Context), DeviceError> {
    let bad = |what: &str| DeviceError::new(ErrorKind::Other, format!("host passed {what}"));
    // SAFETY: per the contract.
    let info = unsafe { info.as_ref() }.ok_or_else(|| bad("no build info"))?;
    // SAFETY: the host's strings live for the call.
    let section = unsafe { info.section.as_str() }
        .ok_or_else(|| bad("a section name that is not UTF-8"))?
        .to_string();
    let raw: &[abi::Param] = if count == 0 {
        &[]
    } else if params.is_null() {
        return Err(bad("a null parameter array"));
    } else {
        // SAFETY: per the contract.
        unsafe { std::slice::from_raw_parts(params, count) }
    };
    let mut values = Vec::with_capacity(raw.len());
    for p in raw {
        // SAFETY: the host's strings live for the call.
        let name =
            unsafe { p.name.as_str() }.ok_or_else(|| bad("a parameter name that is not UTF-8"))?;
        let v = p.value;
        let value = match v.ty {
            abi::param_type::BOOL => ParamValue::Bool(v.boolean != 0),
            abi::param_type::INT => ParamValue::Int(v.integer),
            abi::param_type::FLOAT => ParamValue::Float(v.float),
            abi::param_type::STRING => ParamValue::Str(
                // SAFETY: as above.
                unsafe { v.string.as_str() }
                    .ok_or_else(|| bad("a string parameter that is not UTF-8"))?
                    .to_string(),
            ),
            abi::param_type::FLOATS => ParamValue::Floats(if v.float_count == 0 {
                Vec::new()
            } else if v.floats.is_null() {
                return Err(bad(&format!(
                    "parameter {name} with floats at a null pointer"
                )));
            } else {
                // SAFETY: the host's array lives for the call.
                unsafe { std::slice::from_raw_parts(v.floats, v.float_count) }.to_vec()
            }),
            other => return Err(bad(&format!("parameter {name} of unknown type {other}"))),
        };
        values.push((name.to_string(), value));
    }
    let leg = match info.leg {
        0 => Some(Leg::Left),
        1 => Some(Leg::Right),
        _ => None,
    };
    let ctx = Context {
        section: section.clone(),
        leg,
        seed: info.seed,
        pixels_needed: info.pixels_needed != 0,
        host: HostRef(info.host),
    };
    Ok((Params::new(&section, values), ctx))
}

/// A `create` of any kind: `make` builds the device from its inputs.
///
/// # Safety
/// As [`inputs`]; `out` is writable.
unsafe fn create<T: ?Sized>(
    params: *const abi::Param,
    count: usize,
    info: *const abi::BuildInfo,
    out: *mut Handle,
    error: *mut ErrorBuf,
    make: impl FnOnce(&Params, &Context) -> Result<Box<T>, DeviceError>,
) -> i32 {
    // SAFETY: forwarded.
    unsafe {
        guarded(error, || {
            let (params, ctx) = inputs(params, count, info)?;
            let inner = make(&params, &ctx)?;
            let device = Box::new(Device {
                inner,
                poisoned: false,
                frame: None,
            });
            if out.is_null() {
                return Err(DeviceError::new(ErrorKind::Other, "host passed a null out"));
            }
            *out = Box::into_raw(device) as Handle;
            Ok(abi::STATUS_OK)
        })
    }
}

/// The lifecycle calls every kind shares.
trait Lifecycle {
    fn start_device(&mut self) -> Result<(), DeviceError>;
    fn stop_device(&mut self) -> Result<(), DeviceError>;
}

macro_rules! lifecycle {
    ($($t:path),*) => {$(
        impl Lifecycle for dyn $t + Send {
            fn start_device(&mut self) -> Result<(), DeviceError> {
                self.start()
            }
            fn stop_device(&mut self) -> Result<(), DeviceError> {
                self.stop()
            }
        }
    )*};
}
lifecycle!(Camera, Classifier, Imu, Motor);

unsafe extern "C" fn start<T: ?Sized + Lifecycle>(handle: Handle, error: *mut ErrorBuf) -> i32 {
    // SAFETY: the host calls it with a handle of this table's kind.
    unsafe {
        on_device::<T>(handle, error, |d| {
            d.inner.start_device()?;
            Ok(abi::STATUS_OK)
        })
    }
}

unsafe extern "C" fn stop<T: ?Sized + Lifecycle>(handle: Handle, error: *mut ErrorBuf) -> i32 {
    // SAFETY: as in `start`.
    unsafe {
        on_device::<T>(handle, error, |d| {
            d.inner.stop_device()?;
            Ok(abi::STATUS_OK)
        })
    }
}

unsafe extern "C" fn destroy<T: ?Sized>(handle: Handle) {
    if handle.is_null() {
        return;
    }
    // SAFETY: the host destroys each handle once, with this table's kind.
    let device = unsafe { Box::from_raw(handle as *mut Device<T>) };
    // A panicking Drop must not unwind into the host; what it leaks is lost.
    let _ = catch_unwind(AssertUnwindSafe(move || drop(device)));
}

/// The `create` of each kind: [`create`] with the plugin's factory.
macro_rules! creators {
    ($($name:ident => $factory:ident),*) => {$(
        unsafe extern "C" fn $name<P: Plugin>(
            params: *const abi::Param,
            count: usize,
            info: *const abi::BuildInfo,
            out: *mut Handle,
            error: *mut ErrorBuf,
        ) -> i32 {
            // SAFETY: forwarded from the host's call.
            unsafe { create(params, count, info, out, error, P::$factory) }
        }
    )*};
}
creators!(
    camera_create => camera,
    classifier_create => classifier,
    imu_create => imu,
    motor_create => motor
);

unsafe extern "C" fn classifier_classify(
    handle: Handle,
    frame: *const abi::FrameView,
    out: *mut abi::ClassificationOut,
    error: *mut ErrorBuf,
) -> i32 {
    // SAFETY: the host passes a classifier handle, a frame valid for the
    // call and a writable `out`.
    unsafe {
        on_device::<dyn Classifier + Send>(handle, error, |d| {
            let view = frame
                .as_ref()
                .ok_or_else(|| DeviceError::new(ErrorKind::Other, "host passed no frame"))?;
            let data = if view.len == 0 {
                Vec::new()
            } else {
                std::slice::from_raw_parts(view.data, view.len).to_vec()
            };
            let frame = Frame {
                t_ns: view.t_ns,
                width: view.width,
                height: view.height,
                format: if view.format == abi::pixel_format::JPEG {
                    PixelFormat::Jpeg
                } else {
                    PixelFormat::Rgb8
                },
                data,
                truth: Terrain::from_index(usize::from(view.truth)),
                truth_changes: None,
            };
            let c = d.inner.classify(&frame)?;
            *out = abi::ClassificationOut {
                t_ns: c.t_ns,
                terrain: c.terrain as u8,
                confidence: c.confidence,
                probabilities: c.probabilities,
            };
            Ok(abi::STATUS_OK)
        })
    }
}

unsafe extern "C" fn imu_read(
    handle: Handle,
    out: *mut abi::ImuSampleOut,
    error: *mut ErrorBuf,
) -> i32 {
    // SAFETY: the host passes an IMU handle and a writable `out`.
    unsafe {
        on_device::<dyn Imu + Send>(handle, error, |d| match d.inner.read()? {
            Some(ImuSample {
                t_ns,
                hip_flexion_rad,
                hip_velocity_rad_s,
                calibration:
                    CalibrationStatus {
                        system,
                        gyro,
                        accel,
                        mag,
                    },
            }) => {
                *out = abi::ImuSampleOut {
                    t_ns,
                    hip_flexion_rad,
                    hip_velocity_rad_s,
                    calibration: [system, gyro, accel, mag],
                };
                Ok(abi::STATUS_OK)
            }
            None => Ok(abi::STATUS_NONE),
        })
    }
}

unsafe extern "C" fn camera_read(
    handle: Handle,
    out: *mut abi::FrameView,
    error: *mut ErrorBuf,
) -> i32 {
    // SAFETY: the host passes a camera handle and a writable `out`; the
    // frame lent stays in the device until its next call.
    unsafe {
        on_device::<dyn Camera + Send>(handle, error, |d| {
            d.frame = d.inner.read()?;
            match &d.frame {
                Some(f) => {
                    *out = abi::FrameView {
                        t_ns: f.t_ns,
                        width: f.width,
                        height: f.height,
                        format: match f.format {
                            PixelFormat::Rgb8 => abi::pixel_format::RGB8,
                            PixelFormat::Jpeg => abi::pixel_format::JPEG,
                        },
                        truth: f.truth.map_or(abi::NO_TERRAIN, |t| t as u8),
                        data: f.data.as_ptr(),
                        len: f.data.len(),
                    };
                    Ok(abi::STATUS_OK)
                }
                None => Ok(abi::STATUS_NONE),
            }
        })
    }
}

unsafe extern "C" fn motor_write(
    handle: Handle,
    command: abi::MotorCommandIn,
    error: *mut ErrorBuf,
) -> i32 {
    let command = match command.kind {
        abi::motor_command::VELOCITY => MotorCommand::Velocity {
            velocity_rad_s: command.velocity_rad_s,
        },
        _ => MotorCommand::Release,
    };
    // SAFETY: the host passes a motor handle.
    unsafe {
        on_device::<dyn Motor + Send>(handle, error, |d| {
            d.inner.write(command)?;
            Ok(abi::STATUS_OK)
        })
    }
}

unsafe extern "C" fn motor_read(
    handle: Handle,
    out: *mut abi::MotorStateOut,
    error: *mut ErrorBuf,
) -> i32 {
    // SAFETY: the host passes a motor handle and a writable `out`.
    unsafe {
        on_device::<dyn Motor + Send>(handle, error, |d| match d.inner.read()? {
            Some(s) => {
                *out = abi::MotorStateOut {
                    t_ns: s.t_ns,
                    position_rad: s.position_rad,
                    velocity_rad_s: s.velocity_rad_s,
                    current_a: s.current_a,
                    temperature_c: s.temperature_c,
                    fault: fault_code(s.fault),
                };
                Ok(abi::STATUS_OK)
            }
            None => Ok(abi::STATUS_NONE),
        })
    }
}

fn fault_code(fault: MotorFault) -> u8 {
    fault as u8
}
