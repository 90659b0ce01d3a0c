//! A V4L2 camera (the C920, or any UVC webcam) as a [`Camera`]: format,
//! size and rate negotiated from what the driver enumerates and checked
//! against what it actually set, the profile's controls set, MMAP
//! streaming on a thread of its own that decodes each frame (MJPEG or
//! YUYV) and fits it to the classifier's input. Newest frame wins; no frame
//! for `stall_timeout` is an error of `read`, and so is a device that went
//! away (unplugged): never a hang.

use crate::caps::{Capabilities, Choice, FourCc, Mode, Request};
use exohal_core::{Camera, DeviceError, ErrorKind, Frame, PixelFormat};
use exohal_frames::mjpeg::{self, FrameError};
use exohal_frames::resize::Fitter;
use exohal_frames::yuyv;
use exohal_hal::RunClock;
use exohal_hal::transport::clock::monotonic_ns;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;
use v4l::buffer::Type;
use v4l::frameinterval::FrameIntervalEnum;
use v4l::framesize::FrameSizeEnum;
use v4l::io::traits::CaptureStream;
use v4l::prelude::*;
use v4l::video::Capture;

/// A V4L2 control the profile may set, by the name `v4l2-ctl` uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControlName {
    /// The name (`exposure_dynamic_framerate`).
    pub name: &'static str,
    /// The V4L2 control id (`linux/v4l2-controls.h`).
    pub id: u32,
    /// What it does.
    pub help: &'static str,
}

/// The controls that matter on the belt camera.
pub const CONTROLS: [ControlName; 8] = [
    ControlName {
        name: "auto_exposure",
        id: 0x009a_0901,
        help: "1 manual, 3 aperture priority (auto)",
    },
    ControlName {
        name: "exposure_time_absolute",
        id: 0x009a_0902,
        help: "3-2047, in 100 µs",
    },
    ControlName {
        name: "exposure_dynamic_framerate",
        id: 0x009a_0903,
        help: "0: keep the frame rate in low light",
    },
    ControlName {
        name: "focus_absolute",
        id: 0x009a_090a,
        help: "0-250, step 5",
    },
    ControlName {
        name: "focus_automatic_continuous",
        id: 0x009a_090c,
        help: "0 off, 1 on",
    },
    ControlName {
        name: "white_balance_automatic",
        id: 0x0098_090c,
        help: "0 off, 1 on",
    },
    ControlName {
        name: "white_balance_temperature",
        id: 0x0098_091a,
        help: "K, with white balance automatic off",
    },
    ControlName {
        name: "power_line_frequency",
        id: 0x0098_0918,
        help: "0 off, 1 50 Hz, 2 60 Hz",
    },
];

/// The control called `name`.
pub fn control(name: &str) -> Option<ControlName> {
    CONTROLS.iter().copied().find(|c| c.name == name)
}

/// What the camera is asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct V4l2Config {
    /// The device (`/dev/video0`, better a `/dev/v4l/by-id/...` name).
    pub device: String,
    /// Format, size and rate wanted.
    pub request: Request,
    /// MMAP buffers.
    pub buffers: u32,
    /// Controls to set, in order: (control, value).
    pub controls: Vec<(ControlName, i64)>,
    /// No frame for this long is an error.
    pub stall_timeout: Duration,
    /// Frames are fitted to this size (the classifier's input), pixels.
    pub output_width: u32,
    /// Height.
    pub output_height: u32,
}

/// What a started camera settled on.
#[derive(Clone, Debug, PartialEq)]
pub struct Negotiated {
    /// The driver's name for the device (`Logitech HD Pro Webcam C920`).
    pub card: String,
    /// The mode set, as the driver read it back.
    pub choice: Choice,
}

#[derive(Default)]
struct Slot {
    latest: Option<Frame>,
    last_frame_ns: Option<u64>,
    error: Option<DeviceError>,
    frames: u64,
    bad_frames: u64,
    last_bad: Option<String>,
}

