//! The values that flow between devices, the controller and the recorder.
//!
//! They are plain data: `Copy` where they are small, `#[repr(u8)]` enums and
//! `u64` nanosecond timestamps, so that a later C ABI can carry them as they
//! are.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Monotonic time in nanoseconds. Every sample carries the time it was
/// acquired; the origin is the runner's (the start of the run, or the OS's
/// monotonic clock), never the wall clock.
pub type TimeNs = u64;

/// Nanoseconds in one second.
pub const NS_PER_S: f64 = 1e9;

/// The terrain classes of the paper: Incline Stairs, Level Ground, Decline
/// Stairs. The discriminant is the class index used by vote sums and
/// probability vectors.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[repr(u8)]
pub enum Terrain {
    /// Incline stairs (IS): walking up a flight.
    #[serde(rename = "IS")]
    InclineStairs = 0,
    /// Level ground (LG).
    #[serde(rename = "LG")]
    LevelGround = 1,
    /// Decline stairs (DS): walking down a flight.
    #[serde(rename = "DS")]
    DeclineStairs = 2,
}

impl Terrain {
    /// Number of classes.
    pub const COUNT: usize = 3;
    /// All classes in index order.
    pub const ALL: [Terrain; 3] = [
        Terrain::InclineStairs,
        Terrain::LevelGround,
        Terrain::DeclineStairs,
    ];

    /// The class index, `0..COUNT`.
    #[inline]
    pub fn index(self) -> usize {
        self as usize
    }

    /// The class with index `i`, if any.
    pub fn from_index(i: usize) -> Option<Terrain> {
        Self::ALL.get(i).copied()
    }

    /// The paper's abbreviation: "IS", "LG" or "DS".
    pub fn abbreviation(self) -> &'static str {
        match self {
            Terrain::InclineStairs => "IS",
            Terrain::LevelGround => "LG",
            Terrain::DeclineStairs => "DS",
        }
    }
}

impl fmt::Display for Terrain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.abbreviation())
    }
}

/// A name that is none of its kind's: a terrain, a mode, a ψ variant.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} {found:?}, expected {expected}")]
pub struct UnknownName {
    /// What the name was to be (`terrain`).
    pub kind: &'static str,
    /// The name given.
    pub found: String,
    /// The names there are (`IS, LG or DS`).
    pub expected: &'static str,
}

impl UnknownName {
    /// `found` is not a `kind`; `expected` lists the names.
    pub fn new(kind: &'static str, found: &str, expected: &'static str) -> Self {
        Self {
            kind,
            found: found.to_string(),
            expected,
        }
    }
}

impl FromStr for Terrain {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "IS" => Ok(Terrain::InclineStairs),
            "LG" => Ok(Terrain::LevelGround),
            "DS" => Ok(Terrain::DeclineStairs),
            other => Err(UnknownName::new("terrain", other, "IS, LG or DS")),
        }
    }
}

/// A leg of the wearer. The discriminant indexes per-leg arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum Leg {
    /// The left leg.
    Left = 0,
    /// The right leg.
    Right = 1,
}

impl Leg {
    /// Both legs in index order.
    pub const BOTH: [Leg; 2] = [Leg::Left, Leg::Right];

    /// The leg index, 0 or 1.
    #[inline]
    pub fn index(self) -> usize {
        self as usize
    }

    /// "left" or "right".
    pub fn name(self) -> &'static str {
        match self {
            Leg::Left => "left",
            Leg::Right => "right",
        }
    }
}

impl fmt::Display for Leg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The three conditions of the paper's protocol.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum Mode {
    /// Exo Off: the motors are released; estimation still runs.
    ExoOff = 0,
    /// Vision Off: every class gets the level-ground gain `M_LG`.
    VisionOff = 1,
    /// Vision On: the ranked vote picks `M_IS`, `M_LG` or `M_DS` each step.
    #[default]
    VisionOn = 2,
}

