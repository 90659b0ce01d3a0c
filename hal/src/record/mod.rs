//! The run recorder (docs/design.md §5): one MCAP file per run, written by its own
//! thread from a bounded queue, in zstd-compressed chunks.
//!
//! # Channels
//!
//! Every message is JSON (`message_encoding = "json"`) under a JSON Schema
//! (`jsonschema`): Foxglove opens them all, Python's `mcap` reads them with
//! the standard library's `json`, and the floats survive bit for bit (the
//! shortest representation that parses back to the same `f64`), which the
//! deterministic re-run (`exohal replay --check`) relies on.
//!
//! | topic | schema | one message per |
//! |---|---|---|
//! | `/camera` | `foxglove.CompressedImage` (JPEG) | camera frame |
//! | `/camera/truth` | `exohal.FrameTruth` | camera frame, when the source knows the terrain ahead |
//! | `/classification` | `exohal.Classification` | classification delivered to the controller |
//! | `/imu/left`, `/imu/right` | `exohal.ImuSample` | IMU sample fed to the controller |
//! | `/motor/left/state`, `/motor/right/state` | `exohal.MotorState` | motor feedback fed to the controller |
//! | `/tick` | `exohal.Tick` | control tick: safety decision, operator events, truth under each leg |
//! | `/controller/left`, `/controller/right` | `exohal.LegTelemetry` | control tick: every stage of that leg |
//! | `/motor/left/command`, `/motor/right/command` | `exohal.MotorCommand` | control tick |
//! | `/log` | `foxglove.Log` | log line (run start and end, every warning) |
//! | `/safety` | `exohal.SafetyEvent` | safety event: a fault (one per fault), vision lost or restored, a re-arm, an operator's change or call (with its client) |
//!
//! Log time is the control tick at which a message entered or left the
//! controller (for a frame, its acquisition time); publish time is when the
//! data was acquired. Within one tick the inputs come first, then `/tick`,
//! then the outputs. The resolved profile is the metadata record
//! `exohal.profile` (`toml`, `origin`, `exohal_version`).
//!
//! [`Channel`] is the one table of these channels and [`Encoder`] the one
//! encoding of what a run queues: the live server (`exohal-live`) serves
//! the same channels from a second queue ([`message_queue`]) that the
//! operator's taps feed ([`Sinks`]).
//!
//! # Losing nothing, and saying so
//!
//! The queue is bounded. In virtual time the sender blocks when it is full
//! ([`RecordMode::BackPressure`]): the run slows down to the recorder and
//! nothing is dropped. In real time the control loop never waits
//! ([`RecordMode::DropWhenFull`]): a message that does not fit is dropped and
//! counted ([`RecordStats::dropped`]), and the summary reports the count.
//!
//! # Surviving a kill
//!
//! Chunks are built in memory and written whole (the writer does not seek
//! back into a chunk it is streaming), straight to the file with no user-space
//! buffer in between, and a chunk is closed at least every
//! [`FLUSH_INTERVAL_NS`] of log time. A run killed with SIGKILL leaves a file
//! whose complete chunks a streaming reader reads; it loses at most the last
//! second. An existing file is never overwritten: [`Recorder::create`] fails
//! and names it.

pub mod reader;
mod safety_event;

pub use safety_event::{OperatorNote, SafetyEvent, SafetyEventLine};

use base64::Engine;
use exohal_core::control::SafetyTelemetry;
use exohal_core::{
    Classification, Frame, ImuSample, LegTelemetry, MotorCommand, MotorState, PixelFormat,
    SentCommand, Terrain, TickInput, TickOutput,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Instant;

/// Topic names, see the module doc.
pub mod topic {
    /// Camera frames, `foxglove.CompressedImage`.
    pub const CAMERA: &str = "/camera";
    /// The true terrain ahead of each frame.
    pub const CAMERA_TRUTH: &str = "/camera/truth";
    /// Classifications delivered to the controller.
    pub const CLASSIFICATION: &str = "/classification";
    /// IMU samples fed to the controller, per leg.
    pub const IMU: [&str; 2] = ["/imu/left", "/imu/right"];
    /// Motor feedback fed to the controller, per leg.
    pub const MOTOR_STATE: [&str; 2] = ["/motor/left/state", "/motor/right/state"];
    /// The per-tick backbone.
    pub const TICK: &str = "/tick";
    /// Controller telemetry, per leg.
    pub const CONTROLLER: [&str; 2] = ["/controller/left", "/controller/right"];
    /// Motor commands, per leg.
    pub const MOTOR_COMMAND: [&str; 2] = ["/motor/left/command", "/motor/right/command"];
    /// Log lines, `foxglove.Log`.
    pub const LOG: &str = "/log";
    /// Safety events, `exohal.SafetyEvent`.
    pub const SAFETY: &str = "/safety";
}

/// One channel of the recording (and of the live server, which advertises
/// the same): its topic, its schema's name and its JSON Schema.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// `/camera`.
    Camera,
    /// `/camera/truth`.
    CameraTruth,
    /// `/classification`.
    Classification,
    /// `/imu/left`, `/imu/right` (0, 1).
    Imu(usize),
    /// `/motor/left/state`, `/motor/right/state`.
    MotorState(usize),
    /// `/tick`.
    Tick,
    /// `/controller/left`, `/controller/right`.
    Controller(usize),
    /// `/motor/left/command`, `/motor/right/command`.
    MotorCommand(usize),
    /// `/log`.
    Log,
    /// `/safety`.
    Safety,
}

