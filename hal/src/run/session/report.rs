//! The report of a run ([`RunReport`]) and the safety events as the
//! control loop notes them, without allocating, and as the report gives them.

use crate::profile::Profile;
use crate::record::{RecordError, RecordStats, SafetyEvent};
use crate::run::real_time::RealTimeRun;
use crate::run::report::StepReport;
use crate::run::score::RunScore;
use exohal_core::Leg;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::{SystemTime, UNIX_EPOCH};

/// What a live server did (`live` in `--json`), filled in by whoever served
/// the run (`exohal-live`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct LiveSummary {
    /// Where it listened (`ws://127.0.0.1:8765`).
    pub address: String,
    /// Clients that connected.
    pub clients: u64,
    /// Messages handed to the server for at least one subscribed client.
    pub messages: u64,
    /// Everything a client missed: `queue_dropped` and the messages each
    /// client lost in `behind`.
    pub dropped: u64,
    /// Messages the run queued for the server that did not fit its queue
    /// (`[live] queue_len`): no client had them.
    pub queue_dropped: u64,
    /// Each client that fell behind, by id: what it lost from its own
    /// outbox (`[live] client_backlog`), and whether it was disconnected
    /// for it.
    pub behind: Vec<ClientBehind>,
    /// Whether clients could set parameters and call services.
    pub control: bool,
    /// Connections refused before their handshake completed: an origin
    /// or host not allowed (`[live] allowed_origins`, `allowed_hosts`), or
    /// more than `[live] max_clients` open.
    pub refused: u64,
    /// The latest refusals (at most 8), each with the address it came from
    /// and why.
    pub refusals: Vec<String>,
    /// Refused parameter values neither answered one by one nor recorded
    /// as operator events: a client is told of, and records, at most 10 a
    /// second (a flood would fill `/safety`, and answering each would fill
    /// the client's queue and cut it off); the rest are said once a second.
    pub refusals_not_recorded: u64,
}

/// A live client that fell behind the run.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ClientBehind {
    /// Its id, as the operator's events name it (`client 3 from ...`).
    pub client: u32,
    /// Messages dropped from its outbox, never sent to it.
    pub dropped: u64,
    /// Whether it was disconnected because even its control messages
    /// (time, parameter updates, service answers) filled the backlog.
    pub disconnected: bool,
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
    /// The live client that asked, for an operator's event (`client 3 from 127.0.0.1:51234`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client: Option<String>,
}

/// A safety event as the run keeps it: the event, and for new faults that
/// tripped the supervisor, when assistance reached zero afterwards.
#[derive(Clone, Debug)]
pub(super) struct NotedEvent {
    pub(super) event: SafetyEvent,
    pub(super) zero_ns: Option<u64>,
}

/// Notes `event` if there is room left (the list's room is made before the
/// run: the control loop never allocates); returns where it went.
pub(super) fn note(events: &mut Vec<NotedEvent>, event: SafetyEvent) -> Option<usize> {
    (events.len() < events.capacity()).then(|| {
        events.push(NotedEvent {
            event,
            zero_ns: None,
        });
        events.len() - 1
    })
}