impl Mode {
    /// "exo-off", "vision-off" or "vision-on".
    pub fn name(self) -> &'static str {
        match self {
            Mode::ExoOff => "exo-off",
            Mode::VisionOff => "vision-off",
            Mode::VisionOn => "vision-on",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Mode {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "exo-off" => Ok(Mode::ExoOff),
            "vision-off" => Ok(Mode::VisionOff),
            "vision-on" => Ok(Mode::VisionOn),
            other => Err(UnknownName::new(
                "mode",
                other,
                "exo-off, vision-off or vision-on",
            )),
        }
    }
}

/// One classifier output: the top class, its confidence and the whole
/// probability vector (index order of [`Terrain::ALL`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Classification {
    /// Acquisition time of the classified frame, not the time the answer came.
    pub t_ns: TimeNs,
    /// The predicted class.
    pub terrain: Terrain,
    /// Confidence of the predicted class, in `[0, 1]`.
    pub confidence: f32,
    /// Softmax probabilities per class, in [`Terrain::ALL`] order.
    pub probabilities: [f32; Terrain::COUNT],
}

/// A fusion IMU's calibration: the orientation estimate's and each inertial
/// sensor's, 0 (uncalibrated) to 3 (fully calibrated), the scale fusion chips
/// report on (the BNO055's CALIB_STAT, the BNO08x's accuracy per report).
/// Sources without calibration report 3 everywhere.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
pub struct CalibrationStatus {
    /// The fused orientation's calibration, 0-3.
    pub system: u8,
    /// Gyroscope calibration, 0-3.
    pub gyro: u8,
    /// Accelerometer calibration, 0-3.
    pub accel: u8,
    /// Magnetometer calibration, 0-3.
    pub mag: u8,
}

impl CalibrationStatus {
    /// Every sensor fully calibrated.
    pub const FULL: CalibrationStatus = CalibrationStatus {
        system: 3,
        gyro: 3,
        accel: 3,
        mag: 3,
    };
}

/// One thigh IMU reading, already turned into the sagittal hip angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ImuSample {
    /// Acquisition time.
    pub t_ns: TimeNs,
    /// Hip flexion angle θ in rad, flexion positive, 0 standing upright.
    pub hip_flexion_rad: f64,
    /// Hip flexion angular velocity in rad/s.
    pub hip_velocity_rad_s: f64,
    /// Calibration status of the sensor.
    pub calibration: CalibrationStatus,
}

/// What the controller asks of one motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[repr(C, u8)]
pub enum MotorCommand {
    /// Zero assistance: a released motor (zero current in servo mode, zero
    /// torque and zero gains in MIT mode).
    Release,
    /// Track an output-shaft velocity, rad/s.
    Velocity {
        /// Output-shaft velocity, rad/s.
        velocity_rad_s: f64,
    },
}

impl MotorCommand {
    /// Whether this command gives no assistance.
    pub fn is_release(&self) -> bool {
        matches!(self, MotorCommand::Release)
    }
}

/// A command as a motor's driver put it on the wire, in SI units named in
/// each field (what `/motor/*/command` records beside the controller's
/// [`MotorCommand`]), by the control loop it addresses in the drive: a
/// current loop, a velocity loop, or an impedance law. (An AK-series drive
/// takes the first two in its servo mode and the third in its MIT mode;
/// recordings made before these names read them under the old ones,
/// `servo-current`, `servo-velocity` and `mit`.)
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "mode", rename_all = "kebab-case")]
pub enum SentCommand {
    /// Current loop; zero current releases the motor.
    #[serde(alias = "servo-current")]
    Current {
        /// Phase current, A.
        current_a: f64,
    },
    /// Velocity loop.
    #[serde(alias = "servo-velocity")]
    Velocity {
        /// Output-shaft velocity, rad/s.
        velocity_rad_s: f64,
    },
    /// Impedance law: torque = kp·(position − θ) + kd·(velocity − ω) +
    /// torque.
    #[serde(alias = "mit")]
    Impedance {
        /// Position set point, rad at the output.
        position_rad: f64,
        /// Velocity set point, rad/s at the output.
        velocity_rad_s: f64,
        /// Position gain, N·m/rad.
        kp: f64,
        /// Velocity gain, N·m·s/rad.
        kd: f64,
        /// Feed-forward torque, N·m.
        torque_nm: f64,
    },
}

