//! The real-time runner (docs/design.md §2): the control loop paced by absolute
//! deadlines on the monotonic clock, a vision thread beside it, and the
//! statistics a user compares with `cyclictest` on their own machine.
//!
//! * **Pacing.** Each tick sleeps with `clock_nanosleep(CLOCK_MONOTONIC,
//!   TIMER_ABSTIME)` until its absolute deadline (`start + k·period`), so
//!   lateness never accumulates. Optionally it sleeps until `spin_us` before
//!   the deadline and spins the rest: a lower p99 at the cost of a core.
//! * **Jitter** is how late each tick woke against its deadline; a
//!   *deadline miss* is a tick whose work ended after the next deadline.
//! * **Vision** runs on its own thread: it reads the newest frame, classifies
//!   it, and hands the result over a bounded channel that the control loop
//!   drains without blocking; a full channel drops the result and counts it.
//!   Frames that arrive while the classifier works are replaced by newer
//!   ones (newest frame wins). Vision never back-pressures control.
//! * **Time.** Tick times are nanoseconds since the run started (the first
//!   deadline is 0), the same origin the virtual-time runner uses; simulated
//!   devices stamp their samples on it. Drivers of real devices stamp theirs
//!   with `CLOCK_MONOTONIC` and convert with the [`RunClock`] they were built
//!   with, whose origin this runner sets to its first deadline.
//! * **Privileges.** SCHED_FIFO for the control thread, `mlockall` and CPU
//!   pinning are tried, and the outcome of each is reported in plain words
//!   when the OS refuses.

use crate::profile::world::World;
use crate::record::Sinks;
use crate::run::devices::{DeviceFailures, Devices, keep_camera_error};
use crate::run::operator::Operator;
use crate::run::runner::{IMU_NAMES, MOTOR_NAMES, RunError, classify_guarded};
use crate::run::step::{ControlStep, TickObserver};
use crate::transport::clock::RunClock;
use exohal_core::{Classification, Controller, DeviceError};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Settings of a real-time run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RealTimeConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Stop after this long, s (None: when the world is finished).
    pub duration_s: Option<f64>,
    /// Sleep until this long before each deadline, then spin, µs (0: sleep).
    pub spin_us: u64,
    /// SCHED_FIFO priority of the control thread (1-99), None to not ask.
    pub fifo_priority: Option<i32>,
    /// Lock memory (`mlockall`) against page faults.
    pub lock_memory: bool,
    /// Pin the control thread to this CPU.
    pub cpu: Option<usize>,
}

impl Default for RealTimeConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            duration_s: None,
            spin_us: 0,
            fifo_priority: Some(80),
            lock_memory: true,
            cpu: None,
        }
    }
}

/// What a real-time run measured.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RealTimeRun {
    /// Control ticks run.
    pub ticks: u64,
    /// Run time, ns.
    pub duration_ns: u64,
    /// Median wake-up lateness, µs.
    pub jitter_p50_us: f64,
    /// 99th percentile wake-up lateness, µs.
    pub jitter_p99_us: f64,
    /// Largest wake-up lateness, µs.
    pub jitter_max_us: f64,
    /// Ticks whose work ended after the next deadline.
    pub deadline_misses: u64,
    /// Frames classified by the vision thread.
    pub classified: u64,
    /// Classifications dropped because the control loop had not taken the
    /// previous ones.
    pub classifications_dropped: u64,
    /// Whether Ctrl-C or SIGTERM ended the run.
    pub interrupted: bool,
    /// What the OS granted or refused (SCHED_FIFO, mlockall, affinity).
    pub privileges: Vec<String>,
    /// What devices reported when they were stopped.
    pub stop_errors: Vec<String>,
    /// Frames rejected before classification because their buffer was not
    /// what their header said.
    pub defective_frames: u64,
    /// What the camera could not make into a frame, each distinct reason
    /// once, at most [`crate::run::devices::CAMERA_ERRORS_KEPT`].
    pub camera_errors: Vec<String>,
    /// Camera reads that failed and were retried.
    pub unreadable_frames: u64,
    /// Devices that failed for good during the run (the run went on without
    /// them; see [`crate::run_virtual`]).
    pub failures: DeviceFailures,
}