struct Running {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// The V4L2 camera.
pub struct V4l2Camera {
    config: V4l2Config,
    clock: RunClock,
    slot: Arc<Mutex<Slot>>,
    running: Option<Running>,
    negotiated: Option<Negotiated>,
}

fn lock(slot: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    slot.lock().unwrap_or_else(|p| p.into_inner())
}

fn io_error(device: &str, what: &str, e: &std::io::Error) -> DeviceError {
    let (kind, hint) = match e.raw_os_error() {
        Some(libc::ENOENT) | Some(libc::ENODEV) | Some(libc::ENXIO) => (
            ErrorKind::Disconnected,
            " (is the camera plugged in? `exohal camera list` lists the devices)",
        ),
        Some(libc::EACCES) | Some(libc::EPERM) => {
            (ErrorKind::Config, " (is the user in the video group?)")
        }
        Some(libc::EBUSY) => (ErrorKind::Busy, " (another program has the camera open)"),
        _ => (ErrorKind::Other, ""),
    };
    DeviceError::new(kind, format!("{device}: {what}: {e}{hint}"))
}

/// Enumerates what `device` offers (discrete sizes and intervals; stepwise
/// ranges contribute their ends).
pub fn enumerate(device: &Device) -> std::io::Result<Capabilities> {
    let mut caps = Capabilities::default();
    for format in device.enum_formats()? {
        let fourcc = FourCc(format.fourcc.repr);
        for size in device.enum_framesizes(format.fourcc)? {
            let sizes: Vec<(u32, u32)> = match size.size {
                FrameSizeEnum::Discrete(d) => vec![(d.width, d.height)],
                FrameSizeEnum::Stepwise(s) => {
                    vec![(s.min_width, s.min_height), (s.max_width, s.max_height)]
                }
            };
            for (width, height) in sizes {
                let mut fps = Vec::new();
                for interval in device.enum_frameintervals(format.fourcc, width, height)? {
                    let frac = match interval.interval {
                        FrameIntervalEnum::Discrete(f) => f,
                        FrameIntervalEnum::Stepwise(s) => s.min,
                    };
                    if frac.numerator > 0 {
                        fps.push(frac.denominator as f64 / frac.numerator as f64);
                    }
                }
                caps.modes.push(Mode {
                    fourcc,
                    width,
                    height,
                    fps,
                });
            }
        }
    }
    Ok(caps)
}

/// Decodes one captured buffer of `choice`'s format and fits it into
/// `out` (`width` x `height` RGB8).
pub fn decode_and_fit(
    data: &[u8],
    choice: &Choice,
    fitter: &mut Fitter,
    width: u32,
    height: u32,
    scratch: &mut Vec<u8>,
    out: &mut Vec<u8>,
) -> Result<(), FrameError> {
    if choice.fourcc == FourCc::MJPG {
        let (w, h, rgb) = mjpeg::decode_rgb(data)?;
        fitter.fit(&rgb, w, h, width, height, out)
    } else if choice.fourcc == FourCc::YUYV {
        yuyv::to_rgb(data, choice.width, choice.height, scratch)?;
        fitter.fit(scratch, choice.width, choice.height, width, height, out)
    } else {
        Err(FrameError::NoDecoder(choice.fourcc.to_string()))
    }
}

impl V4l2Camera {
    /// A camera, not started, stamping frames on `clock`.
    pub fn new(config: V4l2Config, clock: RunClock) -> Self {
        Self {
            config,
            clock,
            slot: Arc::new(Mutex::new(Slot::default())),
            running: None,
            negotiated: None,
        }
    }

    /// What `start` settled on.
    pub fn negotiated(&self) -> Option<&Negotiated> {
        self.negotiated.as_ref()
    }

    /// Frames delivered and frames that did not decode so far.
    pub fn counts(&self) -> (u64, u64) {
        let s = lock(&self.slot);
        (s.frames, s.bad_frames)
    }