impl SentCommand {
    /// How a motor that takes the controller's command as given (simulated,
    /// speed-controlled) receives it: a release is zero current.
    pub fn as_given(command: MotorCommand) -> Self {
        match command {
            MotorCommand::Release => SentCommand::Current { current_a: 0.0 },
            MotorCommand::Velocity { velocity_rad_s } => SentCommand::Velocity { velocity_rad_s },
        }
    }

    /// Whether the motor is released: zero current, or zero torque with
    /// zero gains (docs/design.md §6).
    pub fn is_release(&self) -> bool {
        match *self {
            SentCommand::Current { current_a } => current_a == 0.0,
            SentCommand::Velocity { .. } => false,
            SentCommand::Impedance {
                kp, kd, torque_nm, ..
            } => kp == 0.0 && kd == 0.0 && torque_nm == 0.0,
        }
    }
}

/// Fault reported by a motor's own drive, as the AK-series error byte lists
/// them (CubeMars driver manual, servo feedback byte 7).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum MotorFault {
    /// The drive reports no fault.
    #[default]
    NoFault = 0,
    /// Motor over-temperature.
    OverTemperature = 1,
    /// Over-current.
    OverCurrent = 2,
    /// Over-voltage.
    OverVoltage = 3,
    /// Under-voltage.
    UnderVoltage = 4,
    /// Encoder fault.
    Encoder = 5,
    /// Drive MOSFET over-temperature.
    MosfetOverTemperature = 6,
    /// Motor stall (locked rotor).
    Stall = 7,
    /// A code this version does not know.
    Unknown = 255,
}

impl MotorFault {
    /// Maps the drive's error byte to a fault.
    pub fn from_code(code: u8) -> MotorFault {
        match code {
            0 => MotorFault::NoFault,
            1 => MotorFault::OverTemperature,
            2 => MotorFault::OverCurrent,
            3 => MotorFault::OverVoltage,
            4 => MotorFault::UnderVoltage,
            5 => MotorFault::Encoder,
            6 => MotorFault::MosfetOverTemperature,
            7 => MotorFault::Stall,
            _ => MotorFault::Unknown,
        }
    }

    /// Whether the drive reports any fault.
    pub fn is_fault(self) -> bool {
        self != MotorFault::NoFault
    }
}

/// One motor feedback, in output-shaft SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct MotorState {
    /// Time the feedback was received.
    pub t_ns: TimeNs,
    /// Output-shaft position, rad.
    pub position_rad: f64,
    /// Output-shaft velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Phase current, A.
    pub current_a: f64,
    /// Drive temperature, degrees Celsius.
    pub temperature_c: f64,
    /// The drive's own fault report.
    pub fault: MotorFault,
}

/// Pixel layout of a [`Frame`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum PixelFormat {
    /// Packed 8-bit RGB, row-major, `width * height * 3` bytes.
    Rgb8,
    /// A JPEG (or MJPEG) bitstream of any length.
    Jpeg,
}

/// One camera frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Acquisition time.
    pub t_ns: TimeNs,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Layout of `data`.
    pub format: PixelFormat,
    /// The pixels.
    pub data: Vec<u8>,
    /// The true terrain ahead, when the source knows it (simulation, labelled
    /// image folders, recordings with ground truth).
    pub truth: Option<Terrain>,
    /// When `truth` last changed and when it next will, where the source
    /// knows its path (the simulated camera only): what a simulated
    /// classifier reads to err as a real network does around a change of
    /// terrain. A real camera's frames never carry it.
    pub truth_changes: Option<TruthChanges>,
}

/// The changes of a frame's true terrain nearest it in time
/// ([`Frame::truth_changes`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthChanges {
    /// The last change at or before the frame, if any.
    pub previous: Option<TruthChange>,
    /// The next change after the frame, as the walker's present pace
    /// predicts it; `None` when none lies ahead or the walker stands.
    pub next: Option<TruthChange>,
}