impl Channel {
    /// Every channel, in the order the recording declares them.
    pub const ALL: [Channel; 14] = [
        Channel::Camera,
        Channel::CameraTruth,
        Channel::Classification,
        Channel::Imu(0),
        Channel::Imu(1),
        Channel::MotorState(0),
        Channel::MotorState(1),
        Channel::Tick,
        Channel::Controller(0),
        Channel::Controller(1),
        Channel::MotorCommand(0),
        Channel::MotorCommand(1),
        Channel::Log,
        Channel::Safety,
    ];

    /// Its place in [`Channel::ALL`].
    pub fn index(self) -> usize {
        let leg = |i: usize| i.min(1);
        match self {
            Channel::Camera => 0,
            Channel::CameraTruth => 1,
            Channel::Classification => 2,
            Channel::Imu(i) => 3 + leg(i),
            Channel::MotorState(i) => 5 + leg(i),
            Channel::Tick => 7,
            Channel::Controller(i) => 8 + leg(i),
            Channel::MotorCommand(i) => 10 + leg(i),
            Channel::Log => 12,
            Channel::Safety => 13,
        }
    }

    /// Its topic.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::Camera => topic::CAMERA,
            Channel::CameraTruth => topic::CAMERA_TRUTH,
            Channel::Classification => topic::CLASSIFICATION,
            Channel::Imu(i) => topic::IMU[i.min(1)],
            Channel::MotorState(i) => topic::MOTOR_STATE[i.min(1)],
            Channel::Tick => topic::TICK,
            Channel::Controller(i) => topic::CONTROLLER[i.min(1)],
            Channel::MotorCommand(i) => topic::MOTOR_COMMAND[i.min(1)],
            Channel::Log => topic::LOG,
            Channel::Safety => topic::SAFETY,
        }
    }

    /// Its schema's name.
    pub fn schema_name(self) -> &'static str {
        match self {
            Channel::Camera => "foxglove.CompressedImage",
            Channel::CameraTruth => "exohal.FrameTruth",
            Channel::Classification => "exohal.Classification",
            Channel::Imu(_) => "exohal.ImuSample",
            Channel::MotorState(_) => "exohal.MotorState",
            Channel::Tick => "exohal.Tick",
            Channel::Controller(_) => "exohal.LegTelemetry",
            Channel::MotorCommand(_) => "exohal.MotorCommand",
            Channel::Log => "foxglove.Log",
            Channel::Safety => "exohal.SafetyEvent",
        }
    }

    /// Its JSON Schema.
    pub fn schema(self) -> Vec<u8> {
        match self {
            Channel::Camera => COMPRESSED_IMAGE_SCHEMA.as_bytes().to_vec(),
            Channel::CameraTruth => schema_json::<FrameTruth>(),
            Channel::Classification => schema_json::<Classification>(),
            Channel::Imu(_) => schema_json::<ImuSample>(),
            Channel::MotorState(_) => schema_json::<MotorState>(),
            Channel::Tick => schema_json::<TickMessage>(),
            Channel::Controller(_) => schema_json::<LegMessage>(),
            Channel::MotorCommand(_) => schema_json::<CommandMessage>(),
            Channel::Log => LOG_SCHEMA.as_bytes().to_vec(),
            Channel::Safety => schema_json::<SafetyEventMessage>(),
        }
    }
}

/// Name of the metadata record that holds the resolved profile.
pub const PROFILE_METADATA: &str = "exohal.profile";

/// A chunk is closed at least this often (log time), so that a killed run
/// loses at most this much.
pub const FLUSH_INTERVAL_NS: u64 = 1_000_000_000;

/// Most classifications one tick carries into the recording; more are
/// counted as dropped (the vote accepts far fewer per tick in practice).
pub const MAX_CLASSIFICATIONS_PER_TICK: usize = 8;

/// JPEG quality of frames the recorder encodes itself (raw RGB sources).
pub const JPEG_QUALITY: u8 = 85;

/// What the runner told the controller around one tick, so that a re-run
/// can tell it the same.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TickEvents {
    /// An external fault (Ctrl-C, SIGTERM) was reported before the tick.
    pub external_fault: bool,
    /// `Controller::arm` was called after the tick (until the first arming
    /// succeeds, and at each operator re-arm).
    pub arm: bool,
    /// Drivers that failed before the tick and were reported to the
    /// controller (`Controller::report_device_error`), as
    /// [`crate::run::devices::device_error_bit`]s.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub device_errors: u8,
    /// A change of mode and gains the operator made, handed to the
    /// controller before the tick (`Controller::set_assist`; each leg takes
    /// it at its next step start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub assist: Option<exohal_core::AssistSettings>,
}

