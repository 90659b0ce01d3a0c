//! `exohal ak60 probe`: talks to a drive on a real bus, reports its
//! feedback and rate, and leaves it released.

use crate::firmware::{ControlMode, Firmware, MitFraming};
use crate::servo::PositionSide;

/// What `exohal ak60 probe` asks.
#[derive(Clone, Debug)]
pub struct ProbeOptions {
    /// The bus: `can0`, `slcan:/dev/ttyACM0`.
    pub bus: String,
    /// The driver id.
    pub id: u8,
    /// Servo or MIT.
    pub mode: ControlMode,
    /// The MIT framing.
    pub firmware: MitFraming,
    /// Which shaft the feedback's position is of.
    pub position_side: PositionSide,
    /// How long to listen after the drive answered.
    pub listen: std::time::Duration,
    /// slcan: the CAN bitrate.
    pub bitrate: u32,
}

/// What a probe found.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProbeReport {
    /// The bus as opened.
    pub bus: String,
    /// The driver id.
    pub driver_id: u8,
    /// `servo`, `mit-legacy` or `mit-v3`.
    pub firmware: &'static str,
    /// Feedback frames per second while listening.
    pub feedback_hz: f64,
    /// Feedback frames while listening.
    pub feedback_frames: u64,
    /// The drive's own position (no zero applied), rad.
    pub position_rad: f64,
    /// Velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Current, A.
    pub current_a: f64,
    /// Temperature, °C.
    pub temperature_c: f64,
    /// The drive's error, as the core names it (`no_fault`, ...).
    pub fault: exohal_core::MotorFault,
}

/// Talks to a drive: waits for its feedback (legacy MIT: enters MIT mode,
/// which answers), leaves it released, listens for `listen`, and lets it go
/// as the driver's stop does (0 A, or exit MIT mode). It commands no motion.
pub fn probe(o: &ProbeOptions) -> Result<ProbeReport, exohal_core::DeviceError> {
    use crate::driver::{Ak60Motor, DriverConfig, Opener};
    use crate::plugin::BusSpec;
    use exohal_core::{DeviceError, ErrorKind, Motor, MotorCommand};
    let spec = BusSpec::parse(&o.bus).map_err(|m| DeviceError::new(ErrorKind::Config, m))?;
    if spec == BusSpec::Emulated {
        return Err(DeviceError::new(
            ErrorKind::Config,
            "probe talks to a real bus; `exohal emulate ak60` serves an emulated drive on an slcan pseudo-terminal",
        ));
    }
    let firmware = Firmware::new(o.mode, o.firmware);
    let config = DriverConfig {
        firmware,
        position_side: o.position_side,
        ranges: firmware.default_ranges(),
        zero_at_start: false,
        // A probe reads each feedback and never trips on a slow uploader.
        feedback_timeout: std::time::Duration::from_secs(2),
        ..DriverConfig::servo("probe", o.id)
    };
    let bitrate = o.bitrate;
    let opener: Opener = Box::new(move || spec.open(bitrate, 115_200));
    let mut motor = Ak60Motor::new(config, opener, exohal_hal::RunClock::new());
    motor.start()?;
    let started = std::time::Instant::now();
    let counted_before = motor.frame_counts().feedback;
    let mut last = None;
    let result = (|| {
        while started.elapsed() < o.listen {
            // Legacy firmware answers commands only: a release each tick.
            if firmware == Firmware::MitLegacy {
                motor.write(MotorCommand::Release)?;
            }
            if let Some(state) = motor.read()? {
                last = Some(state);
            }
            // Legacy firmware replies to each release: 100 Hz, as in a run.
            let tick_ms = if firmware == Firmware::MitLegacy {
                10
            } else {
                2
            };
            std::thread::sleep(std::time::Duration::from_millis(tick_ms));
        }
        Ok::<(), DeviceError>(())
    })();
    let seconds = started.elapsed().as_secs_f64();
    let frames = motor.frame_counts().feedback - counted_before;
    let stopped = motor.stop();
    result?;
    stopped?;
    let state = last.ok_or_else(|| {
        DeviceError::new(
            ErrorKind::Timeout,
            format!("ak60 id {}: answered at start, then fell silent", o.id),
        )
    })?;
    Ok(ProbeReport {
        bus: o.bus.clone(),
        driver_id: o.id,
        firmware: firmware.name(),
        feedback_hz: frames as f64 / seconds,
        feedback_frames: frames,
        position_rad: state.position_rad,
        velocity_rad_s: state.velocity_rad_s,
        current_a: state.current_a,
        temperature_c: state.temperature_c,
        fault: state.fault,
    })
}
