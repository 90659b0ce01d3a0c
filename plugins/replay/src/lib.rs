//! # exohal-replay
//!
//! Devices that play a recording (`exohal run --record`) back: the camera's
//! frames (JPEG, with their recorded truth), each thigh IMU's samples, the
//! classifier's recorded answers and the motors' recorded feedback, each
//! delivered at the control tick it was recorded at. The recording is the
//! world: [`ReplayWorld`] moves through its ticks, knows the truth under
//! each leg and the distance walked, and is finished after its last tick.
//!
//! The replay is open loop: commands written to a replay motor are taken and
//! dropped, and the feedback is what the motor did during the recorded run.
//! So a re-run with other settings sees the recorded wearer and motors; what
//! changes is what the controller decides and commands, which is what a
//! counterfactual replay compares.
//!
//! The classifier answers a frame with the classification recorded for that
//! frame (same acquisition time); a frame the recorded run never classified
//! (the newest frame won while the classifier was busy) gets a retryable
//! error, as a real classifier that skipped it would.
//!
//! The recording is read forward as playback goes, a few seconds ahead of
//! it (the classifications delivered after their frames), so memory does not
//! grow with its length; a file cut off or damaged plays up to where it
//! stops, and [`ReplayWorld::read_error`] says why it stopped.

use exohal_core::{
    Camera, Classification, Classifier, DeviceError, ErrorKind, Frame, Imu, ImuSample, Leg, Motor,
    MotorCommand, MotorState, PixelFormat, Terrain,
};
use exohal_hal::record::reader::{Pixels, Recorded, RecordingReader};
use exohal_hal::{BuildContext, DeviceKind, Plugin, PluginInfo, WorldError};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::sync::{Arc, Mutex};

/// How far past the current tick the recording is read, ns: a frame's
/// recorded classification was delivered after it (by the classifier's
/// latency, under a second even for a slow one), and must be known when
/// the re-run's classifier is asked about the frame.
const LOOKAHEAD_NS: u64 = 3_000_000_000;

/// How long a frame's classification is kept after the frame, ns.
const CLASSIFICATION_KEPT_NS: u64 = 10_000_000_000;

/// One recorded tick's inputs and truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct TickData {
    t_ns: u64,
    imu: [Option<ImuSample>; 2],
    motor: [Option<MotorState>; 2],
    truth: [Option<Terrain>; 2],
    distance_m: Option<f64>,
}

/// The recording, read forward as playback goes, a few seconds ahead: its
/// memory does not grow with the recording's length.
struct Tape {
    reader: RecordingReader<std::io::BufReader<std::fs::File>>,
    origin: String,
    /// Ticks read and not yet reached, oldest first.
    ahead: VecDeque<TickData>,
    /// Inputs read since the last `/tick` (the recorder writes a tick's
    /// inputs, then its `/tick`).
    pending: TickData,
    /// Frames read and not yet delivered, oldest first.
    frames: VecDeque<Frame>,
    /// Truth of frames by acquisition time, until their frame is read.
    truth: BTreeMap<u64, Terrain>,
    /// Recorded classifications by frame time.
    classifications: BTreeMap<u64, Classification>,
    /// Time of the newest tick read, ns.
    read_to_ns: u64,
    /// The end of the file was reached.
    eof: bool,
    /// Why reading stopped early, if it did.
    error: Option<String>,
}

