//! The device traits that every backend implements, and their one error type.
//!
//! # Lifecycle (for driver authors)
//!
//! A device is built by its plugin factory from a validated profile section
//! (configured, not yet talking to hardware), then:
//!
//! 1. `start` opens the hardware and brings it up. It may block (datasheet
//!    delays, negotiation). On error the device is not running and may be
//!    started again if [`DeviceError::retryable`] says so.
//! 2. `read` / `write` / `classify` run in the loop. `read` never blocks: a
//!    driver whose hardware is slow runs its own thread and hands over the
//!    newest value.
//! 3. `stop` releases the hardware; for a motor it first leaves it released
//!    (no assistance). `stop` is safe to call twice and after an error.
//!
//! A device that returned a non-retryable error is in error: the runner stops
//! it and never silently reuses it.
//!
//! Times are [`TimeNs`](crate::TimeNs) on the runner's monotonic clock; units
//! are SI and are stated in each type's field names.

use crate::types::{Classification, Frame, ImuSample, MotorCommand, MotorState, SentCommand};
use std::fmt;

/// What kind of failure a [`DeviceError`] is; generic code reacts on this
/// without knowing the driver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No answer in time. Retrying may help.
    Timeout,
    /// A reply or frame was malformed (bad length, checksum, sync). Retrying may help.
    BadFrame,
    /// The device reported a transient status (for example BNO055
    /// BUS_OVER_RUN). Retrying may help.
    Busy,
    /// The device is gone (unplugged, port closed, bus off).
    Disconnected,
    /// The configuration is invalid or the device refused it.
    Config,
    /// The device reports a fault of its own (over-temperature, error code).
    DeviceFault,
    /// The device does not support what was asked.
    Unsupported,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// Whether repeating the same call can succeed.
    pub fn retryable(self) -> bool {
        matches!(self, Self::Timeout | Self::BadFrame | Self::Busy)
    }

    /// A short lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Timeout => "timeout",
            Self::BadFrame => "bad frame",
            Self::Busy => "busy",
            Self::Disconnected => "disconnected",
            Self::Config => "configuration",
            Self::DeviceFault => "device fault",
            Self::Unsupported => "unsupported",
            Self::Other => "error",
        }
    }
}

/// The error of every device call: its kind, and a message that says what
/// failed, where, and what was expected, e.g.
/// `ak60 id 1 on can0: reply was 6 bytes, expected 8`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message} ({})", kind.name())]
pub struct DeviceError {
    /// The kind of failure.
    pub kind: ErrorKind,
    /// What failed and where.
    pub message: String,
}

impl DeviceError {
    /// An error of `kind` with `message`.
    pub fn new(kind: ErrorKind, message: impl fmt::Display) -> Self {
        Self {
            kind,
            message: message.to_string(),
        }
    }

    /// Whether repeating the call can succeed.
    pub fn retryable(&self) -> bool {
        self.kind.retryable()
    }
}

/// A camera.
pub trait Camera {
    /// Opens and configures the device. May block.
    fn start(&mut self) -> Result<(), DeviceError>;
    /// The newest frame, or `None` if none arrived since the last call.
    /// Never blocks.
    fn read(&mut self) -> Result<Option<Frame>, DeviceError>;
    /// Stops streaming and closes the device.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

/// A thigh IMU that reports the sagittal hip angle.
pub trait Imu {
    /// Opens and brings the sensor up. May block (datasheet delays).
    fn start(&mut self) -> Result<(), DeviceError>;
    /// The newest sample, or `None` if none arrived since the last call.
    /// Never blocks.
    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError>;
    /// Stops the sensor.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

/// One actuator.
pub trait Motor {
    /// Opens the motor and enables it, released (no assistance). May block.
    fn start(&mut self) -> Result<(), DeviceError>;
    /// Sends one command. Never blocks on the bus: a full queue is an error.
    fn write(&mut self, command: MotorCommand) -> Result<(), DeviceError>;
    /// What the latest successful [`Motor::write`] of `command` put on the
    /// wire, for the recording; `None` if it sent nothing. Drivers that
    /// translate commands (modes, directions, limits) say what they sent;
    /// the default is a motor that takes the command as given.
    fn sent(&self, command: MotorCommand) -> Option<SentCommand> {
        Some(SentCommand::as_given(command))
    }
    /// The newest feedback, or `None` if none arrived since the last call.
    /// Never blocks.
    fn read(&mut self) -> Result<Option<MotorState>, DeviceError>;
    /// Releases the motor (zero current, or exit MIT mode), then closes it.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

/// What computes a classifier's outputs, as `exohal classify --json` and
/// a run's summary name it: the engine (`fast` or `stock` for the candle
/// plugin) and the instruction set its kernels run on, where that applies
/// (`avx512f`, `avx2+fma`, `portable`; null otherwise).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ClassifierEngine {
    /// The engine.
    pub name: String,
    /// Its kernels' instruction set, where it has a choice of them.
    pub isa: Option<String>,
}

/// A terrain classifier.
pub trait Classifier {
    /// Loads the model. May block.
    fn start(&mut self) -> Result<(), DeviceError>;
    /// Classifies one frame; the result carries the frame's time. Blocks for
    /// the inference: runners call it from the vision thread, never from the
    /// control tick.
    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError>;
    /// Releases the model.
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    /// What computes the outputs, where the classifier says (known from
    /// its settings, before `start`).
    fn engine(&self) -> Option<ClassifierEngine> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_names_what_and_kind() {
        let e = DeviceError::new(
            ErrorKind::BadFrame,
            "ak60 id 1 on can0: reply was 6 bytes, expected 8",
        );
        assert_eq!(
            e.to_string(),
            "ak60 id 1 on can0: reply was 6 bytes, expected 8 (bad frame)"
        );
        assert!(e.retryable());
        assert!(!DeviceError::new(ErrorKind::Disconnected, "x").retryable());
    }
}
