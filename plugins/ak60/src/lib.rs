//! # exohal-ak60
//!
//! The T-Motor (CubeMars) AK60-6 on CAN. So far: the framing of servo mode
//! and of MIT mode (legacy and V3 firmware) in output-side SI units
//! ([`servo`], [`mit`]), with the mechanics they share ([`units`]), and an
//! emulated drive without I/O ([`emulator`]). The driver and the emulator's
//! slcan server build on these.

pub mod candump;
pub mod driver;
pub mod emulated_bus;
pub mod emulator;
pub mod faults;
pub mod firmware;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod mit;
pub mod plugin;
pub mod probe;
pub mod servo;
pub mod slcan_server;
pub mod units;

/// Why a value cannot be put in a frame, or a frame is not the one
/// expected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// A command field outside what its frame can carry.
    #[error("{field} = {value} is outside {min} to {max}")]
    OutOfRange {
        /// The field, with its unit (`position_rad`).
        field: &'static str,
        /// The value asked for.
        value: f64,
        /// The least value the frame carries.
        min: f64,
        /// The largest.
        max: f64,
    },
    /// A frame of the wrong shape: identifier kind, length, or mode.
    #[error("frame {frame}: {why}")]
    Frame {
        /// The frame as `ID#DATA`.
        frame: String,
        /// What was expected.
        why: String,
    },
}

impl CodecError {
    pub(crate) fn frame(
        frame: &exohal_hal::transport::can::CanFrame,
        why: impl Into<String>,
    ) -> Self {
        CodecError::Frame {
            frame: exohal_hal::transport::can::format_candump(frame),
            why: why.into(),
        }
    }
}

/// Checks that `value` is finite and within `min..=max`.
pub(crate) fn check(
    field: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<f64, CodecError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(CodecError::OutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}