impl Tape {
    /// Reads until a tick more than [`LOOKAHEAD_NS`] after `t_ns` is
    /// queued, or the file ends.
    fn fill_to(&mut self, t_ns: u64) {
        while !self.eof && self.read_to_ns <= t_ns.saturating_add(LOOKAHEAD_NS) {
            let message = match self.reader.next_message() {
                Ok(Some(message)) => message,
                Ok(None) => {
                    self.eof = true;
                    break;
                }
                Err(e) => {
                    self.error = Some(e.to_string());
                    self.eof = true;
                    break;
                }
            };
            match message.recorded {
                Recorded::Imu(leg, s) => self.pending.imu[leg] = Some(s),
                Recorded::MotorState(leg, s) => self.pending.motor[leg] = Some(s),
                Recorded::Classification(c) => {
                    self.classifications.insert(c.t_ns, c);
                }
                Recorded::FrameTruth(f) => {
                    match self.frames.iter_mut().rev().find(|fr| fr.t_ns == f.t_ns) {
                        Some(frame) => frame.truth = Some(f.terrain),
                        None => {
                            self.truth.insert(f.t_ns, f.terrain);
                        }
                    }
                }
                Recorded::Frame { t_ns, jpeg } => self.frames.push_back(Frame {
                    t_ns,
                    width: 0,
                    height: 0,
                    format: PixelFormat::Jpeg,
                    data: jpeg,
                    truth: self.truth.remove(&t_ns),
                    truth_changes: None,
                }),
                Recorded::Tick(t) => {
                    self.pending.t_ns = t.t_ns;
                    self.pending.truth = t.truth;
                    self.pending.distance_m = t.distance_m;
                    self.ahead.push_back(std::mem::take(&mut self.pending));
                    self.read_to_ns = t.t_ns;
                }
                _ => {}
            }
        }
        if self.eof
            && let Some(why) = self.reader.truncated()
        {
            self.error.get_or_insert_with(|| why.to_string());
        }
    }
}

/// Where playback stands.
#[derive(Debug, Default)]
struct Cursor {
    now_ns: u64,
    /// The latest tick at or before `now_ns`, and how many ticks have been
    /// reached (which one it is).
    tick: Option<TickData>,
    reached: u64,
    /// The tick whose IMU sample / motor feedback each leg last delivered.
    imu_given: [Option<u64>; 2],
    motor_given: [Option<u64>; 2],
}

struct Playback {
    tape: Tape,
    cursor: Cursor,
}

/// The recording as the runner's world; its devices share it.
#[derive(Clone)]
pub struct ReplayWorld {
    state: Arc<Mutex<Playback>>,
    /// When the last tick is, ns, from the file's summary (None for a file
    /// without one: progress then goes by bytes read).
    last_tick_ns: Option<u64>,
}

/// The handle devices downcast from [`BuildContext::world`].
pub type ReplayHandle = ReplayWorld;

impl ReplayWorld {
    /// Opens the recording at `path`, reading it up to its first ticks.
    pub fn open(path: &Path) -> Result<Self, WorldError> {
        // A recording is a file. A FIFO would block the open until a writer
        // came, in a run whose signals only ask the runner to stop, and a
        // device would be read without end.
        if let Ok(meta) = std::fs::metadata(path)
            && !meta.is_file()
        {
            return Err(WorldError::NoRun {
                path: path.to_path_buf(),
                why: "not a regular file; a recording to play back is a file (exohal run --record)"
                    .into(),
            });
        }
        let reader = RecordingReader::open(path, Pixels::Decode)?;
        let mut tape = Tape {
            reader,
            origin: path.display().to_string(),
            ahead: VecDeque::new(),
            pending: TickData::default(),
            frames: VecDeque::new(),
            truth: BTreeMap::new(),
            classifications: BTreeMap::new(),
            read_to_ns: 0,
            eof: false,
            error: None,
        };
        tape.fill_to(0);
        if tape.ahead.is_empty() {
            return Err(WorldError::NoRun {
                path: path.to_path_buf(),
                why: tape
                    .error
                    .unwrap_or_else(|| "no /tick messages: not a recording of exohal run".into()),
            });
        }
        Ok(Self {
            state: Arc::new(Mutex::new(Playback {
                tape,
                cursor: Cursor::default(),
            })),
            last_tick_ns: exohal_hal::record::reader::summary_of(path).map(|s| s.end_ns),
        })
    }

    /// The resolved profile the recording was made with (TOML), if it says.
    pub fn profile_toml(&self) -> Option<String> {
        self.with(|p| p.tape.reader.profile_toml().map(str::to_string))
    }

    /// How far playback is through the recording, 0 to 1.
    pub fn progress(&self, t_ns: u64) -> f64 {
        match self.last_tick_ns {
            Some(last) if last > 0 => (t_ns as f64 / last as f64).min(1.0),
            _ => self.with(|p| p.tape.reader.progress()),
        }
    }