fn is_zero(bits: &u8) -> bool {
    *bits == 0
}

/// One control tick as a runner sees it.
#[derive(Clone, Copy, Debug)]
pub struct TickView<'a> {
    /// What the controller was given.
    pub input: &'a TickInput<'a>,
    /// What it answered.
    pub output: &'a TickOutput,
    /// The true terrain under each leg, when the world knows it.
    pub truth: [Option<Terrain>; 2],
    /// Distance walked along the path, m, when the world knows it.
    pub distance_m: Option<f64>,
    /// What the runner told the controller besides the input.
    pub events: TickEvents,
    /// What each motor's driver put on the wire this tick (`None`: nothing
    /// was sent).
    pub sent: [Option<SentCommand>; 2],
}

/// `/tick`: the per-tick backbone.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TickMessage {
    /// Tick time, ns.
    pub t_ns: u64,
    /// What the runner told the controller besides the input.
    pub events: TickEvents,
    /// The true terrain under the left and the right leg, when known.
    pub truth: [Option<Terrain>; 2],
    /// Distance walked along the path, m, when known.
    pub distance_m: Option<f64>,
    /// The safety supervisor's decision.
    pub safety: SafetyTelemetry,
    /// Classifications the vote rejected this tick.
    pub rejected_classifications: u32,
}

/// `/controller/left|right`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct LegMessage {
    /// Tick time, ns.
    pub t_ns: u64,
    /// Every stage of the leg's controller.
    pub telemetry: LegTelemetry,
}

/// `/motor/left|right/command`: one message per command sent to the
/// motor, none for a tick that sent nothing (a failed or bus-off motor).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CommandMessage {
    /// Tick time, ns.
    pub t_ns: u64,
    /// What the controller asked for.
    pub command: MotorCommand,
    /// What the driver put on the wire, in SI units named in each field
    /// (`mode` says which: `current` with `current_a`, `velocity` with
    /// `velocity_rad_s`, or `impedance` with `position_rad`,
    /// `velocity_rad_s`, `kp`, `kd`, `torque_nm`; recordings made before
    /// these names say `servo-current`, `servo-velocity` and `mit`).
    #[serde(flatten, default, skip_serializing_if = "Option::is_none")]
    pub sent: Option<SentCommand>,
}

/// `/safety`: one safety event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SafetyEventMessage {
    /// Tick time, ns.
    pub t_ns: u64,
    /// The device concerned (`imu.left`, `motor.right`, `vision`,
    /// `process`, `operator`).
    pub device: String,
    /// A fault's name (`imu-timeout`), `vision-lost`, `vision-restored` or
    /// `re-armed`.
    pub kind: String,
    /// What the controller did (for an operator's event, what was asked
    /// and what came of it).
    pub action: String,
    /// The supervisor's state after it.
    pub state: String,
    /// The live client that asked, for an operator's event (`client 3 from 127.0.0.1:51234`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client: Option<String>,
}

/// `/camera/truth`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FrameTruth {
    /// Acquisition time of the frame, ns.
    pub t_ns: u64,
    /// The true terrain ahead.
    pub terrain: Terrain,
}

/// Severity of a log line, as `foxglove.Log` numbers it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    /// 1.
    Debug = 1,
    /// 2.
    Info = 2,
    /// 3.
    Warning = 3,
    /// 4.
    Error = 4,
}

/// How the queue behaves when it is full.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordMode {
    /// The sender waits (virtual time: nothing is ever dropped).
    BackPressure,
    /// The message is dropped and counted (real time: the loop never waits).
    DropWhenFull,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file exists; recordings are never overwritten.
    #[error("{0}: the file exists; a recording is never overwritten, choose another path")]
    Exists(PathBuf),
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The recording.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: writing MCAP: {message}")]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// What the writer said.
        message: String,
    },
    /// The file was removed (or its folder) while the run wrote it: what
    /// was written is gone.
    #[error(
        "{0}: removed during the run (the file or its folder is gone): nothing of the recording is left"
    )]
    Removed(PathBuf),
}

/// What a finished recording holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordStats {
    /// Messages written, all channels.
    pub messages: u64,
    /// Camera frames written.
    pub frames: u64,
    /// Messages dropped because the queue was full (real time only).
    pub dropped: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// Time the recorder thread spent JPEG-encoding raw frames, s.
    pub jpeg_encode_s: f64,
    /// Time the recorder thread spent serialising and writing, s (JPEG
    /// encoding excluded).
    pub write_s: f64,
    /// Camera frames not recorded because their buffer was not what their
    /// header said (each is a warning in `/log`).
    pub defective_frames: u64,
}