impl NotedEvent {
    /// The summary's lines of it: its description
    /// ([`SafetyEvent::describe`]), and for new faults the time to zero
    /// assistance, once per event, on its first fault.
    pub(super) fn summaries(&self, out: &mut Vec<SafetyEventSummary>) {
        use exohal_core::control::SafetyState;
        let t_ns = self.event.t_ns();
        let time_to_zero_s = match &self.event {
            SafetyEvent::Faults { before, .. } => match before {
                Some(SafetyState::Active) => {
                    self.zero_ns.map(|z| z.saturating_sub(t_ns) as f64 * 1e-9)
                }
                Some(SafetyState::Ramping) => None,
                _ => Some(0.0),
            },
            _ => None,
        };
        self.event.describe(&mut |i, line| {
            out.push(SafetyEventSummary {
                t_s: t_ns as f64 * 1e-9,
                device: line.device.into(),
                kind: line.kind.into(),
                faults: line.fault.into_owned(),
                action: line.action.into(),
                state: line.state.into_owned(),
                time_to_zero_s: time_to_zero_s.filter(|_| i == 0),
                client: line.client.map(str::to_string),
            })
        });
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

pub(super) fn cpu_time_s() -> f64 {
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

/// The report of a run: what `exohal run` prints and what its `--json`
/// writes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunReport {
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
    /// The rule each step's terrain was decided by (`assist.decision`).
    pub decision: &'static str,
    /// Steps, per-step precision, confusion, transition accuracy, of the
    /// rule in force.
    #[serde(flatten)]
    pub decisions: StepReport,
    /// The same figures for the paper's vote (Eq. 10) on the same frames
    /// and step starts, where another rule was in force.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper_vote: Option<StepReport>,
    /// Time spent under each gain, per leg.
    pub time_in_gain_s: BTreeMap<&'static str, GainTime>,
    /// RMS of θref − motor position while assisted, per leg, rad.
    pub tracking_rms_rad: BTreeMap<&'static str, f64>,
    /// Counts of the run.
    pub counts: BTreeMap<&'static str, u64>,
    /// Safety bounds the profile set looser than their defaults (key,
    /// default, value): said at startup and recorded.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub loosened_bounds: Vec<exohal_core::control::LoosenedBound>,
    /// What the camera could not make into a frame, each reason once (an
    /// image file that does not decode, named, and skipped).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub camera_errors: Vec<String>,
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
    /// The live view, when the run was served live (`exohal run --live`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveSummary>,
    /// Figures that depend on the wall clock (everything else is
    /// reproducible from the seed).
    pub wall: Wall,
}

/// The counts both runners report.
pub(super) struct RunCounts {
    pub(super) ticks: u64,
    pub(super) duration_ns: u64,
    pub(super) frames: u64,
    pub(super) classified: u64,
    pub(super) frames_dropped: u64,
    pub(super) classifier_errors: u64,
    pub(super) defective_frames: u64,
    pub(super) unreadable_frames: u64,
    pub(super) camera_errors: Vec<String>,
    pub(super) interrupted: bool,
    pub(super) failures: Vec<(u64, &'static str, String)>,
}

impl From<&crate::VirtualRun> for RunCounts {
    fn from(run: &crate::VirtualRun) -> Self {
        Self {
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
        }
    }
}

/// The real-time runner's counts: every frame it reports was classified
/// (the vision thread reads the newest), and what it drops are
/// classifications the control loop had not taken.
impl From<&crate::RealTimeRun> for RunCounts {
    fn from(run: &crate::RealTimeRun) -> Self {
        Self {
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
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn summarise(
    profile: &Profile,
    score: &RunScore,
    paper_score: Option<&RunScore>,
    run: &RunCounts,
    realtime: Option<&RealTimeRun>,
    rejected: u64,
    tracking_rms: [f64; 2],
    safety_events: Vec<SafetyEventSummary>,
    injected_faults: Vec<InjectedFaultSummary>,
    recording: Option<&(String, Result<RecordStats, RecordError>)>,
    started: SystemTime,
    wall_time_s: f64,
    cpu_time_s: f64,
) -> RunReport {
    let duration_s = run.duration_ns as f64 * 1e-9;
    RunReport {
        profile: profile.origin.clone(),
        mode: profile.run.mode.to_string(),
        seed: profile.run.seed,
        interrupted: run.interrupted,
        duration_s,
        loosened_bounds: profile.controller.safety.loosened(),
        camera_errors: run.camera_errors.clone(),
        decision: profile.controller.decision.name(),
        decisions: StepReport::from_score(score),
        paper_vote: paper_score.map(StepReport::from_score),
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
            ("unreadable_frames", run.unreadable_frames),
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
        recording_error: recording
            .and_then(|(_, stats)| stats.as_ref().err().map(|e| e.to_string())),
        stop_errors: realtime.map(|r| r.stop_errors.clone()).unwrap_or_default(),
        replay_stopped: None,
        classifier_engine: None,
        live: None,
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

/// `safety.imu_timeout_ms 10000 (default 50), ...`: the startup line, the
/// summary and the recording's metadata say it alike.
pub fn describe_loosened(bounds: &[exohal_core::control::LoosenedBound]) -> String {
    bounds
        .iter()
        .map(|b| format!("{} {} (default {})", b.key, b.value, b.default))
        .collect::<Vec<_>>()
        .join(", ")
}

impl RunReport {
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
        if !self.loosened_bounds.is_empty() {
            let _ = writeln!(
                s,
                "safety bounds loosened beyond their defaults: {}",
                describe_loosened(&self.loosened_bounds)
            );
        }
        self.decisions.render_into(&mut s);
        if let Some(paper) = &self.paper_vote {
            paper.render_as_peer(self.decision, &mut s);
        }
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
        for e in &self.camera_errors {
            let _ = writeln!(s, "camera: {e}");
        }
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
        if let Some(l) = &self.live {
            let _ = writeln!(
                s,
                "served live on {}: {} clients, {} messages, {} dropped{}",
                l.address,
                l.clients,
                l.messages,
                l.dropped,
                if l.control { "" } else { " (read-only)" }
            );
            if l.queue_dropped > 0 {
                let _ = writeln!(
                    s,
                    "  {} did not fit the server's queue ([live] queue_len)",
                    l.queue_dropped
                );
            }
            for b in &l.behind {
                let _ = writeln!(
                    s,
                    "  client {} fell behind: {} messages dropped from its outbox ([live] client_backlog){}",
                    b.client,
                    b.dropped,
                    if b.disconnected {
                        "; disconnected when its control messages filled it too"
                    } else {
                        ""
                    }
                );
            }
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
