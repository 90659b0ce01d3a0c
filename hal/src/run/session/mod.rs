//! A run session: from a resolved profile, the world, the devices, fault
//! injection and the recorder built, driven by either runner
//! ([`Pacing`]), each tick made by the one step both runners share
//! ([`crate::run::step`]) and watched by one [`observer`] (scoring, safety
//! and operator events, tracking: so that virtual and real time report
//! alike), and summarised in one [`RunReport`]. The operator steers it
//! through an [`Operator`]: re-arm after a fault, stop.

mod observer;
mod report;

pub use crate::profile::world::{RunWorld, WorldHandle, WorldPlugin};
pub use report::{
    ClientBehind, DeviceFailureSummary, GainTime, InjectedFaultSummary, LiveSummary,
    RecordingSummary, RunReport, SafetyEventSummary, Wall, describe_loosened,
};

use crate::record::{LogLevel, Sinks};
use crate::run::operator::Operator;
use crate::{
    BuildContext, Devices, Profile, RealTimeConfig, RealTimeRun, RecordMode, Recorder, Registry,
    VirtualConfig, run_real_time, run_virtual,
};
use exohal_core::{Controller, Leg};
use observer::{Progress, SessionObserver};
use report::{RunCounts, cpu_time_s, summarise};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Instant, SystemTime};

/// The first device section of `profile` whose plugin drives real hardware
/// (or a wire-level emulator of it), as `[imu.left] bno055`: such a profile
/// runs in real time only.
pub fn hardware_section(profile: &Profile, registry: &Registry) -> Option<String> {
    let sections = [&profile.camera, &profile.classifier]
        .into_iter()
        .chain(profile.imu.iter())
        .chain(profile.motor.iter());
    for s in sections {
        if registry.for_section(s).is_some_and(|p| p.is_hardware()) {
            return Some(format!("[{}] {}", s.section, s.plugin));
        }
    }
    None
}

/// What went wrong setting up or running.
#[derive(Debug, thiserror::Error)]
pub enum RunFailure {
    /// The profile cannot run as it is.
    #[error("{origin}: {message}")]
    Setup {
        /// The profile.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A device failed during the run.
    #[error(transparent)]
    Device(#[from] crate::run::runner::RunError),
}

impl RunFailure {
    /// `profile` cannot run as it is, for this reason.
    fn setup(profile: &Profile, message: String) -> Self {
        RunFailure::Setup {
            origin: profile.origin.clone(),
            message,
        }
    }
}

/// How to pace a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pacing {
    /// Virtual time, as fast as the CPU allows.
    Virtual,
    /// The real-time runner.
    RealTime(RealTimeConfig),
}

/// Why a run goes in real time though it was not asked to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RealTimeBecause {
    /// This section drives real hardware (or a wire-level emulator of
    /// it), which only the real-time runner can drive: `[imu.left] bno055`.
    Hardware(String),
    /// The run is served live at this address: a live view is for
    /// watching a walk as it happens.
    Live(String),
}

impl Pacing {
    /// The one rule of how `profile` runs: in real time when `realtime` is
    /// asked for, when a device is real hardware (or its wire-level
    /// emulator), or when the run is served live; else in virtual time.
    /// With real time not asked for, says why it was chosen.
    pub fn for_profile(
        profile: &Profile,
        registry: &Registry,
        realtime: bool,
    ) -> (Pacing, Option<RealTimeBecause>) {
        let because = if realtime {
            None
        } else if let Some(section) = hardware_section(profile, registry) {
            Some(RealTimeBecause::Hardware(section))
        } else {
            let live = profile.live.as_ref().and_then(|l| l.address.clone());
            live.map(RealTimeBecause::Live)
        };
        if !realtime && because.is_none() {
            return (Pacing::Virtual, None);
        }
        let r = &profile.run;
        let config = RealTimeConfig {
            rate_hz: r.rate_hz,
            duration_s: r.duration_s,
            spin_us: r.spin_us,
            fifo_priority: (r.fifo_priority > 0).then_some(r.fifo_priority),
            lock_memory: r.lock_memory,
            cpu: r.cpu,
        };
        (Pacing::RealTime(config), because)
    }
}