/// One tick's worth of messages, fixed size so that queueing it never
/// allocates.
#[derive(Clone, Copy, Debug)]
struct TickEntry {
    imu: [Option<ImuSample>; 2],
    motor: [Option<MotorState>; 2],
    classifications: [Option<Classification>; MAX_CLASSIFICATIONS_PER_TICK],
    message: TickMessage,
    legs: [LegTelemetry; 2],
    commands: [MotorCommand; 2],
    sent: [Option<SentCommand>; 2],
}

impl Entry {
    fn log_time(&self) -> u64 {
        match self {
            Entry::Frame(frame) => frame.t_ns,
            Entry::Tick(tick) => tick.message.t_ns,
            Entry::Log { t_ns, .. } => *t_ns,
            Entry::Safety(event) => event.t_ns(),
        }
    }
}

// A tick is queued by value: boxing it would allocate in the control loop.
#[allow(clippy::large_enum_variant)]
enum Entry {
    Frame(Frame),
    Tick(TickEntry),
    Log {
        t_ns: u64,
        level: LogLevel,
        message: String,
    },
    Safety(SafetyEvent),
}

/// The sending side of a recording: cheap to clone, one per thread that
/// records (the control loop, the vision thread).
#[derive(Clone, Debug)]
pub struct RecordSink {
    sender: SyncSender<Entry>,
    mode: RecordMode,
    dropped: Arc<AtomicU64>,
    failed: Arc<AtomicBool>,
    /// Frames closer than this to the last one queued are not queued (a
    /// live view's camera rate); 0 queues every frame.
    frame_interval_ns: u64,
    last_frame_ns: Arc<AtomicU64>,
}

/// Every queue a run feeds: the recorder's, when it records, and the
/// operator's taps (a live server). Each method hands the message to each;
/// none allocates but [`Sinks::log`] (the run's first and last lines).
#[derive(Clone, Debug, Default)]
pub struct Sinks {
    recorder: Option<RecordSink>,
    taps: Vec<RecordSink>,
}

impl Sinks {
    /// The recorder's sink (if any) and the taps.
    pub fn new(recorder: Option<RecordSink>, taps: Vec<RecordSink>) -> Self {
        Self { recorder, taps }
    }

    fn each(&self) -> impl Iterator<Item = &RecordSink> {
        self.recorder.iter().chain(&self.taps)
    }

    /// Whether any queue is fed (whether frames must be kept at all).
    pub fn any(&self) -> bool {
        self.recorder.is_some() || !self.taps.is_empty()
    }

    /// [`RecordSink::frame`] to each.
    pub fn frame(&self, frame: &Frame) {
        self.each().for_each(|s| s.frame(frame));
    }

    /// [`RecordSink::tick`] to each.
    pub fn tick(&self, view: &TickView<'_>) {
        self.each().for_each(|s| s.tick(view));
    }

    /// [`RecordSink::safety_event`] to each.
    pub fn safety_event(&self, event: &SafetyEvent) {
        self.each().for_each(|s| s.safety_event(event.clone()));
    }

    /// [`RecordSink::log`] to each (a copy of the line for each).
    pub fn log(&self, t_ns: u64, level: LogLevel, message: impl Into<String>) {
        let message = message.into();
        self.each()
            .for_each(|s| s.log(t_ns, level, message.clone()));
    }

    /// Whether the recording has failed ([`RecordSink::failed`]).
    pub fn recording_failed(&self) -> bool {
        self.recorder.as_ref().is_some_and(RecordSink::failed)
    }
}

/// A message queued by a [`RecordSink`], for an [`Encoder`].
pub struct Message(Entry);

impl Message {
    /// Its log time, ns.
    pub fn log_time(&self) -> u64 {
        self.0.log_time()
    }
}

/// The receiving side of a [`message_queue`].
pub struct MessageReceiver(Receiver<Entry>);

impl MessageReceiver {
    /// The next message, waiting at most `timeout`; why none came
    /// otherwise (nothing in time, or every sink gone).
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Result<Message, QueueClosed> {
        match self.0.recv_timeout(timeout) {
            Ok(entry) => Ok(Message(entry)),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Err(QueueClosed::Empty),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => Err(QueueClosed::Closed),
        }
    }
}

/// Why [`MessageReceiver::recv_timeout`] returned no message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QueueClosed {
    /// Nothing arrived in time.
    Empty,
    /// Every sink was dropped: nothing more will come.
    Closed,
}

/// A bounded queue of `queue_len` messages that drops what does not fit
/// (counted by the sink): a second consumer of everything the recorder
/// records, such as a live server. Camera frames closer than
/// `frame_interval_ns` to the last one queued are left out.
pub fn message_queue(queue_len: usize, frame_interval_ns: u64) -> (RecordSink, MessageReceiver) {
    let (sender, receiver) = sync_channel(queue_len.max(1));
    (
        RecordSink::new(sender, RecordMode::DropWhenFull, frame_interval_ns),
        MessageReceiver(receiver),
    )
}