use crate::transport::clock::monotonic_ns as now_ns;

fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec; a null remainder is allowed with
    // TIMER_ABSTIME. EINTR just wakes early, and the caller checks the time.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

fn os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

/// SCHED_FIFO priority of drivers' I/O threads: below the control loop's
/// usual 80, so that a device never delays a tick.
pub const DRIVER_THREAD_PRIORITY: i32 = 75;
/// SCHED_FIFO priority of wire-level emulators' threads: they stand in for
/// hardware, which the host's load does not slow down.
pub const EMULATOR_THREAD_PRIORITY: i32 = 70;

/// Puts the calling thread on SCHED_FIFO at `priority`, best effort:
/// returns whether the OS granted it (it needs CAP_SYS_NICE or an rtprio
/// limit; without, the thread stays on the normal scheduler). Only for
/// threads that block on I/O or timers, never spin.
pub fn raise_this_thread(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is this thread.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Locks the process's memory where `config` asks, describing the outcome.
/// Before the clock starts: `MCL_CURRENT` faults in every page the devices
/// hold (a full-width classifier's 300 MB took the first 40 ms of a run,
/// four missed deadlines, when it came after).
fn lock_memory(config: &RealTimeConfig) -> Option<String> {
    if !config.lock_memory {
        return None;
    }
    // SAFETY: plain system call without pointers.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    Some(if r == 0 {
        "mlockall: granted".into()
    } else {
        format!("mlockall: refused by the OS ({})", os_error())
    })
}

/// Asks for the real-time privileges `config` wants for the calling
/// thread (the memory lock's outcome `locked` among them), describing each
/// outcome.
fn request_privileges(config: &RealTimeConfig, locked: Option<String>) -> Vec<String> {
    let mut notes = Vec::new();
    if let Some(priority) = config.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 is this thread.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        notes.push(if r == 0 {
            format!("SCHED_FIFO priority {priority}: granted")
        } else {
            format!("SCHED_FIFO priority {priority}: refused by the OS ({}); running with the normal scheduler", os_error())
        });
    }
    notes.extend(locked);
    if let Some(cpu) = config.cpu {
        // SAFETY: the set is zeroed and then filled with CPU_SET before use.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        notes.push(if r == 0 {
            format!("pinned to CPU {cpu}")
        } else {
            format!("pinning to CPU {cpu}: refused by the OS ({})", os_error())
        });
    }
    notes
}

/// Wake-up lateness in 1 µs bins up to 100 ms (later ones land in the last
/// bin; the maximum is kept exactly).
struct LatenessHistogram {
    bins: Vec<u64>,
    count: u64,
    max_ns: u64,
}

impl LatenessHistogram {
    const BINS: usize = 100_000;

    fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS],
            count: 0,
            max_ns: 0,
        }
    }

    fn record(&mut self, late_ns: u64) {
        let bin = ((late_ns / 1000) as usize).min(Self::BINS - 1);
        self.bins[bin] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(late_ns);
    }

    /// The `p` quantile, µs (the upper edge of its bin).
    fn percentile_us(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count as f64 * p).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return (i + 1) as f64;
            }
        }
        self.max_ns as f64 / 1e3
    }
}