/// The session: builds `profile`'s world, devices, injected faults and
/// recorder from `registry`, runs them under `pacing`, and reports. The
/// `operator` stops the run (motors ramped to zero first) or re-arms after
/// a fault; `progress` is told the share of the run done, now and then,
/// from the control loop (it must not block).
pub fn run_session(
    profile: &Profile,
    registry: &Registry,
    pacing: Pacing,
    operator: &Operator,
    progress: &mut dyn FnMut(f64),
) -> Result<RunReport, RunFailure> {
    let setup = |message: String| RunFailure::setup(profile, message);
    if let (Pacing::Virtual, Some(section)) = (&pacing, hardware_section(profile, registry)) {
        return Err(setup(format!(
            "{section} drives real hardware, which runs in real time only (exohal run switches to real time for such profiles by itself)"
        )));
    }
    let (world, handle, body, world_done, stopped_early) = match open_world(profile, registry)? {
        Some(w) => (
            Some(w.world),
            Some(w.handle),
            w.body,
            w.progress,
            Some(w.stopped_early),
        ),
        None => (None, None, None, Box::new(|_t_ns: u64| 0.0) as _, None),
    };
    let mut drive = match (pacing, world) {
        (Pacing::Virtual, Some(world)) => Drive::Virtual(world),
        (Pacing::Virtual, None) => {
            return Err(setup(format!(
                "this profile has none of {}, and virtual time needs a world",
                opening_tables(registry.worlds()).join(", ")
            )));
        }
        (Pacing::RealTime(rt), world) => Drive::RealTime(rt, world),
    };
    let run_clock = crate::RunClock::for_run();
    // The recording opens first: an existing file stops the run before any
    // device opens.
    let recorder = match &profile.run.record {
        Some(path) => {
            Some(open_recording(profile, path, &pacing).map_err(|e| setup(e.to_string()))?)
        }
        None => None,
    };
    check_faults_can_run(profile, recorder.as_ref(), &pacing)?;
    // The recorder and the operator's taps (a live server) see every
    // message.
    let sinks = Sinks::new(recorder.as_ref().map(Recorder::sink), operator.taps());
    let context = DeviceContext {
        profile,
        world: handle,
        body,
        clock: run_clock.clone(),
        shared: crate::SharedResources::default(),
        // While recording (or watched), every frame is rendered so that it
        // can be recorded.
        pixels_needed: sinks.any()
            || registry
                .for_section(&profile.classifier)
                .is_none_or(|p| p.reads_pixels()),
    };
    let mut devices = build_devices(profile, registry, &context)?;
    let classifier_engine = devices.classifier.engine();
    let mut controller = Controller::new(profile.controller).map_err(|e| setup(e.to_string()))?;
    let started = SystemTime::now();
    let clock = Instant::now();
    let cpu_before = cpu_time_s();
    sinks.log(
        0,
        LogLevel::Info,
        format!(
            "run started: {} ({}), seed {}",
            profile.origin, profile.run.mode, profile.run.seed
        ),
    );
    let mut observer = SessionObserver::new(
        &sinks,
        operator,
        Progress {
            duration_ns: profile.run.duration_s.map(|d| d * 1e9),
            world_done,
            tell: progress,
        },
        (profile.controller.safety.classifier_timeout_ms * 1e6) as u64,
    );
    let result = match &mut drive {
        Drive::Virtual(world) => {
            let config = VirtualConfig {
                rate_hz: profile.run.rate_hz,
                classifier_latency_ms: profile.run.classifier_latency_ms,
                duration_s: profile.run.duration_s,
                ..Default::default()
            };
            run_virtual(
                &mut controller,
                &mut devices,
                world.as_mut(),
                &config,
                operator,
                &sinks,
                &mut observer,
            )
            .map(|run| (RunCounts::from(&run), None))
        }
        Drive::RealTime(rt, world) => {
            let config = RealTimeConfig {
                rate_hz: profile.run.rate_hz,
                duration_s: profile.run.duration_s,
                ..*rt
            };
            run_real_time(
                &mut controller,
                devices,
                world.as_mut().map(|w| w.as_mut() as &mut dyn crate::World),
                &config,
                operator,
                sinks.clone(),
                &run_clock,
                &mut observer,
            )
            .map(|run| (RunCounts::from(&run), Some(run)))
        }
    };
    let observed = observer.finish();
    log_run_end(&sinks, &result, observed.last_tick_ns);
    drop(sinks);
    // Whatever happened, the recording is closed properly.
    let recording = match recorder {
        Some(recorder) => {
            let path = recorder.path().display().to_string();
            // A failed recording does not cost the run its summary.
            Some((path, recorder.finish()))
        }
        None => None,
    };
    let (counts, realtime) = result?;
    let injected = injected_faults(profile, &observed.zero_spans, counts.duration_ns);
    let wall_time_s = clock.elapsed().as_secs_f64();
    let cpu_s = cpu_time_s() - cpu_before;
    let mut events = Vec::with_capacity(observed.events.len());
    for e in &observed.events {
        e.summaries(&mut events);
    }
    let mut summary = summarise(
        profile,
        &observed.score,
        observed.paper_score.as_ref(),
        &counts,
        realtime.as_ref(),
        observed.rejected,
        observed.tracking_rms_rad,
        events,
        injected,
        recording.as_ref(),
        started,
        wall_time_s,
        cpu_s,
    );
    summary.replay_stopped = stopped_early.and_then(|why| why());
    summary.classifier_engine = classifier_engine;
    Ok(summary)
}