impl RecordSink {
    /// A sink into `sender`, counting from nothing.
    fn new(sender: SyncSender<Entry>, mode: RecordMode, frame_interval_ns: u64) -> Self {
        Self {
            sender,
            mode,
            dropped: Arc::new(AtomicU64::new(0)),
            failed: Arc::new(AtomicBool::new(false)),
            frame_interval_ns,
            last_frame_ns: Arc::new(AtomicU64::new(u64::MAX)),
        }
    }

    fn send(&self, entry: Entry) {
        let sent = match self.mode {
            RecordMode::BackPressure => self.sender.send(entry).is_ok(),
            RecordMode::DropWhenFull => match self.sender.try_send(entry) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            },
        };
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records a camera frame (its pixels are copied; the recorder thread
    /// JPEG-encodes raw ones).
    pub fn frame(&self, frame: &Frame) {
        if self.frame_interval_ns > 0 {
            let last = self.last_frame_ns.load(Ordering::Relaxed);
            if last != u64::MAX && frame.t_ns < last.saturating_add(self.frame_interval_ns) {
                return;
            }
            self.last_frame_ns.store(frame.t_ns, Ordering::Relaxed);
        }
        self.send(Entry::Frame(frame.clone()));
    }

    /// Records one control tick: inputs, events, outputs. Never allocates
    /// (in back-pressure mode a full queue blocks, which only virtual time
    /// uses).
    pub fn tick(&self, view: &TickView<'_>) {
        let mut classifications = [None; MAX_CLASSIFICATIONS_PER_TICK];
        for (slot, c) in classifications
            .iter_mut()
            .zip(view.input.classifications.iter())
        {
            *slot = Some(*c);
        }
        let overflow = view
            .input
            .classifications
            .len()
            .saturating_sub(MAX_CLASSIFICATIONS_PER_TICK);
        if overflow > 0 {
            self.dropped.fetch_add(overflow as u64, Ordering::Relaxed);
        }
        let out = view.output;
        self.send(Entry::Tick(TickEntry {
            imu: view.input.imu,
            motor: view.input.motor,
            classifications,
            message: TickMessage {
                t_ns: out.t_ns,
                events: view.events,
                truth: view.truth,
                distance_m: view.distance_m,
                safety: out.safety,
                rejected_classifications: out.rejected_classifications,
            },
            legs: out.legs,
            commands: out.commands,
            sent: view.sent,
        }));
    }

    /// Records a safety event: its `/log` line and a `/safety` message per
    /// line of its description ([`SafetyEvent::describe`]). The text is
    /// made by the recorder thread, so this never allocates (an operator's
    /// note is shared).
    pub fn safety_event(&self, event: SafetyEvent) {
        self.send(Entry::Safety(event));
    }

    /// Records a log line.
    pub fn log(&self, t_ns: u64, level: LogLevel, message: impl Into<String>) {
        self.send(Entry::Log {
            t_ns,
            level,
            message: message.into(),
        });
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Whether writing has failed (a full disk, an I/O error): the file holds
    /// what was written before, and nothing more will be. One atomic load.
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }
}

/// The recording's file: writes go straight to it, and fail with ENOSPC
/// once an injected disk-full fault is due.
struct RecordFile {
    file: File,
    full: Arc<AtomicBool>,
}

impl std::io::Write for RecordFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.full.load(Ordering::Relaxed) {
            return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
        }
        self.file.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl std::io::Seek for RecordFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

/// A recording in progress: the writer thread and the first sink.
pub struct Recorder {
    sink: RecordSink,
    thread: JoinHandle<Result<RecordStats, RecordError>>,
    path: PathBuf,
    disk_full_at_ns: Arc<AtomicU64>,
    /// The created file's device and inode.
    identity: Option<(u64, u64)>,
}

impl Recorder {
    /// Creates `path` (never overwriting it), writes the header, the
    /// channels and the metadata `profile` (name, then key-value pairs), and
    /// starts the writer thread with a queue of `queue_len` entries.
    pub fn create(
        path: &Path,
        mode: RecordMode,
        queue_len: usize,
        metadata: &[(&str, BTreeMap<String, String>)],
    ) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::AlreadyExists => RecordError::Exists(path.to_path_buf()),
                _ => io(e),
            })?;
        let full = Arc::new(AtomicBool::new(false));
        let file = RecordFile {
            file,
            full: full.clone(),
        };
        let identity = file_identity(path);
        // A recording whose header cannot be written leaves no empty file
        // behind to block the retry.
        let opened = ChannelWriter::new(file, path).and_then(|mut writer| {
            for (name, entries) in metadata {
                writer.metadata(name, entries)?;
            }
            Ok(writer)
        });
        let writer = match opened {
            Ok(writer) => writer,
            Err(e) => {
                let _ = std::fs::remove_file(path);
                return Err(e);
            }
        };
        let (sender, receiver) = sync_channel(queue_len.max(1));
        let sink = RecordSink::new(sender, mode, 0);
        let disk_full_at_ns = Arc::new(AtomicU64::new(u64::MAX));
        let thread = {
            let (failed, disk_full_at_ns) = (sink.failed.clone(), disk_full_at_ns.clone());
            std::thread::Builder::new()
                .name("exohal-recorder".into())
                .spawn(move || writer.run(receiver, &failed, &full, &disk_full_at_ns))
                .map_err(io)?
        };
        Ok(Self {
            sink,
            thread,
            path: path.to_path_buf(),
            disk_full_at_ns,
            identity,
        })
    }

    /// Injects a full disk (`recorder:disk-full`): from the first entry
    /// whose log time is `at_ns` or later, every write fails with ENOSPC.
    /// The file keeps the chunks written before.
    pub fn inject_disk_full(&self, at_ns: u64) {
        self.disk_full_at_ns.store(at_ns, Ordering::Relaxed);
    }

    /// A sink that feeds this recording.
    pub fn sink(&self) -> RecordSink {
        self.sink.clone()
    }

    /// The recording's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Closes the queue (every other sink must have been dropped, or the
    /// thread waits for them), writes what is left and the summary section.
    pub fn finish(self) -> Result<RecordStats, RecordError> {
        let dropped = self.sink.dropped.clone();
        drop(self.sink);
        let mut stats = match self.thread.join() {
            Ok(result) => result?,
            Err(_) => {
                return Err(RecordError::Mcap {
                    path: self.path,
                    message: "the recorder thread panicked".into(),
                });
            }
        };
        stats.dropped = dropped.load(Ordering::Relaxed);
        // The file written is still the file at the path: else it (or its
        // folder) was removed while the run went on.
        if self.identity.is_some() && file_identity(&self.path) != self.identity {
            return Err(RecordError::Removed(self.path));
        }
        Ok(stats)
    }
}