    fn open(&mut self) -> Result<(Device, Choice), DeviceError> {
        let path = self.config.device.clone();
        let device = Device::with_path(&path).map_err(|e| io_error(&path, "cannot open", &e))?;
        let card = device
            .query_caps()
            .map(|c| c.card)
            .map_err(|e| io_error(&path, "not a V4L2 device", &e))?;
        let caps = enumerate(&device).map_err(|e| io_error(&path, "enumerating formats", &e))?;
        let choice = caps
            .negotiate(&self.config.request)
            .map_err(|m| DeviceError::new(ErrorKind::Config, format!("{path} ({card}): {m}")))?;
        let mut format = device
            .format()
            .map_err(|e| io_error(&path, "reading the format", &e))?;
        format.width = choice.width;
        format.height = choice.height;
        format.fourcc = v4l::FourCC::new(&choice.fourcc.0);
        let set = device
            .set_format(&format)
            .map_err(|e| io_error(&path, "setting the format", &e))?;
        if set.fourcc.repr != choice.fourcc.0
            || set.width != choice.width
            || set.height != choice.height
        {
            return Err(DeviceError::new(
                ErrorKind::Config,
                format!(
                    "{path} ({card}): asked for {} {}x{}, the driver set {} {}x{}",
                    choice.fourcc,
                    choice.width,
                    choice.height,
                    FourCc(set.fourcc.repr),
                    set.width,
                    set.height
                ),
            ));
        }
        let fps_den = (choice.fps * 1000.0).round() as u32;
        let params = device
            .set_params(&v4l::video::capture::Parameters::new(v4l::Fraction::new(
                1000, fps_den,
            )))
            .map_err(|e| io_error(&path, "setting the frame rate", &e))?;
        let got_fps = params.interval.denominator as f64 / params.interval.numerator.max(1) as f64;
        if (got_fps - choice.fps).abs() > 0.5 {
            return Err(DeviceError::new(
                ErrorKind::Config,
                format!(
                    "{path} ({card}): asked for {} fps, the driver set {got_fps:.2}",
                    choice.fps
                ),
            ));
        }
        for (control, value) in &self.config.controls {
            device
                .set_control(v4l::control::Control {
                    id: control.id,
                    value: v4l::control::Value::Integer(*value),
                })
                .map_err(|e| io_error(&path, &format!("setting {} = {value}", control.name), &e))?;
        }
        self.negotiated = Some(Negotiated {
            card,
            choice: Choice {
                fps: got_fps,
                ..choice
            },
        });
        Ok((
            device,
            Choice {
                fps: got_fps,
                ..choice
            },
        ))
    }
}

/// The capture thread: frames in, decoded and fitted, the newest into the
/// slot, until `stop` or an error.
fn capture(
    device: Device,
    choice: Choice,
    config: V4l2Config,
    clock: RunClock,
    slot: Arc<Mutex<Slot>>,
    stop: Arc<AtomicBool>,
) {
    let path = config.device.clone();
    let mut stream = match MmapStream::with_buffers(&device, Type::VideoCapture, config.buffers) {
        Ok(s) => s,
        Err(e) => {
            lock(&slot).error = Some(io_error(&path, "starting the stream", &e));
            return;
        }
    };
    stream.set_timeout(Duration::from_millis(200));
    let mut fitter = Fitter::new();
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    while !stop.load(Ordering::Relaxed) {
        let (buffer, meta) = match stream.next() {
            Ok(next) => next,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                lock(&slot).error = Some(io_error(&path, "capturing (unplugged?)", &e));
                return;
            }
        };
        let arrival = monotonic_ns();
        let used = (meta.bytesused as usize).min(buffer.len());
        // The driver's timestamp is on CLOCK_MONOTONIC for UVC: the time
        // the frame's first byte arrived.
        // time_t is i32 on 32-bit targets.
        #[allow(clippy::unnecessary_cast)]
        let stamped = meta.timestamp.sec as i64 * 1_000_000_000 + meta.timestamp.usec as i64 * 1000;
        let t = if stamped > 0 && (stamped as u64) <= arrival {
            stamped as u64
        } else {
            arrival
        };
        let result = decode_and_fit(
            &buffer[..used],
            &choice,
            &mut fitter,
            config.output_width,
            config.output_height,
            &mut scratch,
            &mut out,
        );
        let mut s = lock(&slot);
        match result {
            Ok(()) => {
                s.frames += 1;
                s.last_frame_ns = Some(arrival);
                s.latest = Some(Frame {
                    t_ns: clock.to_run_ns(t),
                    width: config.output_width,
                    height: config.output_height,
                    format: PixelFormat::Rgb8,
                    data: std::mem::take(&mut out),
                    truth: None,
                    truth_changes: None,
                });
            }
            Err(why) => {
                s.bad_frames += 1;
                s.last_bad = Some(format!("frame {} ({used} bytes): {why}", meta.sequence));
            }
        }
    }
}

impl Camera for V4l2Camera {
    fn start(&mut self) -> Result<(), DeviceError> {
        if self.running.is_some() {
            return Ok(());
        }
        let (device, choice) = self.open()?;
        *lock(&self.slot) = Slot {
            last_frame_ns: Some(monotonic_ns()),
            ..Slot::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (config, clock, slot, stop) = (
                self.config.clone(),
                self.clock.clone(),
                self.slot.clone(),
                stop.clone(),
            );
            std::thread::Builder::new()
                .name("exohal-c920".into())
                .spawn(move || capture(device, choice, config, clock, slot, stop))
                .map_err(|e| DeviceError::new(ErrorKind::Other, format!("capture thread: {e}")))?
        };
        self.running = Some(Running {
            stop,
            thread: Some(thread),
        });
        Ok(())
    }

    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        let Ok(mut s) = self.slot.try_lock() else {
            return Ok(None);
        };
        if let Some(e) = s.error.take() {
            return Err(e);
        }
        let silent_ns = s
            .last_frame_ns
            .map_or(0, |t| monotonic_ns().saturating_sub(t));
        if silent_ns > self.config.stall_timeout.as_nanos() as u64 {
            let last_bad = s.last_bad.clone();
            drop(s);
            return Err(DeviceError::new(
                ErrorKind::Timeout,
                format!(
                    "{}: no frame for {} ms (stall_timeout_ms = {}){}",
                    self.config.device,
                    silent_ns / 1_000_000,
                    self.config.stall_timeout.as_millis(),
                    last_bad.map_or(String::new(), |b| format!("; last bad frame: {b}"))
                ),
            ));
        }
        Ok(s.latest.take())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        if let Some(mut r) = self.running.take() {
            r.stop.store(true, Ordering::Relaxed);
            if let Some(t) = r.thread.take() {
                let _ = t.join();
            }
        }
        Ok(())
    }
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// The V4L2 capture devices (`/dev/video*` that can capture), with their
/// driver names and what they offer.
pub fn list_devices() -> Vec<(String, String, std::io::Result<Capabilities>)> {
    let mut out = Vec::new();
    for node in v4l::context::enum_devices() {
        let path = node.path().display().to_string();
        let Ok(device) = Device::with_path(node.path()) else {
            continue;
        };
        let Ok(caps) = device.query_caps() else {
            continue;
        };
        if !caps
            .capabilities
            .contains(v4l::capability::Flags::VIDEO_CAPTURE)
        {
            continue;
        }
        out.push((path, caps.card, enumerate(&device)));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}