/// A run's runner, with its world.
enum Drive {
    /// Virtual time, which needs a world.
    Virtual(Box<dyn crate::World>),
    /// Real time, in a world or on real hardware everywhere.
    RealTime(RealTimeConfig, Option<Box<dyn crate::World>>),
}

/// The tables that ask for one of `worlds`, as `[world]`.
fn opening_tables<'w>(worlds: impl IntoIterator<Item = &'w Arc<dyn WorldPlugin>>) -> Vec<String> {
    worlds
        .into_iter()
        .flat_map(|w| w.tables())
        .filter(|t| t.opens_world)
        .map(|t| format!("[{}]", t.name))
        .collect()
}

/// The world a world plugin makes for `profile` (a simulated walk, a
/// recording played back), or none (real hardware everywhere, which only
/// real time runs).
fn open_world(profile: &Profile, registry: &Registry) -> Result<Option<RunWorld>, RunFailure> {
    let setup = |message: String| RunFailure::setup(profile, message);
    let serving: Vec<_> = registry
        .worlds()
        .iter()
        .filter(|w| w.serves(profile))
        .collect();
    match serving.as_slice() {
        [] => Ok(None),
        [one] => one
            .open(profile)
            .map(Some)
            .map_err(|e| setup(e.to_string())),
        several => Err(setup(format!(
            "a profile has one world, and this one has {}: keep one",
            opening_tables(several.iter().copied()).join(" and ")
        ))),
    }
}

/// Refuses the injected faults this run cannot make: a recorder fault
/// without a recording, a slow classifier in virtual time.
fn check_faults_can_run(
    profile: &Profile,
    recorder: Option<&Recorder>,
    pacing: &Pacing,
) -> Result<(), RunFailure> {
    let setup = |message: String| RunFailure::setup(profile, message);
    for fault in &profile.faults {
        match (fault.target, fault.kind.as_str(), recorder, pacing) {
            (crate::FaultTarget::Recorder, _, None, _) => {
                return Err(setup(format!(
                    "cannot inject {fault}: the run is not recorded (add --record PATH)"
                )));
            }
            (crate::FaultTarget::Recorder, _, Some(r), _) => r.inject_disk_full(fault.at_ns()),
            (crate::FaultTarget::Classifier, "slow", _, Pacing::Virtual) => {
                return Err(setup(format!(
                    "cannot inject {fault} in virtual time, where the classifier's latency is run.classifier_latency_ms; run with --realtime, or set run.classifier_latency_ms"
                )));
            }
            _ => {}
        }
    }
    Ok(())
}

/// What every device of a run is built with, besides its own section.
struct DeviceContext<'p> {
    profile: &'p Profile,
    world: Option<WorldHandle>,
    body: Option<Arc<dyn crate::BodyMotion>>,
    clock: crate::RunClock,
    shared: crate::SharedResources,
    pixels_needed: bool,
}

impl DeviceContext<'_> {
    fn for_section(&self, section: &str, leg: Option<Leg>) -> BuildContext {
        BuildContext {
            section: section.to_string(),
            leg,
            seed: self.profile.run.seed,
            world: self.world.clone(),
            pixels_needed: self.pixels_needed,
            clock: self.clock.clone(),
            body: self.body.clone(),
            shared: self.shared.clone(),
            faults: self.profile.injections_for(section),
        }
    }
}