/// A file's device and inode, if it exists.
fn file_identity(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// The writer thread's state.
struct ChannelWriter {
    mcap: mcap::Writer<RecordFile>,
    path: PathBuf,
    /// Channel ids, by [`Channel::index`].
    channels: [u16; Channel::ALL.len()],
    sequence: [u32; Channel::ALL.len()],
    last_flush_ns: u64,
    stats: RecordStats,
    encoder: Encoder,
}

fn schema_json<T: schemars::JsonSchema>() -> Vec<u8> {
    serde_json::to_vec(&schemars::schema_for!(T)).unwrap_or_default()
}

/// `foxglove.CompressedImage`, as Foxglove defines it.
const COMPRESSED_IMAGE_SCHEMA: &str = r#"{"title":"foxglove.CompressedImage","description":"A compressed image","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of image"},"frame_id":{"type":"string","description":"Frame of reference for the image. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image."},"data":{"type":"string","contentEncoding":"base64","description":"Compressed image data"},"format":{"type":"string","description":"Image format"}}}"#;

/// `foxglove.Log`, as Foxglove defines it.
const LOG_SCHEMA: &str = r#"{"title":"foxglove.Log","description":"A log message","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of log message"},"level":{"title":"foxglove.LogLevel","description":"Log level","oneOf":[{"title":"UNKNOWN","const":0},{"title":"DEBUG","const":1},{"title":"INFO","const":2},{"title":"WARNING","const":3},{"title":"ERROR","const":4},{"title":"FATAL","const":5}]},"message":{"type":"string","description":"Log message"},"name":{"type":"string","description":"Process or node name"},"file":{"type":"string","description":"Filename"},"line":{"type":"integer","minimum":0,"description":"Line number in the file"}}}"#;

/// An error and what caused it (the MCAP writer's I/O errors carry the OS's
/// reason, ENOSPC say, only as their source).
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut message = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        message.push_str(": ");
        message.push_str(&c.to_string());
        cause = c.source();
    }
    message
}

