//! The set of devices one run drives.

use crate::plugin::DeviceKind;
use exohal_core::{
    Camera, Classifier, Controller, DeviceError, Imu, ImuSample, Leg, Motor, MotorCommand,
    MotorState, SentCommand,
};

/// Every device of the exosuit, as the profile chose them.
pub struct Devices {
    /// The belt camera.
    pub camera: Box<dyn Camera + Send>,
    /// The terrain classifier.
    pub classifier: Box<dyn Classifier + Send>,
    /// Thigh IMUs, left then right.
    pub imu: [Box<dyn Imu + Send>; 2],
    /// Motors, left then right.
    pub motor: [Box<dyn Motor + Send>; 2],
}

/// The devices that failed during a run (an error no retry helps): each is
/// left alone from then on, the controller was told (an IMU or a motor
/// stops assistance; the camera or the classifier degrades to Vision Off),
/// and the error is kept for the summary. Filled without allocating: the
/// error moves in.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeviceFailures {
    /// Per leg.
    pub imu: [Option<(u64, DeviceError)>; 2],
    /// Per leg.
    pub motor: [Option<(u64, DeviceError)>; 2],
    /// The camera.
    pub camera: Option<(u64, DeviceError)>,
    /// The classifier (an error it returned for good, or a panic).
    pub classifier: Option<(u64, DeviceError)>,
}

impl DeviceFailures {
    /// Each failure as `(run time, device, message)`, in device order.
    pub fn list(&self) -> Vec<(u64, &'static str, String)> {
        use crate::run::runner::{IMU_NAMES, MOTOR_NAMES};
        let named = [
            (IMU_NAMES[0], &self.imu[0]),
            (IMU_NAMES[1], &self.imu[1]),
            (MOTOR_NAMES[0], &self.motor[0]),
            (MOTOR_NAMES[1], &self.motor[1]),
            (DeviceKind::Camera.section(None), &self.camera),
            (DeviceKind::Classifier.section(None), &self.classifier),
        ];
        named
            .into_iter()
            .filter_map(|(name, f)| f.as_ref().map(|(t, e)| (*t, name, e.to_string())))
            .collect()
    }

    /// Whether nothing failed.
    pub fn is_empty(&self) -> bool {
        self.imu.iter().chain(&self.motor).all(Option::is_none)
            && self.camera.is_none()
            && self.classifier.is_none()
    }
}

/// The most distinct camera errors (an image file that does not decode)
/// a run keeps and says, in either runner.
pub const CAMERA_ERRORS_KEPT: usize = 64;

/// A camera read that failed and will be retried, in either runner: a
/// frame the camera could not make (an image file that does not decode) is
/// said once per distinct reason, as a warning at `t_ns`, and kept in
/// `kept`, up to [`CAMERA_ERRORS_KEPT`] of them.
pub(crate) fn keep_camera_error(
    kept: &mut Vec<String>,
    error: DeviceError,
    t_ns: u64,
    sinks: &crate::record::Sinks,
) {
    if error.kind == exohal_core::ErrorKind::BadFrame
        && kept.len() < CAMERA_ERRORS_KEPT
        && !kept.contains(&error.message)
    {
        sinks.log(
            t_ns,
            crate::record::LogLevel::Warning,
            format!("camera: {}", error.message),
        );
        kept.push(error.message);
    }
}

/// Bits of [`crate::TickEvents::device_errors`]: which IMU or motor driver
/// failed before a tick (a recording keeps them, so a re-run tells the
/// controller the same).
pub mod device_error_bit {
    /// `imu.left`, `imu.right`.
    pub const IMU: [u8; 2] = [1, 2];
    /// `motor.left`, `motor.right`.
    pub const MOTOR: [u8; 2] = [4, 8];
}

/// Whether a read error leaves the device usable: a busy device or one bad
/// frame is worth the next tick's read. A timeout is not: drivers read on
/// threads of their own and return one only when their own limit has
/// passed (the AK60-6's `feedback_timeout_ms`), which is their verdict.
fn transient(e: &DeviceError) -> bool {
    matches!(
        e.kind,
        exohal_core::ErrorKind::Busy | exohal_core::ErrorKind::BadFrame
    )
}

