//! `exohal run`: a profile's devices built from the registry, driven by a
//! runner, scored, and summarised.

use crate::report::StepReport;
use exohal_bno055::Bno055Plugin;
use exohal_core::{Controller, Leg};
use exohal_hal::record::LogLevel;
use exohal_hal::{
    BuildContext, Devices, Profile, RealTimeConfig, RealTimeRun, RecordMode, RecordStats, Recorder,
    Registry, RunScore, StepScorer, TickView, VirtualConfig, run_real_time, run_virtual,
};
use exohal_replay::{ReplayPlugin, ReplayWorld};
use exohal_sim::{SimBody, SimPlugin, SimRunWorld, WorldConfig};
use exohal_stub::plugin::{ConstantPlugin, StubPlugin};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Loads profile `spec` with `overrides` and checks everything in it,
/// `[world]` included, before anything opens.
pub fn load_profile(
    spec: &str,
    overrides: &[String],
    registry: &Registry,
    dir: Option<&std::path::Path>,
) -> Result<Profile, exohal_hal::ProfileError> {
    let profile = Profile::load(spec, overrides, registry, dir)?;
    for (key, table) in [("world", &profile.world), ("course", &profile.course)] {
        if let Some(table) = table {
            WorldConfig::parse(table).map_err(|message| exohal_hal::ProfileError {
                origin: profile.origin.clone(),
                line: None,
                key: Some(key.into()),
                message,
            })?;
        }
    }
    Ok(profile)
}

/// The built-in plugins.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Box::new(SimPlugin));
    r.register(Box::new(StubPlugin));
    r.register(Box::new(ConstantPlugin));
    r.register(Box::new(ReplayPlugin));
    r.register(Box::new(Bno055Plugin));
    r.register(Box::new(exohal_ak60::plugin::Ak60Plugin));
    r.register(Box::new(exohal_c920::plugin::C920Plugin));
    r.register(Box::new(exohal_c920::plugin::ImagesPlugin));
    r.register(Box::new(exohal_candle::plugin::CandlePlugin));
    r.set_search_path(plugin_search_path());
    r
}

/// Where plugins named in a profile but not built in are looked for: each
/// folder of `EXOHAL_PLUGIN_PATH` (separated by `:`), then the folder of the
/// exohal executable (where `cargo build` puts the workspace's plugin
/// libraries).
pub fn plugin_search_path() -> Vec<std::path::PathBuf> {
    let mut dirs: Vec<std::path::PathBuf> = std::env::var_os("EXOHAL_PLUGIN_PATH")
        .map(|v| {
            std::env::split_paths(&v)
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        })
        .unwrap_or_default();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.to_path_buf()))
    {
        dirs.push(dir);
    }
    dirs
}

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
    Device(#[from] exohal_hal::virtual_time::RunError),
}

/// A safety event as the summary reports it (`safety_events` in `--json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SafetyEventSummary {
    /// Run time, s.
    pub t_s: f64,
    /// The device concerned: `imu.left`, `motor.right`, `camera`,
    /// `classifier`, `recorder`, `process` (a signal) or `operator`.
    pub device: String,
    /// What happened: a fault's name (`imu-timeout`), `vision-lost`,
    /// `vision-restored`, `recording-stopped` or `re-armed`.
    pub kind: String,
    /// The fault as the supervisor names it, leg included
    /// (`imu-timeout (left)`); for other events, the kind.
    pub faults: String,
    /// What the controller did.
    pub action: String,
    /// The supervisor's state after it (`unchanged` for events that do not
    /// move it: vision lost or restored, the recording stopping).
    pub state: String,
    /// From this event to zero assistance (every motor released, or sent
    /// nothing), s: for the event that tripped the supervisor; 0 when
    /// assistance was already zero.
    pub time_to_zero_s: Option<f64>,
}