    /// Why the recording could not be read to its end, once playback has
    /// reached where it stopped (a damaged or cut-off file): what came
    /// before it played.
    pub fn read_error(&self) -> Option<String> {
        self.with(|p| {
            p.tape
                .error
                .as_ref()
                .map(|why| format!("{}: {why}", p.tape.origin))
        })
    }

    /// The handle plugins downcast from [`BuildContext::world`].
    pub fn handle(&self) -> Arc<dyn std::any::Any + Send + Sync> {
        Arc::new(self.clone())
    }

    fn with<T>(&self, f: impl FnOnce(&mut Playback) -> T) -> T {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut state)
    }

    fn current(&self) -> Option<TickData> {
        self.with(|p| p.cursor.tick)
    }
}

impl exohal_hal::World for ReplayWorld {
    fn advance_to(&mut self, t_ns: u64) {
        self.with(|p| {
            p.tape.fill_to(t_ns);
            p.cursor.now_ns = t_ns;
            while p.tape.ahead.front().is_some_and(|t| t.t_ns <= t_ns) {
                p.cursor.tick = p.tape.ahead.pop_front();
                p.cursor.reached += 1;
            }
            // What playback has left behind: classifications of frames long
            // past, truths whose frame was never recorded, frames no camera
            // took within a second.
            let kept = t_ns.saturating_sub(CLASSIFICATION_KEPT_NS);
            while p
                .tape
                .truth
                .first_key_value()
                .is_some_and(|(&frame, _)| frame < kept)
            {
                p.tape.truth.pop_first();
            }
            while p
                .tape
                .classifications
                .first_key_value()
                .is_some_and(|(&frame, _)| frame < kept)
            {
                p.tape.classifications.pop_first();
            }
            let stale = t_ns.saturating_sub(1_000_000_000);
            while p.tape.frames.front().is_some_and(|f| f.t_ns < stale) {
                p.tape.frames.pop_front();
            }
        });
    }

    fn finished(&self) -> bool {
        self.with(|p| p.tape.eof && p.tape.ahead.is_empty())
    }

    fn truth(&self, leg: Leg) -> Option<Terrain> {
        self.current().and_then(|t| t.truth[leg.index()])
    }

    fn distance_m(&self) -> Option<f64> {
        self.current().and_then(|t| t.distance_m)
    }
}

fn world_of(ctx: &BuildContext) -> Result<ReplayWorld, DeviceError> {
    ctx.world
        .as_ref()
        .and_then(|w| w.downcast_ref::<ReplayWorld>())
        .cloned()
        .ok_or_else(|| {
            DeviceError::new(
                ErrorKind::Config,
                format!(
                    "[{}]: plugin \"replay\" needs a [replay] section with the recording (replay.file)",
                    ctx.section
                ),
            )
        })
}

/// Camera: the recorded frames, each at its acquisition time.
pub struct ReplayCamera(ReplayWorld);

impl Camera for ReplayCamera {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        Ok(self.0.with(|p| {
            // The newest frame due, as a camera's driver queue would hand it.
            let now = p.cursor.now_ns;
            let mut newest = None;
            while p.tape.frames.front().is_some_and(|f| f.t_ns <= now) {
                newest = p.tape.frames.pop_front();
            }
            newest
        }))
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// Classifier: the recorded answer for each frame.
pub struct ReplayClassifier(ReplayWorld);

impl Classifier for ReplayClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        self.0
            .with(|p| p.tape.classifications.get(&frame.t_ns).copied())
            .ok_or_else(|| {
                DeviceError::new(
                    ErrorKind::Busy,
                    format!(
                        "the recording has no classification of the frame at {} ns",
                        frame.t_ns
                    ),
                )
            })
    }
}

/// IMU: the recorded samples of one thigh.
pub struct ReplayImu(ReplayWorld, usize);