/// One change of the true terrain in view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthChange {
    /// Its place among the path's changes, from 0: the same change keeps
    /// its index from the first frame that foresees it to the last that
    /// remembers it.
    pub index: u32,
    /// When it happens (or happened).
    pub t_ns: TimeNs,
    /// The terrain before it.
    pub from: Terrain,
    /// The terrain after it.
    pub to: Terrain,
}

/// Why a frame cannot be what it says it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameDefect {
    /// A raw frame whose buffer does not hold `width * height * 3` bytes (a
    /// transfer cut short): (expected, held).
    WrongLength(usize, usize),
    /// A JPEG that does not start with SOI or has no EOI near its end.
    NotAJpeg,
}

impl fmt::Display for FrameDefect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameDefect::WrongLength(expected, held) => {
                write!(f, "an RGB frame needs {expected} bytes and holds {held}")
            }
            FrameDefect::NotAJpeg => f.write_str(
                "not a complete JPEG (no SOI marker at its start, or no EOI near its end)",
            ),
        }
    }
}

impl Frame {
    /// Checks that the buffer is what the header says, cheaply (no
    /// decoding): the vision path rejects a frame that fails it before a
    /// classifier sees it.
    pub fn check(&self) -> Result<(), FrameDefect> {
        match self.format {
            PixelFormat::Rgb8 => {
                let expected = self.width as usize * self.height as usize * 3;
                if self.data.len() == expected {
                    Ok(())
                } else {
                    Err(FrameDefect::WrongLength(expected, self.data.len()))
                }
            }
            PixelFormat::Jpeg => {
                // Some UVC cameras pad a frame after its EOI: look for it in
                // the last 4 KiB.
                let d = &self.data;
                let tail = &d[d.len().saturating_sub(4096)..];
                let has_eoi = tail.windows(2).any(|w| w == [0xFF, 0xD9]);
                if d.len() >= 4 && d[..2] == [0xFF, 0xD8] && has_eoi {
                    Ok(())
                } else {
                    Err(FrameDefect::NotAJpeg)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_check_finds_short_buffers_and_broken_jpegs() {
        let rgb = |bytes: usize| Frame {
            t_ns: 0,
            width: 4,
            height: 2,
            format: PixelFormat::Rgb8,
            data: vec![0; bytes],
            truth: None,
            truth_changes: None,
        };
        assert_eq!(rgb(24).check(), Ok(()));
        assert_eq!(rgb(12).check(), Err(FrameDefect::WrongLength(24, 12)));
        let jpeg = |data: Vec<u8>| Frame {
            format: PixelFormat::Jpeg,
            data,
            ..rgb(0)
        };
        assert_eq!(jpeg(vec![0xFF, 0xD8, 7, 0xFF, 0xD9]).check(), Ok(()));
        // Padding after the EOI, as some UVC cameras send.
        assert_eq!(jpeg(vec![0xFF, 0xD8, 7, 0xFF, 0xD9, 0, 0]).check(), Ok(()));
        assert_eq!(
            jpeg(vec![0xFF, 0xD8, 7, 8, 9]).check(),
            Err(FrameDefect::NotAJpeg)
        );
        assert_eq!(
            jpeg(vec![1, 2, 3, 0xFF, 0xD9]).check(),
            Err(FrameDefect::NotAJpeg)
        );
    }

    #[test]
    fn a_release_is_zero_current_or_zero_torque_and_gains() {
        assert!(SentCommand::as_given(MotorCommand::Release).is_release());
        let v = MotorCommand::Velocity {
            velocity_rad_s: 0.0,
        };
        assert!(
            !SentCommand::as_given(v).is_release(),
            "a speed of 0 holds the motor"
        );
        let mit = |kd: f64| SentCommand::Impedance {
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            kp: 0.0,
            kd,
            torque_nm: 0.0,
        };
        assert!(mit(0.0).is_release());
        assert!(!mit(0.5).is_release(), "damping is assistance");
    }
}
