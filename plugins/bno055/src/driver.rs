//! The `Imu` driver: the sensor on its own reader thread, the control tick
//! taking the newest sample without waiting.
//!
//! `start` opens the port and brings the sensor up (blocking, with the
//! datasheet's delays), restoring the calibration profile if a file holds
//! one; a thread then reads one sample block per period. `read` takes the
//! newest sample with a `try_lock` (never blocks: a contended slot is "no
//! new sample" this tick) and stamps it on the run's clock. Transient
//! failures are retried by the link; a sensor that stays silent for
//! `stale_after` or a link that fails for good (unplugged, hung up) turns
//! into an error of `read`, which ends the run with the motors released.
//! `stop` ends the thread, saves the calibration profile when the sensor is
//! fully calibrated and a file is configured, and leaves it in CONFIG mode.

use crate::client::{Bno055Link, LinkPolicy, LinkStats};
use crate::emulator::{BodyHip, Emulator, EmulatorConfig, serve};
use crate::sensor::{Bno055, CalibrationProfile, Reading, SensorConfig};
use exohal_core::{CalibrationStatus, DeviceError, ErrorKind, Imu, ImuSample};
use exohal_hal::transport::clock::{RunClock, monotonic_ns};
use exohal_hal::transport::serial::{SerialLink, pty_pair};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, TryLockError};
use std::thread::JoinHandle;
use std::time::Duration;

/// Everything the driver needs.
#[derive(Clone)]
pub struct DriverConfig {
    /// The profile section (`imu.left`), for messages.
    pub section: String,
    /// The serial port, or `None` to serve an emulator on a new
    /// pseudo-terminal and use that.
    pub port: Option<String>,
    /// Baud rate (the BNO055 speaks 115200).
    pub baud: u32,
    /// Sensor setup.
    pub sensor: SensorConfig,
    /// Samples per second (at most the fusion's 100).
    pub rate_hz: f64,
    /// Where the calibration profile is restored from and saved to.
    pub calibration_file: Option<PathBuf>,
    /// Retries and timeouts while streaming.
    pub policy: LinkPolicy,
    /// A sensor silent this long is an error.
    pub stale_after: Duration,
    /// The emulator to serve when `port` is `None`.
    pub emulator: Option<(EmulatorConfig, BodyHip)>,
}

/// The newest sample and the reader's state, shared with the control loop.
#[derive(Default)]
struct Slot {
    /// Monotonic arrival time, hip angle, velocity, calibration.
    latest: Option<(u64, f64, f64, CalibrationStatus)>,
    seq: u64,
    error: Option<DeviceError>,
    stats: LinkStats,
}

struct Running {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<(), DeviceError>>,
}

struct EmulatorThread {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<std::io::Result<()>>,
}

/// A BNO055 thigh IMU.
pub struct Bno055Imu {
    config: DriverConfig,
    clock: RunClock,
    slot: Arc<Mutex<Slot>>,
    running: Option<Running>,
    emulator: Option<EmulatorThread>,
    active_port: Option<String>,
    last_seq: u64,
}

impl Bno055Imu {
    /// A driver, not started, stamping samples on `clock`.
    pub fn new(config: DriverConfig, clock: RunClock) -> Self {
        Self {
            config,
            clock,
            slot: Arc::new(Mutex::new(Slot::default())),
            running: None,
            emulator: None,
            active_port: None,
            last_seq: 0,
        }
    }

    /// What the link went through so far.
    pub fn stats(&self) -> LinkStats {
        self.slot.lock().map(|s| s.stats).unwrap_or_default()
    }

    /// The port in use since `start` (the emulator's pseudo-terminal when
    /// emulated).
    pub fn port(&self) -> Option<&str> {
        self.active_port.as_deref()
    }

    fn error(&self, kind: ErrorKind, message: impl std::fmt::Display) -> DeviceError {
        // The runner names the device (`imu.left: ...`); the message names
        // the sensor and its port.
        DeviceError::new(kind, message.to_string())
    }