/// Every device of `profile`, each by its section's plugin, the camera and
/// the classifier wrapped in the faults injected into them.
fn build_devices(
    profile: &Profile,
    registry: &Registry,
    context: &DeviceContext<'_>,
) -> Result<Devices, RunFailure> {
    let plugin = |s: &crate::DeviceSection| {
        registry.for_section(s).ok_or_else(|| {
            RunFailure::setup(
                profile,
                format!("[{}]: no plugin {:?}", s.section, s.plugin),
            )
        })
    };
    let e = |e: exohal_core::DeviceError| RunFailure::setup(profile, e.to_string());
    let imu = |leg: Leg| {
        let s = &profile.imu[leg.index()];
        plugin(s)?
            .imu(&s.params, &context.for_section(&s.section, Some(leg)))
            .map_err(e)
    };
    let motor = |leg: Leg| {
        let s = &profile.motor[leg.index()];
        plugin(s)?
            .motor(&s.params, &context.for_section(&s.section, Some(leg)))
            .map_err(e)
    };
    let (c, k) = (&profile.camera, &profile.classifier);
    let mut camera = plugin(c)?
        .camera(&c.params, &context.for_section(&c.section, None))
        .map_err(e)?;
    let camera_faults = profile.injections_for("camera");
    if !camera_faults.is_empty() {
        camera = Box::new(crate::run::inject::FaultyCamera::new(
            camera,
            &camera_faults,
        ));
    }
    let mut classifier = plugin(k)?
        .classifier(&k.params, &context.for_section(&k.section, None))
        .map_err(e)?;
    let classifier_faults = profile.injections_for("classifier");
    if !classifier_faults.is_empty() {
        let slow_by =
            std::time::Duration::from_secs_f64(1.5e-3 * profile.controller.vote.staleness_ms);
        classifier = Box::new(crate::run::inject::FaultyClassifier::new(
            classifier,
            &classifier_faults,
            slow_by,
        ));
    }
    Ok(Devices {
        camera,
        classifier,
        imu: [imu(Leg::Left)?, imu(Leg::Right)?],
        motor: [motor(Leg::Left)?, motor(Leg::Right)?],
    })
}

/// The run's last lines, for the recording and the taps: what the OS
/// granted or refused the real-time loop (logged at the run's start; a
/// refusal is a warning), and how the run ended.
fn log_run_end(
    sinks: &Sinks,
    result: &Result<(RunCounts, Option<RealTimeRun>), crate::run::runner::RunError>,
    last_tick_ns: u64,
) {
    if !sinks.any() {
        return;
    }
    if let Ok((_, Some(rt))) = result {
        for line in &rt.privileges {
            let level = if line.contains("refused") {
                LogLevel::Warning
            } else {
                LogLevel::Info
            };
            sinks.log(0, level, line.clone());
        }
    }
    let message = match result {
        Ok((c, _)) if c.interrupted => {
            "run interrupted; motors ramped to zero and released".to_string()
        }
        Ok(_) => "run ended".to_string(),
        Err(e) => format!("run failed: {e}"),
    };
    let level = if result.is_ok() {
        LogLevel::Info
    } else {
        LogLevel::Error
    };
    sinks.log(last_tick_ns, level, message);
}

/// Each injected fault's summary: for an IMU or a motor fault, how long
/// assistance took to reach zero from its onset, from the run's stretches
/// of zero assistance (`zero_spans`).
fn injected_faults(
    profile: &Profile,
    zero_spans: &[(u64, u64)],
    duration_ns: u64,
) -> Vec<InjectedFaultSummary> {
    profile
        .faults
        .iter()
        .map(|f| {
            let stops = matches!(
                f.target,
                crate::FaultTarget::Imu(_) | crate::FaultTarget::Motor(_)
            );
            InjectedFaultSummary {
                fault: f.to_string(),
                at_s: f.at_s,
                // The first stretch of zero assistance that lasted to the
                // onset or began after it: 0 if assistance was zero at the
                // onset already. A re-arm later does not undo it.
                time_to_zero_s: zero_spans
                    .iter()
                    .find(|&&(_, end)| end > f.at_ns())
                    .filter(|_| stops && f.at_ns() <= duration_ns)
                    .map(|&(start, _)| start.saturating_sub(f.at_ns()) as f64 * 1e-9),
                assistance_continued: !stops,
            }
        })
        .collect()
}

/// Creates the run's recording (refusing an existing file) with the
/// resolved profile as metadata.
fn open_recording(
    profile: &Profile,
    path: &std::path::Path,
    pacing: &Pacing,
) -> Result<Recorder, crate::record::RecordError> {
    let mut metadata = BTreeMap::from([
        (
            "toml".to_string(),
            toml::to_string(&profile.resolved).unwrap_or_default(),
        ),
        ("origin".to_string(), profile.origin.clone()),
        (
            "exohal_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
    ]);
    let loosened = profile.controller.safety.loosened();
    if !loosened.is_empty() {
        metadata.insert(
            "safety_loosened".to_string(),
            report::describe_loosened(&loosened),
        );
    }
    let mode = match pacing {
        Pacing::Virtual => RecordMode::BackPressure,
        Pacing::RealTime(_) => RecordMode::DropWhenFull,
    };
    // About 4 s of ticks at 100 Hz, or 1 s of frames and ticks at 1 kHz.
    Recorder::create(
        path,
        mode,
        512,
        &[(crate::record::PROFILE_METADATA, metadata)],
    )
}
