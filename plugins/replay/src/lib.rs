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

use exohal_core::{
    Camera, Classification, Classifier, DeviceError, ErrorKind, Frame, Imu, ImuSample, Leg, Motor,
    MotorCommand, MotorState, PixelFormat, Terrain,
};
use exohal_hal::recording::{Recorded, Recording};
use exohal_hal::{BuildContext, DeviceKind, Plugin, PluginInfo};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// One recorded tick's inputs and truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct TickData {
    t_ns: u64,
    imu: [Option<ImuSample>; 2],
    motor: [Option<MotorState>; 2],
    truth: [Option<Terrain>; 2],
    distance_m: Option<f64>,
}

/// A recording indexed for playback.
#[derive(Debug, Default)]
pub struct Tape {
    ticks: Vec<TickData>,
    frames: Vec<Frame>,
    classifications: BTreeMap<u64, Classification>,
    /// The profile the recording was made with (TOML), if it says.
    pub profile_toml: Option<String>,
    /// Why the file ended early, if it did.
    pub truncated: Option<String>,
}

impl Tape {
    /// Indexes `recording`: inputs are grouped under the tick that follows
    /// them (the recorder writes a tick's inputs, then its `/tick`).
    pub fn new(recording: &Recording) -> Self {
        let mut tape = Tape {
            profile_toml: recording.profile_toml().map(str::to_string),
            truncated: recording.truncated.clone(),
            ..Tape::default()
        };
        let mut pending = TickData::default();
        let mut truth: BTreeMap<u64, Terrain> = BTreeMap::new();
        for message in &recording.messages {
            match &message.recorded {
                Recorded::Imu(leg, s) => pending.imu[*leg] = Some(*s),
                Recorded::MotorState(leg, s) => pending.motor[*leg] = Some(*s),
                Recorded::Classification(c) => {
                    tape.classifications.insert(c.t_ns, *c);
                }
                Recorded::FrameTruth(f) => {
                    truth.insert(f.t_ns, f.terrain);
                }
                Recorded::Frame { t_ns, jpeg } => tape.frames.push(Frame {
                    t_ns: *t_ns,
                    width: 0,
                    height: 0,
                    format: PixelFormat::Jpeg,
                    data: jpeg.clone(),
                    truth: None,
                }),
                Recorded::Tick(t) => {
                    pending.t_ns = t.t_ns;
                    pending.truth = t.truth;
                    pending.distance_m = t.distance_m;
                    tape.ticks.push(pending);
                    pending = TickData::default();
                }
                _ => {}
            }
        }
        for frame in &mut tape.frames {
            frame.truth = truth.get(&frame.t_ns).copied();
        }
        tape.frames.sort_by_key(|f| f.t_ns);
        tape
    }

    /// Ticks on the tape.
    pub fn ticks(&self) -> usize {
        self.ticks.len()
    }

    /// Time of the last tick, ns.
    pub fn last_tick_ns(&self) -> u64 {
        self.ticks.last().map_or(0, |t| t.t_ns)
    }
}

/// Where playback stands.
#[derive(Debug, Default)]
struct Cursor {
    now_ns: u64,
    /// Index of the latest tick at or before `now_ns`.
    tick: Option<usize>,
    /// Next frame to deliver.
    frame: usize,
    /// Tick whose IMU sample / motor feedback each leg last delivered.
    imu_given: [Option<usize>; 2],
    motor_given: [Option<usize>; 2],
}

/// The recording as the runner's world; its devices share it.
#[derive(Clone)]
pub struct ReplayWorld {
    tape: Arc<Tape>,
    cursor: Arc<Mutex<Cursor>>,
}

/// The handle devices downcast from [`BuildContext::world`].
pub type ReplayHandle = ReplayWorld;

impl ReplayWorld {
    /// Plays `tape`.
    pub fn new(tape: Tape) -> Self {
        Self {
            tape: Arc::new(tape),
            cursor: Arc::new(Mutex::new(Cursor::default())),
        }
    }

    /// Reads and indexes the recording at `path`.
    pub fn open(path: &Path) -> Result<Self, String> {
        let recording = Recording::read(path).map_err(|e| e.to_string())?;
        let tape = Tape::new(&recording);
        if tape.ticks.is_empty() {
            return Err(format!(
                "{}: no /tick messages: not a recording of exohal run",
                path.display()
            ));
        }
        Ok(Self::new(tape))
    }

    /// The tape.
    pub fn tape(&self) -> &Tape {
        &self.tape
    }

    /// The handle plugins downcast from [`BuildContext::world`].
    pub fn handle(&self) -> Arc<dyn std::any::Any + Send + Sync> {
        Arc::new(self.clone())
    }

    fn with<T>(&self, f: impl FnOnce(&Tape, &mut Cursor) -> T) -> T {
        let mut cursor = self.cursor.lock().unwrap_or_else(|p| p.into_inner());
        f(&self.tape, &mut cursor)
    }

    fn current(&self) -> Option<TickData> {
        self.with(|tape, c| c.tick.map(|i| tape.ticks[i]))
    }
}

impl exohal_hal::World for ReplayWorld {
    fn advance_to(&mut self, t_ns: u64) {
        self.with(|tape, c| {
            c.now_ns = t_ns;
            let n = tape.ticks.partition_point(|t| t.t_ns <= t_ns);
            c.tick = n.checked_sub(1);
        });
    }

    fn finished(&self) -> bool {
        self.with(|tape, c| tape.ticks.last().is_none_or(|last| c.now_ns >= last.t_ns))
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
        Ok(self.0.with(|tape, c| {
            // The newest frame due, as a camera's driver queue would hand it.
            let due = tape.frames[c.frame..].partition_point(|f| f.t_ns <= c.now_ns);
            if due == 0 {
                return None;
            }
            c.frame += due;
            Some(tape.frames[c.frame - 1].clone())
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
            .tape
            .classifications
            .get(&frame.t_ns)
            .copied()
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
        Ok(self.0.with(|tape, c| {
            let i = c.tick?;
            if c.imu_given[leg] == Some(i) {
                return None;
            }
            c.imu_given[leg] = Some(i);
            tape.ticks[i].imu[leg]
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
        Ok(self.0.with(|tape, c| {
            let i = c.tick?;
            if c.motor_given[leg] == Some(i) {
                return None;
            }
            c.motor_given[leg] = Some(i);
            tape.ticks[i].motor[leg]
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

    fn parameters(&self, _kind: DeviceKind) -> toml::Table {
        toml::Table::new()
    }

    fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), String> {
        match params.keys().next() {
            Some(key) => Err(format!(
                "unknown key {key:?}: replay devices take no parameters (the file is replay.file)"
            )),
            None => Ok(()),
        }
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