/// A safety event as the control loop notes it (no allocation).
#[derive(Clone, Copy, Debug)]
enum SafetyEvent {
    /// The operator re-armed the controller at this tick.
    Rearmed(u64),
    /// These faults appeared at this tick, leaving the supervisor in this
    /// state; the state before; when assistance reached zero afterwards.
    Faults {
        t_ns: u64,
        faults: exohal_core::control::FaultSet,
        state: exohal_core::control::SafetyState,
        before: Option<exohal_core::control::SafetyState>,
        zero_ns: Option<u64>,
    },
    /// Classifications stopped arriving: Vision Off gains from now on.
    VisionLost(u64),
    /// Classifications arrive again.
    VisionRestored(u64),
    /// The recording failed (a full disk); the run goes on.
    RecordingStopped(u64),
}

const VISION_LOST: &str = "vision-lost";
const VISION_LOST_ACTION: &str = "degraded to Vision Off gains; assistance goes on";
const VISION_RESTORED: &str = "vision-restored";
const VISION_RESTORED_ACTION: &str = "Vision On gains again from the next step";
const REARMED: &str = "re-armed";
const REARMED_ACTION: &str = "assistance resumes";

/// Notes `event` if there is room left (the list's room is made before the
/// run: the control loop never allocates); returns where it went.
fn note(events: &mut Vec<SafetyEvent>, event: SafetyEvent) -> Option<usize> {
    (events.len() < events.capacity()).then(|| {
        events.push(event);
        events.len() - 1
    })
}
use exohal_hal::inject::fault_device;

impl SafetyEvent {
    fn summaries(self, out: &mut Vec<SafetyEventSummary>) {
        use exohal_core::control::SafetyState;
        let state_name = |s: SafetyState| format!("{s:?}").to_lowercase();
        let other =
            |t_ns: u64, device: &str, kind: &str, action: &str, state: &str| SafetyEventSummary {
                t_s: t_ns as f64 * 1e-9,
                device: device.into(),
                kind: kind.into(),
                faults: kind.into(),
                action: action.into(),
                state: state.into(),
                time_to_zero_s: None,
            };
        match self {
            SafetyEvent::Rearmed(t_ns) => {
                out.push(other(t_ns, "operator", REARMED, REARMED_ACTION, "active"))
            }
            SafetyEvent::VisionLost(t_ns) => out.push(other(
                t_ns,
                "vision",
                VISION_LOST,
                VISION_LOST_ACTION,
                "unchanged",
            )),
            SafetyEvent::VisionRestored(t_ns) => out.push(other(
                t_ns,
                "vision",
                VISION_RESTORED,
                VISION_RESTORED_ACTION,
                "unchanged",
            )),
            SafetyEvent::RecordingStopped(t_ns) => out.push(other(
                t_ns,
                "recorder",
                "recording-stopped",
                "recording stopped (the file is readable up to its last complete chunk); assistance goes on",
                "unchanged",
            )),
            SafetyEvent::Faults {
                t_ns,
                faults,
                state,
                before,
                zero_ns,
            } => {
                for (i, fault) in faults.iter().enumerate() {
                    let action = exohal_hal::inject::fault_action(before);
                    out.push(SafetyEventSummary {
                        t_s: t_ns as f64 * 1e-9,
                        device: fault_device(fault).into(),
                        kind: fault.kind.name().into(),
                        faults: fault.to_string(),
                        action: action.into(),
                        state: state_name(state),
                        // Once per event: on its first fault.
                        time_to_zero_s: match before {
                            _ if i > 0 => None,
                            Some(SafetyState::Active) => {
                                zero_ns.map(|z| z.saturating_sub(t_ns) as f64 * 1e-9)
                            }
                            Some(SafetyState::Ramping) => None,
                            _ => Some(0.0),
                        },
                    });
                }
            }
        }
    }
}

