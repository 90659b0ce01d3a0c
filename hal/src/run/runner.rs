//! What both runners share: why a run stops early ([`RunError`]), the
//! names of the legs' devices, and a classification guarded against a
//! classifier's panic.

use crate::plugin::DeviceKind;
use exohal_core::{Classification, DeviceError, Leg};

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A device failed in a way no retry can help; the motors were stopped.
    #[error("{device}: {error}")]
    Device {
        /// Which device (`imu.left`, `motor.right`, `camera`, ...).
        device: &'static str,
        /// What it said.
        error: DeviceError,
    },
}

/// The IMUs' names, by leg index.
pub(crate) const IMU_NAMES: [&str; 2] = [
    DeviceKind::Imu.section(Some(Leg::Left)),
    DeviceKind::Imu.section(Some(Leg::Right)),
];
/// The motors' names, by leg index.
pub(crate) const MOTOR_NAMES: [&str; 2] = [
    DeviceKind::Motor.section(Some(Leg::Left)),
    DeviceKind::Motor.section(Some(Leg::Right)),
];

/// Classifies `frame`, catching a panic: `Err((error, true))` when the
/// classifier is lost for good (it panicked, or failed in a way no retry
/// helps), `Err((error, false))` for one frame it could not classify.
pub(crate) fn classify_guarded(
    classifier: &mut (dyn exohal_core::Classifier + Send),
    frame: &exohal_core::Frame,
) -> Result<Classification, (DeviceError, bool)> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| classifier.classify(frame))) {
        Ok(Ok(c)) => Ok(c),
        Ok(Err(e)) => {
            let lost = matches!(
                e.kind,
                exohal_core::ErrorKind::Disconnected | exohal_core::ErrorKind::Config
            );
            Err((e, lost))
        }
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("no message");
            Err((
                DeviceError::new(
                    exohal_core::ErrorKind::Other,
                    format!("the classifier panicked: {what}"),
                ),
                true,
            ))
        }
    }
}