    fn start_emulator(&mut self) -> Result<String, DeviceError> {
        let (config, hip) = self.config.emulator.clone().ok_or_else(|| {
            self.error(
                ErrorKind::Config,
                "port = \"emulate\" needs a simulated body ([world])",
            )
        })?;
        let (master, keep) = pty_pair().map_err(|e| {
            self.error(
                ErrorKind::Other,
                format!("cannot open a pseudo-terminal for the emulator: {e}"),
            )
        })?;
        let path = master.slave_path().to_string();
        let stop = Arc::new(AtomicBool::new(false));
        let emulator = Emulator::new(config, Box::new(hip));
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("bno055-emulator".into())
                .spawn(move || {
                    exohal_hal::run::real_time::raise_this_thread(
                        exohal_hal::run::real_time::EMULATOR_THREAD_PRIORITY,
                    );
                    serve(master, keep, emulator, stop)
                })
                .map_err(|e| self.error(ErrorKind::Other, e))?
        };
        self.emulator = Some(EmulatorThread { stop, thread });
        Ok(path)
    }

    fn stop_emulator(&mut self) {
        if let Some(e) = self.emulator.take() {
            e.stop.store(true, Ordering::Relaxed);
            let _ = e.thread.join();
        }
    }
}

impl Imu for Bno055Imu {
    fn start(&mut self) -> Result<(), DeviceError> {
        if self.running.is_some() {
            return Ok(());
        }
        let port = match self.config.port.clone() {
            Some(p) => p,
            None => self.start_emulator()?,
        };
        self.active_port = Some(port.clone());
        // A restart starts afresh: no error, no sample of the last session.
        self.slot = Arc::new(Mutex::new(Slot::default()));
        self.last_seq = 0;
        let calibration = match &self.config.calibration_file {
            Some(path) if path.exists() => {
                Some(CalibrationProfile::load(path).map_err(|m| self.error(ErrorKind::Config, m))?)
            }
            _ => None,
        };
        let link = SerialLink::open(&port, self.config.baud)
            .map_err(|e| self.error(e.kind, format!("bno055: {}", e.message)))?;
        let mut sensor = Bno055::new(
            Bno055Link::new(Box::new(link), LinkPolicy::default()),
            self.config.sensor,
        );
        sensor
            .bring_up(calibration.as_ref())
            .map_err(|e| self.error(e.kind, e.message))?;
        let stop = Arc::new(AtomicBool::new(false));
        let reader = Reader {
            sensor,
            slot: self.slot.clone(),
            stop: stop.clone(),
            period_ns: (1e9 / self.config.rate_hz) as u64,
            policy: self.config.policy,
            stale_after_ns: self.config.stale_after.as_nanos() as u64,
            calibration_file: self.config.calibration_file.clone(),
        };
        let thread = std::thread::Builder::new()
            .name(format!("bno055 {}", self.config.section))
            .spawn(move || {
                exohal_hal::run::real_time::raise_this_thread(
                    exohal_hal::run::real_time::DRIVER_THREAD_PRIORITY,
                );
                reader.run()
            })
            .map_err(|e| self.error(ErrorKind::Other, e))?;
        self.running = Some(Running { stop, thread });
        Ok(())
    }

    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let slot = match self.slot.try_lock() {
            Ok(slot) => slot,
            Err(TryLockError::WouldBlock) => return Ok(None),
            Err(TryLockError::Poisoned(_)) => {
                return Err(self.error(ErrorKind::Other, "bno055 reader thread panicked"));
            }
        };
        if let Some(e) = &slot.error {
            return Err(e.clone());
        }
        if slot.seq == self.last_seq {
            return Ok(None);
        }
        self.last_seq = slot.seq;
        Ok(slot
            .latest
            .map(|(t, angle, velocity, calibration)| ImuSample {
                t_ns: self.clock.to_run_ns(t),
                hip_flexion_rad: angle,
                hip_velocity_rad_s: velocity,
                calibration,
            }))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        let result = match self.running.take() {
            Some(r) => {
                r.stop.store(true, Ordering::Relaxed);
                match r.thread.join() {
                    Ok(result) => result,
                    Err(_) => Err(self.error(ErrorKind::Other, "bno055 reader thread panicked")),
                }
            }
            None => Ok(()),
        };
        self.stop_emulator();
        result
    }
}