/// Reads `leg`'s IMU and motor unless they failed; a read that fails for
/// good marks the device failed, tells `controller` and sets the tick's
/// event bit. Transient errors count as no new data.
fn read_leg(
    devices: (&mut (dyn Imu + Send), &mut (dyn Motor + Send)),
    leg: Leg,
    t_ns: u64,
    failures: &mut DeviceFailures,
    controller: &mut Controller,
    events: &mut crate::TickEvents,
) -> (Option<ImuSample>, Option<MotorState>) {
    let i = leg.index();
    let (imu, motor) = devices;
    let mut sample = None;
    if failures.imu[i].is_none() {
        match imu.read() {
            Ok(s) => sample = s,
            Err(e) if transient(&e) => {}
            Err(e) => {
                failures.imu[i] = Some((t_ns, e));
                controller.report_device_error(leg, true);
                events.device_errors |= device_error_bit::IMU[i];
            }
        }
    }
    let mut state = None;
    if failures.motor[i].is_none() {
        match motor.read() {
            Ok(s) => state = s,
            Err(e) if transient(&e) => {}
            Err(e) => {
                failures.motor[i] = Some((t_ns, e));
                controller.report_device_error(leg, false);
                events.device_errors |= device_error_bit::MOTOR[i];
            }
        }
    }
    (sample, state)
}

/// Writes `command` to `leg`'s motor unless it failed; returns what went on
/// the wire. A failed write marks the motor failed and tells `controller`,
/// which acts on it at the next tick: its event bit goes into
/// `next_events`, the bits of the next tick.
fn write_leg(
    motor: &mut (dyn Motor + Send),
    leg: Leg,
    command: MotorCommand,
    t_ns: u64,
    failures: &mut DeviceFailures,
    controller: &mut Controller,
    next_events: &mut u8,
) -> Option<SentCommand> {
    let i = leg.index();
    if failures.motor[i].is_some() {
        return None;
    }
    match motor.write(command) {
        Ok(()) => motor.sent(command),
        Err(e) => {
            failures.motor[i] = Some((t_ns, e));
            controller.report_device_error(leg, false);
            *next_events |= device_error_bit::MOTOR[i];
            None
        }
    }
}

/// The IMU and motor devices of both legs, as the runners hold them.
pub(crate) type LegDevices<'a> = (
    &'a mut [Box<dyn Imu + Send>; 2],
    &'a mut [Box<dyn Motor + Send>; 2],
);

/// [`read_leg`] for both legs: each leg's IMU sample and motor feedback.
pub(crate) fn read_legs(
    (imu, motor): LegDevices<'_>,
    t_ns: u64,
    failures: &mut DeviceFailures,
    controller: &mut Controller,
    events: &mut crate::TickEvents,
) -> ([Option<ImuSample>; 2], [Option<MotorState>; 2]) {
    let mut samples = [None; 2];
    let mut states = [None; 2];
    for leg in Leg::BOTH {
        let i = leg.index();
        (samples[i], states[i]) = read_leg(
            (imu[i].as_mut(), motor[i].as_mut()),
            leg,
            t_ns,
            failures,
            controller,
            events,
        );
    }
    (samples, states)
}

/// [`write_leg`] for both legs: what went on each wire.
pub(crate) fn write_legs(
    motor: &mut [Box<dyn Motor + Send>; 2],
    commands: [MotorCommand; 2],
    t_ns: u64,
    failures: &mut DeviceFailures,
    controller: &mut Controller,
    next_events: &mut u8,
) -> [Option<SentCommand>; 2] {
    let mut sent = [None; 2];
    for leg in Leg::BOTH {
        let i = leg.index();
        sent[i] = write_leg(
            motor[i].as_mut(),
            leg,
            commands[i],
            t_ns,
            failures,
            controller,
            next_events,
        );
    }
    sent
}
