//! The recording's channels, one table: topics, schema names and JSON
//! Schemas, and the payload of each channel, which the writer, the reader
//! and the live server share.

use super::*;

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

pub(crate) fn is_zero(bits: &u8) -> bool {
    *bits == 0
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

pub(crate) fn schema_json<T: schemars::JsonSchema>() -> Vec<u8> {
    serde_json::to_vec(&schemars::schema_for!(T)).unwrap_or_default()
}

/// `foxglove.CompressedImage`, as Foxglove defines it.
pub(crate) const COMPRESSED_IMAGE_SCHEMA: &str = r#"{"title":"foxglove.CompressedImage","description":"A compressed image","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of image"},"frame_id":{"type":"string","description":"Frame of reference for the image. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image."},"data":{"type":"string","contentEncoding":"base64","description":"Compressed image data"},"format":{"type":"string","description":"Image format"}}}"#;

/// `foxglove.Log`, as Foxglove defines it.
pub(crate) const LOG_SCHEMA: &str = r#"{"title":"foxglove.Log","description":"A log message","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of log message"},"level":{"title":"foxglove.LogLevel","description":"Log level","oneOf":[{"title":"UNKNOWN","const":0},{"title":"DEBUG","const":1},{"title":"INFO","const":2},{"title":"WARNING","const":3},{"title":"ERROR","const":4},{"title":"FATAL","const":5}]},"message":{"type":"string","description":"Log message"},"name":{"type":"string","description":"Process or node name"},"file":{"type":"string","description":"Filename"},"line":{"type":"integer","minimum":0,"description":"Line number in the file"}}}"#;