impl Imu for ReplayImu {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let leg = self.1;
        Ok(self.0.with(|p| {
            let c = &mut p.cursor;
            let tick = c.tick?;
            if c.imu_given[leg] == Some(c.reached) {
                return None;
            }
            c.imu_given[leg] = Some(c.reached);
            tick.imu[leg]
        }))
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// Motor: the recorded feedback; commands are taken and dropped (open loop).
pub struct ReplayMotor(ReplayWorld, usize);

impl Motor for ReplayMotor {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn write(&mut self, _command: MotorCommand) -> Result<(), DeviceError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Option<MotorState>, DeviceError> {
        let leg = self.1;
        Ok(self.0.with(|p| {
            let c = &mut p.cursor;
            let tick = c.tick?;
            if c.motor_given[leg] == Some(c.reached) {
                return None;
            }
            c.motor_given[leg] = Some(c.reached);
            tick.motor[leg]
        }))
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// `plugin = "replay"`: every device kind, from the recording in `[replay]`.
pub struct ReplayPlugin;

impl Plugin for ReplayPlugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "replay",
            version: env!("CARGO_PKG_VERSION"),
            summary: "a recording played back: its frames, IMU samples, classifications and motor feedback",
            kinds: &[
                DeviceKind::Camera,
                DeviceKind::Classifier,
                DeviceKind::Imu,
                DeviceKind::Motor,
            ],
        }
    }

    /// None: what a replayed device gives is in the recording
    /// (`replay.file`).
    fn schema(&self, _kind: DeviceKind) -> exohal_hal::ParamSchema {
        exohal_hal::ParamSchema::new()
    }

    fn reads_pixels(&self) -> bool {
        false
    }

    fn camera(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Camera + Send>, DeviceError> {
        Ok(Box::new(ReplayCamera(world_of(ctx)?)))
    }

    fn classifier(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        Ok(Box::new(ReplayClassifier(world_of(ctx)?)))
    }

    fn imu(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Imu + Send>, DeviceError> {
        let leg = ctx.leg.map_or(0, Leg::index);
        Ok(Box::new(ReplayImu(world_of(ctx)?, leg)))
    }

    fn motor(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Motor + Send>, DeviceError> {
        let leg = ctx.leg.map_or(0, Leg::index);
        Ok(Box::new(ReplayMotor(world_of(ctx)?, leg)))
    }
}

/// A recording as a run's world: the profile's `[replay]`.
pub struct ReplayWorldPlugin;

impl exohal_hal::WorldPlugin for ReplayWorldPlugin {
    fn name(&self) -> &'static str {
        "replay"
    }

    fn tables(&self) -> Vec<exohal_hal::WorldTable> {
        let schema = exohal_hal::ParamSchema::new()
            .with(exohal_hal::ParamSpec::new(
                "file",
                exohal_hal::ParamType::Str,
                Some("".into()),
            ))
            .doc("file", "the recording to play back (exohal run --record)");
        vec![exohal_hal::WorldTable {
            name: "replay",
            doc: "a recording played back: every device reads what it recorded",
            schema,
            opens_world: true,
        }]
    }

    // No check of its own: the file is opened, and its absence reported,
    // when the run starts.

    fn open(&self, profile: &exohal_hal::Profile) -> Result<exohal_hal::RunWorld, WorldError> {
        let replay = profile
            .world_table("replay")
            .ok_or(WorldError::NoTable("replay"))?;
        // A string: its schema said so before the run.
        let file = replay.get("file").and_then(|f| f.as_str()).unwrap_or("");
        if file.is_empty() {
            return Err(exohal_hal::ParamError::new(
                "replay.file",
                "the recording to play (--set replay.file=run.mcap)",
                "nothing: replay.file is not set",
            )
            .into());
        }
        let tape = ReplayWorld::open(Path::new(file))?;
        let (playing, ended) = (tape.clone(), tape.clone());
        Ok(exohal_hal::RunWorld {
            handle: tape.handle(),
            world: Box::new(tape),
            body: None,
            progress: Box::new(move |t_ns| playing.progress(t_ns)),
            stopped_early: Box::new(move || ended.read_error()),
        })
    }
}