/// An injected fault and what followed, as the summary reports it
/// (`injected_faults` in `--json`), measured from the fault's onset.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InjectedFaultSummary {
    /// `DEVICE:KIND@T_S`.
    pub fault: String,
    /// Onset, s of run time.
    pub at_s: f64,
    /// From the onset to zero assistance for the rest of the run, s (0 if
    /// it was zero already); `None` for faults that do not stop assistance
    /// (camera, classifier, recorder), or if assistance never stopped.
    pub time_to_zero_s: Option<f64>,
    /// Whether assistance went on (vision and recorder faults).
    pub assistance_continued: bool,
}

/// A device that failed during the run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceFailureSummary {
    /// Run time, s.
    pub t_s: f64,
    /// The device (`imu.left`).
    pub device: String,
    /// What its driver said.
    pub error: String,
}

/// Per-leg time under each gain, s.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GainTime {
    /// Assisted with `M_IS`.
    #[serde(rename = "IS")]
    pub incline_stairs: f64,
    /// Assisted with `M_LG`.
    #[serde(rename = "LG")]
    pub level_ground: f64,
    /// Assisted with `M_DS`.
    #[serde(rename = "DS")]
    pub decline_stairs: f64,
    /// Motor released.
    pub released: f64,
}

/// Everything that depends on the wall clock.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Wall {
    /// Start, seconds since the Unix epoch.
    pub started_at_unix_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// CPU time of the process during the run, s.
    pub cpu_time_s: f64,
    /// Run time over wall time.
    pub speed_vs_real_time: f64,
    /// Real-time runs: median lateness of a tick's wake-up, µs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter_p50_us: Option<f64>,
    /// Real-time runs: 99th percentile lateness, µs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter_p99_us: Option<f64>,
    /// Real-time runs: largest lateness, µs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter_max_us: Option<f64>,
    /// Real-time runs: ticks whose work ended after the next deadline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deadline_misses: Option<u64>,
    /// Real-time runs: what the OS granted or refused.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub privileges: Vec<String>,
    /// Recorded runs: time the recorder thread spent JPEG-encoding frames, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorder_jpeg_s: Option<f64>,
    /// Recorded runs: time the recorder thread spent serialising and
    /// writing everything else, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorder_write_s: Option<f64>,
}

/// What a recorded run wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecordingSummary {
    /// The MCAP file.
    pub path: String,
    /// Messages written, all channels.
    pub messages: u64,
    /// Camera frames written.
    pub frames: u64,
    /// Messages dropped because the queue was full (real time only; virtual
    /// time waits for the recorder instead).
    pub dropped: u64,
    /// File size, bytes.
    pub bytes: u64,
}

fn cpu_time_s() -> f64 {
    // /proc/self/stat fields 14 and 15: user and system time in clock ticks.
    let ticks_per_s = 100.0;
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let after = s.rsplit_once(')')?.1;
            let f: Vec<&str> = after.split_whitespace().collect();
            Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / ticks_per_s)
        })
        .unwrap_or(0.0)
}

/// The summary of a run, as printed and as `--json` writes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The profile's origin.
    pub profile: String,
    /// Exo Off, Vision Off or Vision On.
    pub mode: String,
    /// The run's seed.
    pub seed: u64,
    /// Whether Ctrl-C or SIGTERM ended the run early.
    pub interrupted: bool,
    /// Run time, s.
    pub duration_s: f64,
    /// Steps, per-step precision, confusion, transition accuracy.
    #[serde(flatten)]
    pub decisions: StepReport,
    /// Time spent under each gain, per leg.
    pub time_in_gain_s: BTreeMap<&'static str, GainTime>,
    /// RMS of θref − motor position while assisted, per leg, rad.
    pub tracking_rms_rad: BTreeMap<&'static str, f64>,
    /// Counts of the run.
    pub counts: BTreeMap<&'static str, u64>,
    /// Safety events, in order.
    pub safety_events: Vec<SafetyEventSummary>,
    /// The faults injected (`--fault`, `[[faults]]`), each with the time
    /// from its onset to zero assistance.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub injected_faults: Vec<InjectedFaultSummary>,
    /// Devices that failed for good during the run (the run went on without
    /// them, assistance stopped for an IMU or a motor).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub device_failures: Vec<DeviceFailureSummary>,
    /// The recording, when the run was recorded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingSummary>,
    /// Why the recording failed, if it did (the run itself went on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording_error: Option<String>,
    /// What devices reported when they were stopped (a calibration profile
    /// that could not be saved, say); the run itself ended normally.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stop_errors: Vec<String>,
    /// Replays only: why the recording played back ended before its end
    /// (a killed writer's file, a damaged one); what came before played.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay_stopped: Option<String>,
    /// What computes the classifier's outputs (the candle plugin's engine
    /// and kernels), null where the classifier does not say.
    pub classifier_engine: Option<exohal_core::ClassifierEngine>,
    /// Figures that depend on the wall clock (everything else is
    /// reproducible from the seed).
    pub wall: Wall,
}