fn foxglove_time(t_ns: u64) -> serde_json::Value {
    serde_json::json!({ "sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000 })
}

impl ChannelWriter {
    fn new(file: RecordFile, path: &Path) -> Result<Self, RecordError> {
        let mcap_error = |e: mcap::McapError| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("exohal")
            .library(concat!("exohal ", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .create(file)
            .map_err(mcap_error)?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = [0u16; Channel::ALL.len()];
        let none = BTreeMap::new();
        for channel in Channel::ALL {
            let name = channel.schema_name();
            let schema = match schemas.get(name) {
                Some(id) => *id,
                None => {
                    let id = mcap
                        .add_schema(name, "jsonschema", &channel.schema())
                        .map_err(mcap_error)?;
                    schemas.insert(name, id);
                    id
                }
            };
            channels[channel.index()] = mcap
                .add_channel(schema, channel.topic(), "json", &none)
                .map_err(mcap_error)?;
        }
        Ok(Self {
            mcap,
            path: path.to_path_buf(),
            channels,
            sequence: [0; Channel::ALL.len()],
            last_flush_ns: 0,
            stats: RecordStats::default(),
            encoder: Encoder::default(),
        })
    }

    fn mcap_error(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    fn metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.mcap
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: entries.clone(),
            })
            .map_err(|e| self.mcap_error(e))
    }

    fn run(
        mut self,
        receiver: Receiver<Entry>,
        failed: &AtomicBool,
        full: &AtomicBool,
        disk_full_at_ns: &AtomicU64,
    ) -> Result<RecordStats, RecordError> {
        let mut result = Ok(());
        for entry in receiver.iter() {
            if result.is_err() {
                // Keep draining so that senders never block on a dead
                // recorder, without writing; report the failure at the end.
                continue;
            }
            if entry.log_time() >= disk_full_at_ns.load(Ordering::Relaxed) {
                full.store(true, Ordering::Relaxed);
            }
            if let Err(e) = self.entry(&Message(entry)) {
                failed.store(true, Ordering::Relaxed);
                result = Err(e);
            }
        }
        if let Err(e) = result {
            // Nothing more can be written: the file ends with its last
            // complete chunk, which a streaming reader reads (the writer's
            // drop tries to close it and fails quietly).
            return Err(e);
        }
        let finished = self
            .mcap
            .finish()
            .map_err(|e| self.mcap_error(with_causes(&e)));
        result?;
        finished?;
        self.stats.bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        Ok(self.stats)
    }

    fn entry(&mut self, message: &Message) -> Result<(), RecordError> {
        let started = Instant::now();
        let Self {
            mcap,
            path,
            channels,
            sequence,
            stats,
            encoder,
            ..
        } = self;
        let encoded = encoder
            .encode(message, &mut |m| {
                let i = m.channel.index();
                sequence[i] = sequence[i].wrapping_add(1);
                let header = mcap::records::MessageHeader {
                    channel_id: channels[i],
                    sequence: sequence[i],
                    log_time: m.log_ns,
                    publish_time: m.publish_ns,
                };
                mcap.write_to_known_channel(&header, m.data)
                    .map_err(|e| EncodeError::Sink(with_causes(&e)))?;
                stats.messages += 1;
                Ok(())
            })
            .map_err(|e| RecordError::Mcap {
                path: path.clone(),
                message: e.to_string(),
            })?;
        stats.frames += encoded.frames;
        stats.defective_frames += encoded.defective_frames;
        let log_time = message.log_time();
        if log_time >= self.last_flush_ns.saturating_add(FLUSH_INTERVAL_NS) {
            self.last_flush_ns = log_time;
            self.mcap
                .flush()
                .map_err(|e| self.mcap_error(with_causes(&e)))?;
        }
        self.stats.jpeg_encode_s += encoded.jpeg_encode_s;
        self.stats.write_s += started.elapsed().as_secs_f64() - encoded.jpeg_encode_s;
        Ok(())
    }
}

/// One message as it goes on a channel: JSON of the channel's schema.
#[derive(Clone, Copy, Debug)]
pub struct Encoded<'a> {
    /// The channel.
    pub channel: Channel,
    /// Log time, ns: the tick it entered or left the controller.
    pub log_ns: u64,
    /// Publish time, ns: when the data was acquired.
    pub publish_ns: u64,
    /// The JSON.
    pub data: &'a [u8],
}

/// Why a queued message could not be encoded, or what the receiver of its
/// encoded messages said.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// A channel's value did not serialize.
    #[error("{topic}: {source}")]
    Json {
        /// The channel's topic.
        topic: &'static str,
        /// What serde_json said.
        source: serde_json::Error,
    },
    /// A raw frame larger than JPEG's 65,535 pixels a side.
    #[error("frame at {t_ns} ns is {width}x{height}, too large for JPEG")]
    TooLargeForJpeg {
        /// The frame's time, ns.
        t_ns: u64,
        /// Its width, pixels.
        width: u32,
        /// Its height, pixels.
        height: u32,
    },
    /// The JPEG encoder refused a raw frame.
    #[error("JPEG-encoding the frame at {t_ns} ns: {source}")]
    Jpeg {
        /// The frame's time, ns.
        t_ns: u64,
        /// What the encoder said.
        source: jpeg_encoder::EncodingError,
    },
    /// The receiver of the encoded messages (the MCAP writer, a live
    /// server) failed, with the causes it gave.
    #[error("{0}")]
    Sink(String),
}

/// What encoding one queued message did besides its messages.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EncodeStats {
    /// Camera frames encoded.
    pub frames: u64,
    /// Camera frames left out because their buffer was not what their
    /// header said (each a warning on `/log`).
    pub defective_frames: u64,
    /// Time spent JPEG-encoding raw frames, s.
    pub jpeg_encode_s: f64,
}

/// Turns queued messages into the channels' JSON: the recorder writes what
/// it makes to the file, a live server sends the same to its clients. Its
/// buffers are reused from message to message.
#[derive(Default)]
pub struct Encoder {
    jpeg: Vec<u8>,
    json: Vec<u8>,
}

