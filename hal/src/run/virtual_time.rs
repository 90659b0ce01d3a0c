//! The virtual-time runner (docs/design.md §2): a deterministic discrete-event loop
//! for simulated and replayed devices, as fast as the CPU allows.
//!
//! Each control period it moves the world to the tick time, takes a camera
//! frame if one is due, hands the newest waiting frame to the classifier
//! when the classifier is free (a frame that waits while it is busy is
//! replaced by the next one and counted as dropped: newest frame wins, as in
//! the real-time runner's vision thread), delivers every classification
//! whose modelled latency has passed, reads the IMUs and motors, ticks the
//! controller and writes the commands. The classifier's
//! latency is a fixed figure from the configuration, never a time measured
//! during the run, so the same inputs and settings give the same outputs,
//! bit for bit.

use crate::profile::world::World;
use crate::record::Sinks;
use crate::run::devices::{DeviceFailures, Devices, keep_camera_error};
use crate::run::operator::Operator;
use crate::run::runner::{IMU_NAMES, MOTOR_NAMES, RunError, classify_guarded};
use crate::run::step::{ControlStep, TickObserver};
use exohal_core::{Classification, Controller, DeviceError};
use std::collections::VecDeque;

/// Settings of a virtual-time run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Modelled classifier latency, ms: a result is delivered this long
    /// after its frame, and the classifier takes no new frame meanwhile.
    pub classifier_latency_ms: f64,
    /// Stop after this much run time, s (None: when the world is finished).
    pub duration_s: Option<f64>,
    /// Longest run time when the world never finishes, s.
    pub max_duration_s: f64,
}

impl Default for VirtualConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            classifier_latency_ms: 30.0,
            duration_s: None,
            max_duration_s: 3600.0,
        }
    }
}

/// Counts of a virtual-time run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VirtualRun {
    /// Control ticks run.
    pub ticks: u64,
    /// Run time, ns.
    pub duration_ns: u64,
    /// Frames the camera delivered.
    pub frames: u64,
    /// Frames classified.
    pub classified: u64,
    /// Whether the run was stopped from outside (a signal) before its end.
    pub interrupted: bool,
    /// Frames replaced by a newer one while the classifier was busy.
    pub frames_dropped: u64,
    /// Classifier calls that failed.
    pub classifier_errors: u64,
    /// Frames rejected before classification because their buffer was not
    /// what their header said.
    pub defective_frames: u64,
    /// What the camera could not make into a frame (an image file that
    /// does not decode), each distinct reason once, at most
    /// [`crate::run::devices::CAMERA_ERRORS_KEPT`].
    pub camera_errors: Vec<String>,
    /// Camera reads that failed and were retried.
    pub unreadable_frames: u64,
    /// Devices that failed for good during the run.
    pub failures: DeviceFailures,
}

/// Runs `controller` with `devices` in `world` until the world is finished
/// or the duration is reached, arming it after the first tick, each tick
/// made by [`ControlStep`]. `observer` sees every tick (input, output, the
/// truth under each leg, what the runner told the controller); `frames`,
/// when recording, gets every camera frame.
///
/// `operator` steers the run. A re-arm request after a fault is taken at
/// the next tick (the supervisor refuses while a fault is still present).
/// When a stop is asked for (Ctrl-C, SIGTERM), the runner reports an external
/// fault to the controller, keeps ticking until the supervisor has ramped
/// the assistance to zero and released the motors, then stops them and
/// returns with [`VirtualRun::interrupted`] set.
///
/// A device that fails for good during the run does not end it: it is left
/// alone from then on and reported to the controller (an IMU or a motor
/// stops assistance on both legs; losing the camera or the classifier,
/// which may also panic, degrades to Vision Off), and the run goes on,
/// recorded, to its end ([`VirtualRun::failures`]).
pub fn run_virtual(
    controller: &mut Controller,
    devices: &mut Devices,
    world: &mut dyn World,
    config: &VirtualConfig,
    operator: &Operator,
    frames: &Sinks,
    observer: &mut dyn TickObserver,
) -> Result<VirtualRun, RunError> {
    let period_ns = (1e9 / config.rate_hz).round().max(1.0) as u64;
    let latency_ns = (config.classifier_latency_ms * 1e6).round().max(0.0) as u64;
    let limit_ns = (config
        .duration_s
        .unwrap_or(config.max_duration_s)
        .min(config.max_duration_s)
        * 1e9) as u64;
    let device =
        |device: &'static str| move |error: DeviceError| RunError::Device { device, error };

    devices.camera.start().map_err(device("camera"))?;
    devices.classifier.start().map_err(device("classifier"))?;
    for i in 0..2 {
        devices.imu[i].start().map_err(device(IMU_NAMES[i]))?;
        devices.motor[i].start().map_err(device(MOTOR_NAMES[i]))?;
    }

    let mut run = VirtualRun::default();
    let mut in_flight: VecDeque<(u64, Classification)> = VecDeque::new();
    let mut delivered: Vec<Classification> = Vec::new();
    let mut classifier_free_ns = 0u64;
    let mut waiting = None;
    let mut step = ControlStep::new(controller, operator, observer);
    loop {
        let t_ns = run.ticks * period_ns;
        if t_ns > limit_ns || (config.duration_s.is_none() && world.finished()) {
            break;
        }
        let tick = step.begin(t_ns, Some(&mut *world));

        let camera_read = match run.failures.camera {
            Some(_) => Ok(None),
            None => devices.camera.read(),
        };
        match camera_read {
            Ok(Some(frame)) => {
                run.frames += 1;
                frames.frame(&frame);
                if frame.check().is_err() {
                    run.defective_frames += 1;
                } else if waiting.replace(frame).is_some() {
                    run.frames_dropped += 1;
                }
            }
            Ok(None) => {}
            Err(e) if e.retryable() => {
                run.unreadable_frames += 1;
                keep_camera_error(&mut run.camera_errors, e, t_ns, frames);
            }
            Err(e) => run.failures.camera = Some((t_ns, e)),
        }
        if t_ns >= classifier_free_ns
            && run.failures.classifier.is_none()
            && let Some(frame) = waiting.take()
        {
            match classify_guarded(devices.classifier.as_mut(), &frame) {
                Ok(c) => {
                    run.classified += 1;
                    in_flight.push_back((t_ns + latency_ns, c));
                }
                Err((e, true)) => run.failures.classifier = Some((t_ns, e)),
                Err(_) => run.classifier_errors += 1,
            }
            classifier_free_ns = t_ns + latency_ns;
        }
        delivered.clear();
        while in_flight.front().is_some_and(|(at, _)| *at <= t_ns) {
            if let Some((_, c)) = in_flight.pop_front() {
                delivered.push(c);
            }
        }

        let over = step.finish(
            tick,
            (&mut devices.imu, &mut devices.motor),
            &mut run.failures,
            &delivered,
            Some(&*world),
        );
        run.interrupted = step.interrupted();
        run.ticks += 1;
        run.duration_ns = t_ns;
        if over {
            break;
        }
    }
    // Whatever happened, leave the motors released.
    for m in devices.motor.iter_mut() {
        let _ = m.stop();
    }
    Ok(run)
}