/// How to pace a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pacing {
    /// Virtual time, as fast as the CPU allows.
    Virtual,
    /// The real-time runner.
    RealTime(RealTimeConfig),
}

/// What device plugins downcast to find the world they share.
type WorldHandle = std::sync::Arc<dyn std::any::Any + Send + Sync>;
/// The share of the run done at a tick time.
type Progress = Box<dyn Fn(u64) -> f64>;

/// Builds the profile's devices and runs them. `stop` ends the run early
/// (motors ramped to zero first); `progress` is told the share of the run
/// done, now and then.
pub fn run_profile(
    profile: &Profile,
    registry: &Registry,
    pacing: Pacing,
    stop: &AtomicBool,
    rearm: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<Summary, RunFailure> {
    let setup = |message: String| RunFailure::Setup {
        origin: profile.origin.clone(),
        message,
    };
    if let (Pacing::Virtual, Some(section)) = (&pacing, hardware_section(profile, registry)) {
        return Err(setup(format!(
            "{section} drives real hardware, which runs in real time only (exohal run switches to real time for such profiles by itself)"
        )));
    }
    // The world: a simulated one, a recording played back, or none (real
    // hardware everywhere).
    let mut body: Option<std::sync::Arc<dyn exohal_hal::BodyMotion>> = None;
    let mut replay_world: Option<ReplayWorld> = None;
    let (mut world, handle, done): (
        Option<Box<dyn exohal_hal::World>>,
        Option<WorldHandle>,
        Progress,
    ) = match (&profile.world, &profile.replay) {
        (Some(table), None) => {
            let shared = WorldConfig::build(table, profile.run.seed)
                .map_err(|m| setup(format!("[world] {m}")))?;
            body = Some(std::sync::Arc::new(SimBody(shared.clone())));
            let sim = SimRunWorld(shared.clone());
            let handle = sim.handle();
            let length_m = shared.lock().map_or(1.0, |w| w.path().length_m());
            let done = move |_t_ns: u64| {
                shared
                    .lock()
                    .map_or(0.0, |w| w.sample().distance_m / length_m)
            };
            (Some(Box::new(sim)), Some(handle), Box::new(done))
        }
        (None, Some(replay)) => {
            if replay.file.as_os_str().is_empty() {
                return Err(setup(
                    "replay.file is not set: name the recording with --set replay.file=run.mcap"
                        .into(),
                ));
            }
            let tape = ReplayWorld::open(&replay.file).map_err(setup)?;
            let handle = tape.handle();
            replay_world = Some(tape.clone());
            let playing = tape.clone();
            let done = move |t_ns: u64| playing.progress(t_ns);
            (Some(Box::new(tape)), Some(handle), Box::new(done))
        }
        (Some(_), Some(_)) => {
            return Err(setup(
                "a profile has either [world] (simulation) or [replay] (a recording), not both"
                    .into(),
            ));
        }
        (None, None) => {
            if matches!(pacing, Pacing::Virtual) {
                return Err(setup("this profile has no [world] and no [replay], and virtual time needs one of them".into()));
            }
            (None, None, Box::new(|_t_ns: u64| 0.0))
        }
    };
    let run_clock = exohal_hal::RunClock::for_run();
    // The recording opens first: an existing file stops the run before any
    // device opens.
    let recorder = match &profile.run.record {
        Some(path) => {
            Some(open_recording(profile, path, &pacing).map_err(|e| setup(e.to_string()))?)
        }
        None => None,
    };
    for fault in &profile.faults {
        match (fault.target, fault.kind, &recorder, &pacing) {
            (exohal_hal::FaultTarget::Recorder, _, None, _) => {
                return Err(setup(format!(
                    "cannot inject {fault}: the run is not recorded (add --record PATH)"
                )));
            }
            (exohal_hal::FaultTarget::Recorder, _, Some(r), _) => r.inject_disk_full(fault.at_ns()),
            (exohal_hal::FaultTarget::Classifier, "slow", _, Pacing::Virtual) => {
                return Err(setup(format!(
                    "cannot inject {fault} in virtual time, where the classifier's latency is run.classifier_latency_ms; run with --realtime, or set run.classifier_latency_ms"
                )));
            }
            _ => {}
        }
    }
    let sink = recorder.as_ref().map(Recorder::sink);
    // While recording, every frame is rendered so that it can be recorded.
    let pixels_needed = recorder.is_some()
        || registry
            .for_section(&profile.classifier)
            .is_none_or(|p| p.reads_pixels());
    let shared = exohal_hal::SharedResources::default();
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
    let plugin = |s: &exohal_hal::DeviceSection| {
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
        camera = Box::new(exohal_hal::inject::FaultyCamera::new(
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
        classifier = Box::new(exohal_hal::inject::FaultyClassifier::new(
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
    let mut events: Vec<SafetyEvent> = Vec::with_capacity(4096);
    let mut rejected = 0u64;
    let started = SystemTime::now();
    let clock = Instant::now();
    let cpu_before = cpu_time_s();
    let duration_ns = profile.run.duration_s.map(|d| d * 1e9);
    let mut previous_state = None;
    let mut awaiting_zero: Option<usize> = None;
    let mut released_since: Option<u64> = None;
    let mut vision_ok: Option<bool> = None;
    let mut recording_stopped = false;
    let mut tracking = [(0.0f64, 0u64); 2];
    let mut last_tick_ns = 0u64;
    if let Some(sink) = &sink {
        sink.log(
            0,
            LogLevel::Info,
            format!(
                "run started: {} ({}), seed {}",
                profile.origin, profile.run.mode, profile.run.seed
            ),
        );
    }
    let mut on_tick = |view: &TickView<'_>| {
        let (out, truth) = (view.output, view.truth);
        if let Some(sink) = &sink {
            sink.tick(view);
        }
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
            if let Some(sink) = &sink {
                sink.event(out.t_ns, "operator", REARMED, REARMED_ACTION);
            }
            note(&mut events, SafetyEvent::Rearmed(out.t_ns));
        }
        if !out.safety.new.is_empty() {
            if let Some(sink) = &sink {
                sink.safety(out.t_ns, out.safety.new, out.safety.state, previous_state);
            }
            let at = note(
                &mut events,
                SafetyEvent::Faults {
                    t_ns: out.t_ns,
                    faults: out.safety.new,
                    state: out.safety.state,
                    before: previous_state,
                    zero_ns: None,
                },
            );
            if previous_state == Some(SafetyState::Active) {
                awaiting_zero = at;
            }
        }
        previous_state = Some(out.safety.state);
        // Zero assistance: every motor released, or sent nothing.
        let zero = view.sent.iter().all(|s| s.is_none_or(|c| c.is_release()));
        if zero {
            released_since.get_or_insert(out.t_ns);
            if let Some(SafetyEvent::Faults { zero_ns, .. }) =
                awaiting_zero.take().and_then(|i| events.get_mut(i))
            {
                *zero_ns = Some(out.t_ns);
            }
        } else {
            released_since = None;
        }
        // Vision is lost once it had been there, and restored after that.
        match (vision_ok, out.safety.vision_ok) {
            (None, true) => vision_ok = Some(true),
            (Some(was), now) if was != now => {
                vision_ok = Some(now);
                let (kind, action, event) = if now {
                    (
                        VISION_RESTORED,
                        VISION_RESTORED_ACTION,
                        SafetyEvent::VisionRestored(out.t_ns),
                    )
                } else {
                    (
                        VISION_LOST,
                        VISION_LOST_ACTION,
                        SafetyEvent::VisionLost(out.t_ns),
                    )
                };
                if let Some(sink) = &sink {
                    sink.event(out.t_ns, "vision", kind, action);
                }
                note(&mut events, event);
            }
            _ => {}
        }
        if !recording_stopped && sink.as_ref().is_some_and(|s| s.failed()) {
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
                    stop,
                    sink.as_ref(),
                    &mut on_tick,
                ),
                None => Err(exohal_hal::virtual_time::RunError::Device {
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
                world
                    .as_mut()
                    .map(|w| w.as_mut() as &mut dyn exohal_hal::World),
                &config,
                stop,
                rearm,
                sink.clone(),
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
                    interrupted: run.interrupted,
                    failures: run.failures.list(),
                };
                (counts, Some(run))
            })
        }
    };
    // Whatever happened, the recording is closed properly.
    let recording = match recorder {
        Some(recorder) => {
            if let Some(sink) = &sink {
                // What the OS granted or refused the real-time loop, logged
                // at the run's start (a refusal is a warning).
                if let Ok((_, Some(rt))) = &result {
                    for line in &rt.privileges {
                        let level = if line.contains("refused") {
                            LogLevel::Warning
                        } else {
                            LogLevel::Info
                        };
                        sink.log(0, level, line.clone());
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
                sink.log(last_tick_ns, level, message);
            }
            drop(sink);
            let path = recorder.path().display().to_string();
            // A failed recording does not cost the run its summary.
            match recorder.finish() {
                Ok(stats) => Some((path, Ok(stats))),
                Err(e) => Some((path, Err(e.to_string()))),
            }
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
                exohal_hal::FaultTarget::Imu(_) | exohal_hal::FaultTarget::Motor(_)
            );
            InjectedFaultSummary {
                fault: f.to_string(),
                at_s: f.at_s,
                time_to_zero_s: released_since
                    .filter(|_| stops && f.at_ns() <= counts.duration_ns)
                    .map(|r| r.saturating_sub(f.at_ns()) as f64 * 1e-9),
                assistance_continued: !stops,
            }
        })
        .collect();
    let wall_time_s = clock.elapsed().as_secs_f64();
    let cpu_s = cpu_time_s() - cpu_before;
    let score = scorer.score();
    let tracking_rms = tracking.map(|(sum, n)| if n > 0 { (sum / n as f64).sqrt() } else { 0.0 });
    let mut summary = summarise(
        profile,
        &score,
        &counts,
        realtime.as_ref(),
        rejected,
        tracking_rms,
        {
            let mut out = Vec::with_capacity(events.len());
            for e in events {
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
    summary.replay_stopped = replay_world.and_then(|w| w.read_error());
    summary.classifier_engine = classifier_engine;
    Ok(summary)
}

/// Creates the run's recording (refusing an existing file) with the
/// resolved profile as metadata.
fn open_recording(
    profile: &Profile,
    path: &std::path::Path,
    pacing: &Pacing,
) -> Result<Recorder, exohal_hal::record::RecordError> {
    let metadata = BTreeMap::from([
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
    let mode = match pacing {
        Pacing::Virtual => RecordMode::BackPressure,
        Pacing::RealTime(_) => RecordMode::DropWhenFull,
    };
    // About 4 s of ticks at 100 Hz, or 1 s of frames and ticks at 1 kHz.
    Recorder::create(
        path,
        mode,
        512,
        &[(exohal_hal::record::PROFILE_METADATA, metadata)],
    )
}

/// The counts both runners report.
struct RunCounts {
    ticks: u64,
    duration_ns: u64,
    frames: u64,
    classified: u64,
    frames_dropped: u64,
    classifier_errors: u64,
    defective_frames: u64,
    interrupted: bool,
    failures: Vec<(u64, &'static str, String)>,
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    profile: &Profile,
    score: &RunScore,
    run: &RunCounts,
    realtime: Option<&RealTimeRun>,
    rejected: u64,
    tracking_rms: [f64; 2],
    safety_events: Vec<SafetyEventSummary>,
    injected_faults: Vec<InjectedFaultSummary>,
    recording: Option<&(String, Result<RecordStats, String>)>,
    started: SystemTime,
    wall_time_s: f64,
    cpu_time_s: f64,
) -> Summary {
    let duration_s = run.duration_ns as f64 * 1e-9;
    Summary {
        profile: profile.origin.clone(),
        mode: profile.run.mode.to_string(),
        seed: profile.run.seed,
        interrupted: run.interrupted,
        duration_s,
        decisions: StepReport::from_score(score),
        time_in_gain_s: Leg::BOTH
            .iter()
            .map(|leg| {
                let a = score.assisted_s[leg.index()];
                (
                    leg.name(),
                    GainTime {
                        incline_stairs: a[0],
                        level_ground: a[1],
                        decline_stairs: a[2],
                        released: score.released_s[leg.index()],
                    },
                )
            })
            .collect(),
        tracking_rms_rad: BTreeMap::from([("left", tracking_rms[0]), ("right", tracking_rms[1])]),
        counts: BTreeMap::from([
            ("ticks", run.ticks),
            ("frames", run.frames),
            ("classified", run.classified),
            ("frames_dropped", run.frames_dropped),
            ("classifier_errors", run.classifier_errors),
            ("defective_frames", run.defective_frames),
            ("rejected_classifications", rejected),
            ("fallback_steps", score.fallback_steps.iter().sum::<u64>()),
        ]),
        safety_events,
        injected_faults,
        device_failures: run
            .failures
            .iter()
            .map(|(t_ns, device, message)| DeviceFailureSummary {
                t_s: *t_ns as f64 * 1e-9,
                device: device.to_string(),
                error: message.clone(),
            })
            .collect(),
        recording: recording.and_then(|(path, stats)| {
            stats.as_ref().ok().map(|stats| RecordingSummary {
                path: path.clone(),
                messages: stats.messages,
                frames: stats.frames,
                dropped: stats.dropped,
                bytes: stats.bytes,
            })
        }),
        recording_error: recording.and_then(|(_, stats)| stats.as_ref().err().cloned()),
        stop_errors: realtime.map(|r| r.stop_errors.clone()).unwrap_or_default(),
        replay_stopped: None,
        classifier_engine: None,
        wall: Wall {
            started_at_unix_s: started
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            wall_time_s,
            cpu_time_s,
            speed_vs_real_time: if wall_time_s > 0.0 {
                duration_s / wall_time_s
            } else {
                f64::INFINITY
            },
            jitter_p50_us: realtime.map(|r| r.jitter_p50_us),
            jitter_p99_us: realtime.map(|r| r.jitter_p99_us),
            jitter_max_us: realtime.map(|r| r.jitter_max_us),
            deadline_misses: realtime.map(|r| r.deadline_misses),
            privileges: realtime.map(|r| r.privileges.clone()).unwrap_or_default(),
            recorder_jpeg_s: recording.and_then(|(_, s)| s.as_ref().ok().map(|s| s.jpeg_encode_s)),
            recorder_write_s: recording.and_then(|(_, s)| s.as_ref().ok().map(|s| s.write_s)),
        },
    }
}

impl Summary {
    /// The human-readable summary.
    pub fn render(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "exohal run: {} ({}), seed {}, {:.1} s of walking",
            self.profile, self.mode, self.seed, self.duration_s
        );
        let _ = writeln!(
            s,
            "steps: left {}, right {} ({} from the maximum-extension fallback)",
            self.decisions.steps["left"],
            self.decisions.steps["right"],
            self.counts["fallback_steps"]
        );
        self.decisions.render_into(&mut s);
        let _ = writeln!(s, "time in each gain (s):");
        for (leg, g) in &self.time_in_gain_s {
            let _ = writeln!(
                s,
                "  {leg:<5} IS {:>6.1}  LG {:>6.1}  DS {:>6.1}  released {:>6.1}",
                g.incline_stairs, g.level_ground, g.decline_stairs, g.released
            );
        }
        let _ = writeln!(
            s,
            "motor tracking (RMS of theta_ref - position while assisted): left {:.3} rad, right {:.3} rad",
            self.tracking_rms_rad["left"], self.tracking_rms_rad["right"]
        );
        let c = &self.counts;
        if let Some(engine) = &self.classifier_engine {
            let _ = writeln!(
                s,
                "classifier engine: {}{}",
                engine.name,
                engine
                    .isa
                    .as_ref()
                    .map_or(String::new(), |isa| format!(" ({isa})"))
            );
        }
        let _ = writeln!(
            s,
            "frames {} (classified {}, dropped {}), rejected classifications {}, ticks {}",
            c["frames"],
            c["classified"],
            c["frames_dropped"],
            c["rejected_classifications"],
            c["ticks"]
        );
        let _ = writeln!(s, "safety events: {}", self.safety_events.len());
        for e in &self.safety_events {
            let zero = e
                .time_to_zero_s
                .map(|z| format!(" (zero assistance after {:.0} ms)", z * 1e3))
                .unwrap_or_default();
            let _ = writeln!(
                s,
                "  {:>8.2} s  {:<12} {}  -> {}: {}{zero}",
                e.t_s, e.device, e.faults, e.state, e.action
            );
        }
        for f in &self.injected_faults {
            let outcome = match (f.time_to_zero_s, f.assistance_continued) {
                (_, true) => "assistance went on".to_string(),
                (Some(z), false) => format!("zero assistance {:.0} ms after its onset", z * 1e3),
                (None, false) => "assistance NEVER reached zero".to_string(),
            };
            let _ = writeln!(s, "injected {}: {outcome}", f.fault);
        }
        for f in &self.device_failures {
            let _ = writeln!(s, "  {:>8.2} s  {} FAILED: {}", f.t_s, f.device, f.error);
        }
        if let Some(e) = &self.recording_error {
            let _ = writeln!(s, "recording FAILED: {e}");
        }
        for e in &self.stop_errors {
            let _ = writeln!(s, "at stop, FAILED: {e}");
        }
        if let Some(why) = &self.replay_stopped {
            let _ = writeln!(s, "note: the recording played back ends early ({why})");
        }
        if let Some(r) = &self.recording {
            let _ = writeln!(
                s,
                "recorded to {}: {} messages, {} frames, {} dropped, {:.1} MB",
                r.path,
                r.messages,
                r.frames,
                r.dropped,
                r.bytes as f64 / 1e6
            );
        }
        match (
            self.wall.jitter_p50_us,
            self.wall.jitter_p99_us,
            self.wall.jitter_max_us,
        ) {
            (Some(p50), Some(p99), Some(max)) => {
                let _ = writeln!(
                    s,
                    "real time: {:.1} s; tick jitter p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us; deadline misses {}; CPU {:.2} s",
                    self.duration_s,
                    self.wall.deadline_misses.unwrap_or(0),
                    self.wall.cpu_time_s
                );
                for p in &self.wall.privileges {
                    let _ = writeln!(s, "  {p}");
                }
            }
            _ => {
                let _ = writeln!(
                    s,
                    "virtual time: {:.1} s of run in {:.2} s of wall time ({:.0}x real time), CPU {:.2} s",
                    self.duration_s,
                    self.wall.wall_time_s,
                    self.wall.speed_vs_real_time,
                    self.wall.cpu_time_s
                );
            }
        }
        s
    }
}
