//! A run session: from a resolved profile, the world, the devices, fault
//! injection and the recorder built, driven by either runner
//! ([`Pacing`]), observed tick by tick by one closure both runners call
//! (scoring, safety and operator events, tracking: so that virtual and real
//! time report alike), and summarised in one [`RunReport`]. The operator steers it through an
//! [`Operator`]: re-arm after a fault, stop.

mod report;

pub use crate::profile::world::{RunWorld, WorldHandle, WorldPlugin};
pub use report::{
    ClientBehind, DeviceFailureSummary, GainTime, InjectedFaultSummary, LiveSummary,
    RecordingSummary, RunReport, SafetyEventSummary, Wall, describe_loosened,
};

use crate::record::SafetyEvent;
use crate::record::{LogLevel, Sinks};
use crate::run::operator::Operator;
use crate::{
    BuildContext, Devices, Profile, RealTimeConfig, RecordMode, Recorder, Registry, StepScorer,
    TickView, VirtualConfig, run_real_time, run_virtual,
};
use exohal_core::{Controller, Leg};
use report::{NotedEvent, RunCounts, cpu_time_s, note, summarise};
use std::collections::BTreeMap;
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
    let setup = |message: String| RunFailure::Setup {
        origin: profile.origin.clone(),
        message,
    };
    if let (Pacing::Virtual, Some(section)) = (&pacing, hardware_section(profile, registry)) {
        return Err(setup(format!(
            "{section} drives real hardware, which runs in real time only (exohal run switches to real time for such profiles by itself)"
        )));
    }
    // The world: the one a world plugin makes for this profile (a
    // simulated walk, a recording played back), or none (real hardware
    // everywhere).
    let serving: Vec<_> = registry
        .worlds()
        .iter()
        .filter(|w| w.serves(profile))
        .collect();
    let run_world = match serving.as_slice() {
        [] if matches!(pacing, Pacing::Virtual) => {
            let tables: Vec<String> = registry
                .worlds()
                .iter()
                .map(|w| format!("[{}]", w.table()))
                .collect();
            return Err(setup(format!(
                "this profile has none of {}, and virtual time needs a world",
                tables.join(", ")
            )));
        }
        [] => None,
        [one] => Some(one.open(profile).map_err(|e| setup(e.to_string()))?),
        several => {
            let tables: Vec<String> = several.iter().map(|w| format!("[{}]", w.table())).collect();
            return Err(setup(format!(
                "a profile has one world, and this one has {}: keep one",
                tables.join(" and ")
            )));
        }
    };
    let (mut world, handle, body, done, stopped_early) = match run_world {
        Some(w) => (
            Some(w.world),
            Some(w.handle),
            w.body,
            w.progress,
            Some(w.stopped_early),
        ),
        None => (None, None, None, Box::new(|_t_ns: u64| 0.0) as _, None),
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
    for fault in &profile.faults {
        match (fault.target, fault.kind.as_str(), &recorder, &pacing) {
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
    // The recorder and the operator's taps (a live server) see every
    // message.
    let sinks = Sinks::new(recorder.as_ref().map(Recorder::sink), operator.taps());
    // While recording (or watched), every frame is rendered so that it can
    // be recorded.
    let pixels_needed = sinks.any()
        || registry
            .for_section(&profile.classifier)
            .is_none_or(|p| p.reads_pixels());
    let shared = crate::SharedResources::default();
    let ctx = |section: &str, leg: Option<Leg>| BuildContext {
        section: section.to_string(),
        leg,
        seed: profile.run.seed,
        world: handle.clone(),
        pixels_needed,
        clock: run_clock.clone(),
        body: body.clone(),
        shared: shared.clone(),
        faults: profile.injections_for(section),
    };
    let plugin = |s: &crate::DeviceSection| {
        registry
            .for_section(s)
            .ok_or_else(|| setup(format!("[{}]: no plugin {:?}", s.section, s.plugin)))
    };
    let e = |e: exohal_core::DeviceError| setup(e.to_string());
    let (c, k) = (&profile.camera, &profile.classifier);
    let imu = |leg: Leg| {
        let s = &profile.imu[leg.index()];
        plugin(s)?
            .imu(&s.params, &ctx(&s.section, Some(leg)))
            .map_err(e)
    };
    let motor = |leg: Leg| {
        let s = &profile.motor[leg.index()];
        plugin(s)?
            .motor(&s.params, &ctx(&s.section, Some(leg)))
            .map_err(e)
    };
    let mut camera = plugin(c)?
        .camera(&c.params, &ctx(&c.section, None))
        .map_err(e)?;
    let camera_faults = profile.injections_for("camera");
    if !camera_faults.is_empty() {
        camera = Box::new(crate::run::inject::FaultyCamera::new(
            camera,
            &camera_faults,
        ));
    }
    let mut classifier = plugin(k)?
        .classifier(&k.params, &ctx(&k.section, None))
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
    let classifier_engine = classifier.engine();
    let mut devices = Devices {
        camera,
        classifier,
        imu: [imu(Leg::Left)?, imu(Leg::Right)?],
        motor: [motor(Leg::Left)?, motor(Leg::Right)?],
    };
    let mut controller = Controller::new(profile.controller).map_err(|e| setup(e.to_string()))?;
    let mut scorer = StepScorer::new();
    // Safety events as they happen, kept compact: the callback runs inside
    // the control loop, where nothing allocates (room for 4096 events is
    // made before the run; the strings are made after it).
    let mut events: Vec<NotedEvent> = Vec::with_capacity(4096);
    let mut rejected = 0u64;
    let started = SystemTime::now();
    let clock = Instant::now();
    let cpu_before = cpu_time_s();
    let duration_ns = profile.run.duration_s.map(|d| d * 1e9);
    let mut previous_state = None;
    let mut awaiting_zero: Option<usize> = None;
    let mut released_since: Option<u64> = None;
    let mut zero_spans: Vec<(u64, u64)> = Vec::with_capacity(1024);
    let mut vision_ok: Option<bool> = None;
    let mut first_tick_ns: Option<u64> = None;
    let never_started_ns = (profile.controller.safety.classifier_timeout_ms * 1e6) as u64;
    let mut recording_stopped = false;
    let mut tracking = [(0.0f64, 0u64); 2];
    let mut last_tick_ns = 0u64;
    sinks.log(
        0,
        LogLevel::Info,
        format!(
            "run started: {} ({}), seed {}",
            profile.origin, profile.run.mode, profile.run.seed
        ),
    );
    let mut on_tick = |view: &TickView<'_>| {
        let (out, truth) = (view.output, view.truth);
        sinks.tick(view);
        // What the operator did since the last tick, recorded at this one.
        operator.drain_notes(&mut |n| {
            let event = SafetyEvent::Operator {
                t_ns: out.t_ns,
                note: n,
            };
            sinks.safety_event(&event);
            note(&mut events, event);
        });
        scorer.observe(out, truth);
        if out.t_ns % 1_000_000_000 < 10_000_000 {
            let share = match duration_ns {
                Some(d) => out.t_ns as f64 / d,
                None => done(out.t_ns),
            };
            progress(share.clamp(0.0, 1.0));
        }
        rejected += u64::from(out.rejected_classifications);
        for (i, leg) in out.legs.iter().enumerate() {
            if !out.commands[i].is_release() {
                let e = leg.theta_ref_rad - leg.motor_position_rad;
                tracking[i].0 += e * e;
                tracking[i].1 += 1;
            }
        }
        use exohal_core::control::SafetyState;
        if previous_state == Some(SafetyState::Released) && out.safety.state == SafetyState::Active
        {
            let event = SafetyEvent::Rearmed(out.t_ns);
            sinks.safety_event(&event);
            note(&mut events, event);
        }
        if !out.safety.new.is_empty() {
            let event = SafetyEvent::Faults {
                t_ns: out.t_ns,
                faults: out.safety.new,
                state: out.safety.state,
                before: previous_state,
            };
            sinks.safety_event(&event);
            let at = note(&mut events, event);
            if previous_state == Some(SafetyState::Active) {
                awaiting_zero = at;
            }
        }
        previous_state = Some(out.safety.state);
        // Zero assistance: every motor released, or sent nothing.
        let zero = view.sent.iter().all(|s| s.is_none_or(|c| c.is_release()));
        // Each stretch of zero assistance, for the injected faults' time to
        // zero (a re-arm after one ends it; room made before the run).
        match (zero, released_since.is_some()) {
            (true, false) if zero_spans.len() < zero_spans.capacity() => {
                zero_spans.push((out.t_ns, u64::MAX));
            }
            (false, true) => {
                if let Some(span) = zero_spans.last_mut() {
                    span.1 = out.t_ns;
                }
            }
            _ => {}
        }
        if zero {
            released_since.get_or_insert(out.t_ns);
            if let Some(noted) = awaiting_zero.take().and_then(|i| events.get_mut(i)) {
                noted.zero_ns = Some(out.t_ns);
            }
        } else {
            released_since = None;
        }
        // Vision is lost once it had been there, and restored after that;
        // vision that is not there a classifier timeout after the first
        // tick never started, and is lost too.
        let first_ns = *first_tick_ns.get_or_insert(out.t_ns);
        match (vision_ok, out.safety.vision_ok) {
            (None, true) => vision_ok = Some(true),
            (None, false) if out.t_ns.saturating_sub(first_ns) >= never_started_ns => {
                vision_ok = Some(false);
                let event = SafetyEvent::VisionNeverStarted(out.t_ns);
                sinks.safety_event(&event);
                note(&mut events, event);
            }
            (Some(was), now) if was != now => {
                vision_ok = Some(now);
                let event = if now {
                    SafetyEvent::VisionRestored(out.t_ns)
                } else {
                    SafetyEvent::VisionLost(out.t_ns)
                };
                sinks.safety_event(&event);
                note(&mut events, event);
            }
            _ => {}
        }
        if !recording_stopped && sinks.recording_failed() {
            recording_stopped = true;
            note(&mut events, SafetyEvent::RecordingStopped(out.t_ns));
        }
        last_tick_ns = out.t_ns;
    };
    let result = match pacing {
        Pacing::Virtual => {
            let config = VirtualConfig {
                rate_hz: profile.run.rate_hz,
                classifier_latency_ms: profile.run.classifier_latency_ms,
                duration_s: profile.run.duration_s,
                ..Default::default()
            };
            // Checked above: a virtual-time profile has a world.
            let run = match world.as_deref_mut() {
                Some(world) => run_virtual(
                    &mut controller,
                    &mut devices,
                    world,
                    &config,
                    operator,
                    &sinks,
                    &mut on_tick,
                ),
                None => Err(crate::run::runner::RunError::Device {
                    device: "world",
                    error: exohal_core::DeviceError::new(
                        exohal_core::ErrorKind::Config,
                        "virtual time needs a [world] or a [replay]",
                    ),
                }),
            };
            run.map(|run| {
                let counts = RunCounts {
                    ticks: run.ticks,
                    duration_ns: run.duration_ns,
                    frames: run.frames,
                    classified: run.classified,
                    frames_dropped: run.frames_dropped,
                    classifier_errors: run.classifier_errors,
                    defective_frames: run.defective_frames,
                    unreadable_frames: run.unreadable_frames,
                    camera_errors: run.camera_errors.clone(),
                    interrupted: run.interrupted,
                    failures: run.failures.list(),
                };
                (counts, None)
            })
        }
        Pacing::RealTime(rt) => {
            let config = RealTimeConfig {
                rate_hz: profile.run.rate_hz,
                duration_s: profile.run.duration_s,
                ..rt
            };
            let run = run_real_time(
                &mut controller,
                devices,
                world.as_mut().map(|w| w.as_mut() as &mut dyn crate::World),
                &config,
                operator,
                sinks.clone(),
                &run_clock,
                &mut on_tick,
            );
            run.map(|run| {
                let counts = RunCounts {
                    ticks: run.ticks,
                    duration_ns: run.duration_ns,
                    frames: run.classified,
                    classified: run.classified,
                    frames_dropped: run.classifications_dropped,
                    classifier_errors: 0,
                    defective_frames: run.defective_frames,
                    unreadable_frames: run.unreadable_frames,
                    camera_errors: run.camera_errors.clone(),
                    interrupted: run.interrupted,
                    failures: run.failures.list(),
                };
                (counts, Some(run))
            })
        }
    };
    // The run's last lines, for the recording and the taps.
    if sinks.any() {
        // What the OS granted or refused the real-time loop, logged
        // at the run's start (a refusal is a warning).
        if let Ok((_, Some(rt))) = &result {
            for line in &rt.privileges {
                let level = if line.contains("refused") {
                    LogLevel::Warning
                } else {
                    LogLevel::Info
                };
                sinks.log(0, level, line.clone());
            }
        }
        let message = match &result {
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
    let injected: Vec<InjectedFaultSummary> = profile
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
                    .filter(|_| stops && f.at_ns() <= counts.duration_ns)
                    .map(|&(start, _)| start.saturating_sub(f.at_ns()) as f64 * 1e-9),
                assistance_continued: !stops,
            }
        })
        .collect();
    let wall_time_s = clock.elapsed().as_secs_f64();
    let cpu_s = cpu_time_s() - cpu_before;
    let score = scorer.score();
    let paper_score = scorer.paper_score();
    let tracking_rms = tracking.map(|(sum, n)| if n > 0 { (sum / n as f64).sqrt() } else { 0.0 });
    let mut summary = summarise(
        profile,
        &score,
        paper_score.as_ref(),
        &counts,
        realtime.as_ref(),
        rejected,
        tracking_rms,
        {
            let mut out = Vec::with_capacity(events.len());
            for e in &events {
                e.summaries(&mut out);
            }
            out
        },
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