impl Encoder {
    /// Encodes `message` into its channels' messages (a tick makes up to
    /// 18, in the order of the module doc), each handed to `out`; stops at
    /// the first error `out` returns. Err names what could not be encoded
    /// or what `out` said.
    pub fn encode(
        &mut self,
        message: &Message,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<EncodeStats, EncodeError> {
        let mut stats = EncodeStats::default();
        match &message.0 {
            Entry::Frame(frame) => self.frame(frame, &mut stats, out)?,
            Entry::Tick(tick) => self.tick(tick, out)?,
            Entry::Safety(event) => {
                let t_ns = event.t_ns();
                let (level, line) = event.log_line();
                self.log_line(t_ns, level, &line, out)?;
                let mut written = Ok(());
                event.describe(&mut |_, line| {
                    if written.is_ok() {
                        let message = SafetyEventMessage {
                            t_ns,
                            device: line.device.into(),
                            kind: line.kind.into(),
                            action: line.action.into(),
                            state: line.state.into_owned(),
                            client: line.client.map(str::to_string),
                        };
                        written = self.value(Channel::Safety, t_ns, t_ns, &message, out);
                    }
                });
                written?;
            }
            Entry::Log {
                t_ns,
                level,
                message,
            } => self.log_line(*t_ns, *level, message, out)?,
        }
        Ok(stats)
    }

    fn value<T: Serialize>(
        &mut self,
        channel: Channel,
        log_ns: u64,
        publish_ns: u64,
        value: &T,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        self.json.clear();
        serde_json::to_writer(&mut self.json, value).map_err(|source| EncodeError::Json {
            topic: channel.topic(),
            source,
        })?;
        out(Encoded {
            channel,
            log_ns,
            publish_ns,
            data: &self.json,
        })
    }

    fn log_line(
        &mut self,
        t_ns: u64,
        level: LogLevel,
        message: &str,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        let value = serde_json::json!({
            "timestamp": foxglove_time(t_ns),
            "level": level as u8,
            "message": message,
            "name": "exohal",
            "file": "",
            "line": 0,
        });
        self.value(Channel::Log, t_ns, t_ns, &value, out)
    }

    /// One frame, JPEG-encoding raw pixels.
    fn frame(
        &mut self,
        frame: &Frame,
        stats: &mut EncodeStats,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        if let Err(defect) = frame.check() {
            // A broken frame is no reason to stop recording everything else:
            // it is noted where it would have been.
            stats.defective_frames += 1;
            let message = format!("camera frame at {} ns not recorded: {defect}", frame.t_ns);
            return self.log_line(frame.t_ns, LogLevel::Warning, &message, out);
        }
        let jpeg: &[u8] = match frame.format {
            PixelFormat::Jpeg => &frame.data,
            PixelFormat::Rgb8 => {
                let started = Instant::now();
                self.jpeg.clear();
                let (Ok(w), Ok(h)) = (u16::try_from(frame.width), u16::try_from(frame.height))
                else {
                    return Err(EncodeError::TooLargeForJpeg {
                        t_ns: frame.t_ns,
                        width: frame.width,
                        height: frame.height,
                    });
                };
                jpeg_encoder::Encoder::new(&mut self.jpeg, JPEG_QUALITY)
                    .encode(&frame.data, w, h, jpeg_encoder::ColorType::Rgb)
                    .map_err(|source| EncodeError::Jpeg {
                        t_ns: frame.t_ns,
                        source,
                    })?;
                stats.jpeg_encode_s += started.elapsed().as_secs_f64();
                &self.jpeg
            }
        };
        let value = serde_json::json!({
            "timestamp": foxglove_time(frame.t_ns),
            "frame_id": "camera",
            "data": base64::engine::general_purpose::STANDARD.encode(jpeg),
            "format": "jpeg",
        });
        self.value(Channel::Camera, frame.t_ns, frame.t_ns, &value, out)?;
        stats.frames += 1;
        if let Some(terrain) = frame.truth {
            let truth = FrameTruth {
                t_ns: frame.t_ns,
                terrain,
            };
            self.value(Channel::CameraTruth, frame.t_ns, frame.t_ns, &truth, out)?;
        }
        Ok(())
    }

    fn tick(
        &mut self,
        tick: &TickEntry,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        let t = tick.message.t_ns;
        for leg in 0..2 {
            if let Some(sample) = tick.imu[leg] {
                self.value(Channel::Imu(leg), t, sample.t_ns, &sample, out)?;
            }
            if let Some(state) = tick.motor[leg] {
                self.value(Channel::MotorState(leg), t, state.t_ns, &state, out)?;
            }
        }
        for c in tick.classifications.iter().flatten() {
            self.value(Channel::Classification, t, c.t_ns, c, out)?;
        }
        self.value(Channel::Tick, t, t, &tick.message, out)?;
        for leg in 0..2 {
            let telemetry = LegMessage {
                t_ns: t,
                telemetry: tick.legs[leg],
            };
            self.value(Channel::Controller(leg), t, t, &telemetry, out)?;
            if let Some(sent) = tick.sent[leg] {
                let command = CommandMessage {
                    t_ns: t,
                    command: tick.commands[leg],
                    sent: Some(sent),
                };
                self.value(Channel::MotorCommand(leg), t, t, &command, out)?;
            }
        }
        Ok(())
    }
}