impl Drop for Bno055Imu {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// The reader thread's state.
struct Reader {
    sensor: Bno055,
    slot: Arc<Mutex<Slot>>,
    stop: Arc<AtomicBool>,
    period_ns: u64,
    policy: LinkPolicy,
    stale_after_ns: u64,
    calibration_file: Option<PathBuf>,
}

impl Reader {
    fn run(self) -> Result<(), DeviceError> {
        // Streaming waits less than bring-up: a lost reply costs a sample,
        // not a tenth of a second.
        let mut link_policy = self.sensor.link().policy();
        link_policy.retries = self.policy.retries;
        link_policy.read_timeout = self.policy.read_timeout;
        let mut sensor = self.sensor;
        set_policy(&mut sensor, link_policy);
        sensor.link_mut().reset_stats();
        let mut next = monotonic_ns();
        let mut last_good = next;
        let mut calibrated = false;
        let mut previous: Option<Reading> = None;
        let mut repeats = 0u32;
        while !self.stop.load(Ordering::Relaxed) {
            let result = sensor.read();
            let now = monotonic_ns();
            let stats = sensor.link().stats();
            let repeated = |r: &Reading| {
                previous.is_some_and(|p: Reading| {
                    p.orientation == r.orientation && p.gyro_rad_s == r.gyro_rad_s
                })
            };
            match result {
                // The fusion refreshes its output at 100 Hz on its own clock: a
                // poll that lands just before a refresh reads the previous
                // output again, which is not a new sample. The same output a
                // second time running is: the thigh is still.
                Ok(r) if repeated(&r) && repeats == 0 => {
                    last_good = now;
                    repeats = 1;
                }
                Ok(r) => {
                    repeats = if repeated(&r) { repeats + 1 } else { 0 };
                    last_good = now;
                    previous = Some(r);
                    let c = r.calibration;
                    calibrated = sensor.config().fusion.fully_calibrated(c);
                    if let Ok(mut slot) = self.slot.lock() {
                        slot.latest = Some((now, r.hip_flexion_rad, r.hip_velocity_rad_s, c));
                        slot.seq += 1;
                        slot.stats = stats;
                    }
                }
                Err(e) if e.retryable() && now - last_good < self.stale_after_ns => {
                    if let Ok(mut slot) = self.slot.lock() {
                        slot.stats = stats;
                    }
                }
                Err(e) => {
                    let message = if e.retryable() {
                        format!(
                            "no sample for {} ms: {}",
                            (now - last_good) / 1_000_000,
                            e.message
                        )
                    } else {
                        e.message
                    };
                    let e = DeviceError::new(e.kind, message);
                    if let Ok(mut slot) = self.slot.lock() {
                        slot.error = Some(e.clone());
                        slot.stats = stats;
                    }
                    return Err(e);
                }
            }
            next += self.period_ns;
            let now = monotonic_ns();
            if next > now {
                std::thread::sleep(Duration::from_nanos(next - now));
            } else {
                next = now; // behind: do not burst to catch up
            }
        }
        let mut result = Ok(());
        if let (Some(path), true) = (&self.calibration_file, calibrated) {
            set_policy(&mut sensor, LinkPolicy::default());
            result = sensor
                .calibration_profile()
                .and_then(|profile| {
                    profile
                        .save(path, &format!("saved from {}", sensor.link().port()))
                        .map_err(|m| DeviceError::new(ErrorKind::Other, m))
                })
                .map_err(|e| {
                    DeviceError::new(
                        e.kind,
                        format!("saving the calibration profile: {}", e.message),
                    )
                });
        }
        let _ = sensor.park();
        result
    }
}

fn set_policy(sensor: &mut Bno055, policy: LinkPolicy) {
    sensor.link_mut().set_policy(policy);
}