/// Runs `controller` with `devices` in real time. `world`, when the devices
/// are simulated, is moved to the run time at every tick. See the module doc
/// for the threads; `operator` is read as in the virtual-time runner: a stop
/// ends the run, and a re-arm after a fault (docs/design.md §6) is taken at
/// the next tick, the supervisor refusing while a fault is still present.
/// Each tick is made by [`ControlStep`], as in virtual time, and `observer`
/// sees it. `clock` is the one the devices were built with: its origin
/// becomes the first deadline.
// Every argument is a distinct input of the run; a struct would only move
// the list elsewhere.
#[allow(clippy::too_many_arguments)]
pub fn run_real_time(
    controller: &mut Controller,
    devices: Devices,
    mut world: Option<&mut dyn World>,
    config: &RealTimeConfig,
    operator: &Operator,
    frames: Sinks,
    clock: &RunClock,
    observer: &mut dyn TickObserver,
) -> Result<RealTimeRun, RunError> {
    let Devices {
        mut camera,
        mut classifier,
        mut imu,
        mut motor,
    } = devices;
    let device =
        |device: &'static str| move |error: DeviceError| RunError::Device { device, error };
    for i in 0..2 {
        imu[i].start().map_err(device(IMU_NAMES[i]))?;
        motor[i].start().map_err(device(MOTOR_NAMES[i]))?;
    }
    camera.start().map_err(device("camera"))?;
    classifier.start().map_err(device("classifier"))?;
    let locked = lock_memory(config);

    let period_ns = (1e9 / config.rate_hz).round().max(1.0) as u64;
    let start_ns = now_ns();
    clock.set_origin(start_ns);
    let vision_stop = Arc::new(AtomicBool::new(false));
    let (sender, receiver) = sync_channel::<Classification>(32);
    // What the vision thread lost for good, and when.
    type Lost = Arc<Mutex<Option<(u64, DeviceError)>>>;
    let (camera_lost, classifier_lost): (Lost, Lost) = Default::default();
    let dropped = Arc::new(AtomicU64::new(0));
    let classified = Arc::new(AtomicU64::new(0));
    let defective = Arc::new(AtomicU64::new(0));
    let camera_errors: Arc<Mutex<(Vec<String>, u64)>> = Arc::default();
    let vision = {
        let (vision_stop, camera_lost, classifier_lost, dropped, classified, defective) = (
            vision_stop.clone(),
            camera_lost.clone(),
            classifier_lost.clone(),
            dropped.clone(),
            classified.clone(),
            defective.clone(),
        );
        let camera_errors = camera_errors.clone();
        let clock = clock.clone();
        std::thread::Builder::new()
            .name("exohal-vision".into())
            .spawn(move || {
                let lose = |slot: &Lost, error: DeviceError| {
                    if let Ok(mut slot) = slot.lock() {
                        *slot = Some((clock.now_ns(), error));
                    }
                };
                let mut classifier_gone = false;
                while !vision_stop.load(Ordering::Relaxed) {
                    let read = camera.read();
                    if let Ok(Some(frame)) = &read {
                        frames.frame(frame);
                    }
                    match read {
                        Ok(Some(frame)) if frame.check().is_err() => {
                            defective.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(Some(_)) if classifier_gone => {}
                        Ok(Some(frame)) => match classify_guarded(classifier.as_mut(), &frame) {
                            Ok(c) => {
                                classified.fetch_add(1, Ordering::Relaxed);
                                if let Err(TrySendError::Full(_)) = sender.try_send(c) {
                                    dropped.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                            // The classifier is gone; the camera goes on
                            // being recorded. The supervisor's classifier
                            // timeout degrades the run to Vision Off.
                            Err((e, true)) => {
                                classifier_gone = true;
                                lose(&classifier_lost, e);
                            }
                            Err(_) => {}
                        },
                        Ok(None) => std::thread::sleep(Duration::from_millis(1)),
                        Err(e) if e.retryable() => {
                            // Said once per distinct reason (an image file
                            // that does not decode), on the vision thread.
                            if let Ok(mut said) = camera_errors.lock() {
                                said.1 += 1;
                                keep_camera_error(&mut said.0, e, clock.now_ns(), &frames);
                            }
                            std::thread::sleep(Duration::from_millis(1))
                        }
                        Err(e) => {
                            lose(&camera_lost, e);
                            break;
                        }
                    }
                }
                let _ = camera.stop();
                if !classifier_gone {
                    let _ = classifier.stop();
                }
            })
            .map_err(|e| RunError::Device {
                device: "vision thread",
                error: DeviceError::new(exohal_core::ErrorKind::Other, e.to_string()),
            })?
    };

    let privileges = request_privileges(config, locked);
    let limit_ns = config.duration_s.map(|d| (d * 1e9) as u64);
    // A histogram of 1 µs bins up to 100 ms, filled in place: the loop never
    // allocates.
    let mut lateness = LatenessHistogram::new();
    let mut run = RealTimeRun {
        privileges,
        ..Default::default()
    };
    let mut delivered: Vec<Classification> = Vec::with_capacity(32);
    let mut step = ControlStep::new(controller, operator, observer);
    // Nothing in the loop ends the run with an error: a device that fails
    // is left alone and reported to the controller (see `run_virtual`).
    loop {
        let deadline = start_ns + run.ticks * period_ns;
        let t_ns = deadline - start_ns;
        if limit_ns.is_some_and(|l| t_ns > l)
            || (limit_ns.is_none() && world.as_ref().is_some_and(|w| w.finished()))
        {
            break;
        }
        if config.spin_us > 0 {
            sleep_until_ns(deadline.saturating_sub(config.spin_us * 1000));
            while now_ns() < deadline {
                std::hint::spin_loop();
            }
        } else {
            while now_ns() < deadline {
                sleep_until_ns(deadline);
            }
        }
        lateness.record(now_ns().saturating_sub(deadline));
        let tick = step.begin(t_ns, world.as_deref_mut());
        delivered.clear();
        while let Ok(c) = receiver.try_recv() {
            delivered.push(c);
        }
        let over = step.finish(
            tick,
            (&mut imu, &mut motor),
            &mut run.failures,
            &delivered,
            world.as_deref(),
        );
        run.interrupted = step.interrupted();
        run.ticks += 1;
        run.duration_ns = t_ns;
        if now_ns() > deadline + period_ns {
            run.deadline_misses += 1;
        }
        if over {
            break;
        }
    }
    // Every device is stopped whatever happened; what a stop reports (a
    // calibration profile that could not be saved, a motor that did not
    // acknowledge its release) is kept for the summary.
    // A device that already failed says so again at stop: that is no news.
    for i in 0..2 {
        if let Err(e) = motor[i].stop()
            && run.failures.motor[i].is_none()
        {
            run.stop_errors
                .push(format!("{}: stop: {e}", MOTOR_NAMES[i]));
        }
    }
    for i in 0..2 {
        if let Err(e) = imu[i].stop()
            && run.failures.imu[i].is_none()
        {
            run.stop_errors.push(format!("{}: stop: {e}", IMU_NAMES[i]));
        }
    }
    vision_stop.store(true, Ordering::Relaxed);
    let _ = vision.join();
    run.jitter_p50_us = lateness.percentile_us(0.5);
    run.jitter_p99_us = lateness.percentile_us(0.99);
    run.jitter_max_us = lateness.max_ns as f64 / 1e3;
    run.classified = classified.load(Ordering::Relaxed);
    run.classifications_dropped = dropped.load(Ordering::Relaxed);
    run.defective_frames = defective.load(Ordering::Relaxed);
    if let Ok(mut said) = camera_errors.lock() {
        (run.camera_errors, run.unreadable_frames) = (std::mem::take(&mut said.0), said.1);
    }
    run.failures.camera = camera_lost.lock().ok().and_then(|mut l| l.take());
    run.failures.classifier = classifier_lost.lock().ok().and_then(|mut l| l.take());
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_percentiles_are_the_upper_edges_of_their_bins() {
        let mut h = LatenessHistogram::new();
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.percentile_us(0.5), 50.0);
        assert_eq!(h.percentile_us(0.99), 99.0);
        h.record(250_000_000);
        assert_eq!(h.max_ns, 250_000_000);
        assert_eq!(
            h.percentile_us(1.0),
            100_000.0,
            "beyond the range lands in the last bin"
        );
        assert_eq!(LatenessHistogram::new().percentile_us(0.5), 0.0);
    }
}
