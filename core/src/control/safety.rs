//! The safety supervisor (docs/design.md §6): it checks every tick and takes the
//! assistance to zero on any fault.
//!
//! * **Checks.** IMU freshness, finite and plausible hip angles (range, and
//!   the jump between consecutive samples), motor feedback freshness and
//!   finiteness, the drive's own fault code, motor temperature and speed, and
//!   faults the runner reports (a device's driver failing, per leg; and
//!   [`FaultKind::External`]: a signal, an operator stop). The IMU's own
//!   calibration is watched (a sensor that had been calibrated and falls to
//!   zero has lost its reference), and each motor's measured speed is held
//!   to the envelope between the commands sent and a first-order response
//!   to them as slow as the drive's speed loop may be: a speed that stays
//!   outside means the drive no longer does what it is told. Classifier liveness is watched too, but losing vision is not a
//!   fault: the controller degrades to Vision Off gains instead.
//! * **Ramp.** On the first fault the command scale falls linearly from its
//!   value to zero over `ramp_time_ms`, measured from the tick that detected
//!   the fault, whatever the tick timing; every command at or after
//!   `t_fault + ramp_time` is a release. Losing an IMU or a motor stops both
//!   legs: assistance on one leg alone can unbalance the wearer.
//! * **Latch.** Then the supervisor stays [`SafetyState::Released`] until
//!   [`SafetySupervisor::arm`] is called with every fault cleared, or, if
//!   `auto_rearm_ms > 0`, once the faults have stayed clear that long.
//!   It starts [`SafetyState::Disarmed`]: the operator arms it.

use crate::config::{ConfigError, check_range};
use crate::control::standing::StandingDetector;
use crate::types::{ImuSample, Leg, MotorState, TimeNs};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Limits and timeouts of the supervisor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Longest time without a valid IMU sample, ms.
    pub imu_timeout_ms: f64,
    /// Longest time without motor feedback, ms.
    pub motor_timeout_ms: f64,
    /// Longest time without a classification before vision counts as lost, ms.
    pub classifier_timeout_ms: f64,
    /// Time from a fault's detection to zero assistance, ms.
    pub ramp_time_ms: f64,
    /// The promise: from a fault's onset to zero assistance (detection plus
    /// ramp) takes at most this long, ms (500 by default). The fault matrix
    /// holds every injected fault to it; a profile may tighten it (with
    /// shorter timeouts and ramp), and must leave room for its ramp.
    pub release_bound_ms: f64,
    /// Largest plausible hip angle magnitude, rad.
    pub max_hip_angle_rad: f64,
    /// Largest plausible change of hip angle between consecutive samples, rad.
    pub max_hip_jump_rad: f64,
    /// Largest measured motor speed magnitude, rad/s at the output.
    pub max_motor_velocity_rad_s: f64,
    /// Largest plausible motor position magnitude, rad at the output.
    pub max_motor_position_rad: f64,
    /// Highest motor temperature, °C.
    pub max_temperature_c: f64,
    /// Re-arm automatically after the faults stayed clear this long, ms; 0
    /// means only [`SafetySupervisor::arm`] re-arms.
    pub auto_rearm_ms: f64,
    /// The slowest time constant the drive's speed loop may have, ms: a
    /// healthy drive's speed lies between the command and a first-order
    /// response this slow to it ([`FaultKind::MotorDiverge`]); 0 turns the
    /// check off.
    pub motor_time_constant_ms: f64,
    /// How far outside that envelope the measured speed may be, rad/s at
    /// the output, before it counts as divergence.
    pub max_velocity_residual_rad_s: f64,
    /// How long the residual must stay above its limit, ms.
    pub velocity_residual_ms: f64,
    /// An IMU whose hip angle has not changed at all (bit for bit) for this
    /// long is frozen ([`FaultKind::ImuFrozen`]): a live sensor on a person
    /// always moves by its resolution. 0 turns the check off (what a
    /// recording made before it replays with).
    pub imu_frozen_ms: f64,
    /// A leg whose hip angle spans less than this over
    /// `standing_window_ms` is standing, and the assistance ramps to zero
    /// until both legs walk again ([`crate::control::standing`]), rad. 0
    /// turns it off (what a recording made before it replays with).
    pub standing_range_rad: f64,
    /// The window the span is taken over, ms.
    pub standing_window_ms: f64,
    /// Time the assistance takes to ramp to zero when standing, and back
    /// when walking resumes, ms.
    pub standing_ramp_ms: f64,
}

/// What a key absent from an older recording's `[safety]` replays with:
/// the checks added since, off, so that such a recording replays bit for
/// bit and evaluates the same.
pub const LEGACY_SAFETY_DEFAULTS: [(&str, f64); 2] =
    [("imu_frozen_ms", 0.0), ("standing_range_rad", 0.0)];

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            imu_timeout_ms: 50.0,
            motor_timeout_ms: 100.0,
            classifier_timeout_ms: 1000.0,
            ramp_time_ms: 200.0,
            release_bound_ms: 500.0,
            max_hip_angle_rad: 150f64.to_radians(),
            max_hip_jump_rad: 30f64.to_radians(),
            max_motor_velocity_rad_s: 25.0,
            max_motor_position_rad: 100.0,
            max_temperature_c: 80.0,
            auto_rearm_ms: 0.0,
            motor_time_constant_ms: 100.0,
            max_velocity_residual_rad_s: 4.0,
            velocity_residual_ms: 100.0,
            imu_frozen_ms: 1000.0,
            standing_range_rad: 10f64.to_radians(),
            standing_window_ms: 1000.0,
            standing_ramp_ms: 500.0,
        }
    }
}

/// A safety bound set looser than its default: a profile may tighten the
/// bounds freely, and loosening one is said at startup, in the summary and
/// in the recording ([`SafetyConfig::loosened`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LoosenedBound {
    /// The profile key (`safety.imu_timeout_ms`).
    pub key: &'static str,
    /// Its default.
    pub default: f64,
    /// The value in force.
    pub value: f64,
}

impl SafetyConfig {
    /// The bounds set looser than [`SafetyConfig::default`]'s: a longer
    /// timeout, ramp or release bound, a larger plausible angle, jump,
    /// speed, position or temperature, automatic re-arming, a slower (or no)
    /// speed-loop model, a larger or longer residual allowed.
    pub fn loosened(&self) -> Vec<LoosenedBound> {
        let d = Self::default();
        // (key, default, value, whether the value is looser).
        let bounds = [
            (
                "safety.imu_timeout_ms",
                d.imu_timeout_ms,
                self.imu_timeout_ms,
                self.imu_timeout_ms > d.imu_timeout_ms,
            ),
            (
                "safety.motor_timeout_ms",
                d.motor_timeout_ms,
                self.motor_timeout_ms,
                self.motor_timeout_ms > d.motor_timeout_ms,
            ),
            (
                "safety.ramp_time_ms",
                d.ramp_time_ms,
                self.ramp_time_ms,
                self.ramp_time_ms > d.ramp_time_ms,
            ),
            (
                "safety.release_bound_ms",
                d.release_bound_ms,
                self.release_bound_ms,
                self.release_bound_ms > d.release_bound_ms,
            ),
            (
                "safety.max_hip_angle_rad",
                d.max_hip_angle_rad,
                self.max_hip_angle_rad,
                self.max_hip_angle_rad > d.max_hip_angle_rad,
            ),
            (
                "safety.max_hip_jump_rad",
                d.max_hip_jump_rad,
                self.max_hip_jump_rad,
                self.max_hip_jump_rad > d.max_hip_jump_rad,
            ),
            (
                "safety.max_motor_velocity_rad_s",
                d.max_motor_velocity_rad_s,
                self.max_motor_velocity_rad_s,
                self.max_motor_velocity_rad_s > d.max_motor_velocity_rad_s,
            ),
            (
                "safety.max_motor_position_rad",
                d.max_motor_position_rad,
                self.max_motor_position_rad,
                self.max_motor_position_rad > d.max_motor_position_rad,
            ),
            (
                "safety.max_temperature_c",
                d.max_temperature_c,
                self.max_temperature_c,
                self.max_temperature_c > d.max_temperature_c,
            ),
            (
                "safety.auto_rearm_ms",
                d.auto_rearm_ms,
                self.auto_rearm_ms,
                self.auto_rearm_ms != d.auto_rearm_ms,
            ),
            (
                "safety.motor_time_constant_ms",
                d.motor_time_constant_ms,
                self.motor_time_constant_ms,
                self.motor_time_constant_ms == 0.0
                    || self.motor_time_constant_ms > d.motor_time_constant_ms,
            ),
            (
                "safety.max_velocity_residual_rad_s",
                d.max_velocity_residual_rad_s,
                self.max_velocity_residual_rad_s,
                self.max_velocity_residual_rad_s > d.max_velocity_residual_rad_s,
            ),
            (
                "safety.velocity_residual_ms",
                d.velocity_residual_ms,
                self.velocity_residual_ms,
                self.velocity_residual_ms > d.velocity_residual_ms,
            ),
            (
                "safety.imu_frozen_ms",
                d.imu_frozen_ms,
                self.imu_frozen_ms,
                self.imu_frozen_ms == 0.0 || self.imu_frozen_ms > d.imu_frozen_ms,
            ),
            (
                "safety.standing_range_rad",
                d.standing_range_rad,
                self.standing_range_rad,
                self.standing_range_rad == 0.0,
            ),
            (
                "safety.standing_window_ms",
                d.standing_window_ms,
                self.standing_window_ms,
                self.standing_window_ms > d.standing_window_ms,
            ),
            (
                "safety.standing_ramp_ms",
                d.standing_ramp_ms,
                self.standing_ramp_ms,
                self.standing_ramp_ms > d.standing_ramp_ms,
            ),
        ];
        bounds
            .into_iter()
            .filter(|b| b.3)
            .map(|(key, default, value, _)| LoosenedBound {
                key,
                default,
                value,
            })
            .collect()
    }

    /// Checks every field; keys are reported under `prefix` (e.g. `safety`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        check_range(&key("imu_timeout_ms"), self.imu_timeout_ms, 1.0, 10_000.0)?;
        check_range(
            &key("motor_timeout_ms"),
            self.motor_timeout_ms,
            1.0,
            10_000.0,
        )?;
        check_range(
            &key("classifier_timeout_ms"),
            self.classifier_timeout_ms,
            1.0,
            60_000.0,
        )?;
        check_range(&key("ramp_time_ms"), self.ramp_time_ms, 0.0, 5_000.0)?;
        check_range(
            &key("release_bound_ms"),
            self.release_bound_ms,
            10.0,
            5_000.0,
        )?;
        // Detection takes a tick at least: the ramp alone must fit the bound.
        if self.ramp_time_ms + 10.0 > self.release_bound_ms {
            return Err(ConfigError {
                key: key("ramp_time_ms"),
                expected: format!(
                    "at most {} - 10 (release_bound_ms, less a tick for detection)",
                    self.release_bound_ms
                ),
                got: self.ramp_time_ms.to_string(),
            });
        }
        check_range(&key("max_hip_angle_rad"), self.max_hip_angle_rad, 0.1, 3.2)?;
        check_range(&key("max_hip_jump_rad"), self.max_hip_jump_rad, 0.01, 6.3)?;
        check_range(
            &key("max_motor_velocity_rad_s"),
            self.max_motor_velocity_rad_s,
            0.1,
            1e3,
        )?;
        check_range(
            &key("max_temperature_c"),
            self.max_temperature_c,
            0.0,
            200.0,
        )?;
        check_range(&key("auto_rearm_ms"), self.auto_rearm_ms, 0.0, 3_600_000.0)?;
        if self.motor_time_constant_ms != 0.0 {
            check_range(
                &key("motor_time_constant_ms"),
                self.motor_time_constant_ms,
                1.0,
                10_000.0,
            )?;
        }
        check_range(
            &key("max_velocity_residual_rad_s"),
            self.max_velocity_residual_rad_s,
            0.1,
            1e3,
        )?;
        check_range(
            &key("velocity_residual_ms"),
            self.velocity_residual_ms,
            0.0,
            10_000.0,
        )?;
        check_range(&key("imu_frozen_ms"), self.imu_frozen_ms, 0.0, 60_000.0)?;
        check_range(
            &key("standing_range_rad"),
            self.standing_range_rad,
            0.0,
            1.0,
        )?;
        check_range(
            &key("standing_window_ms"),
            self.standing_window_ms,
            100.0,
            10_000.0,
        )?;
        check_range(
            &key("standing_ramp_ms"),
            self.standing_ramp_ms,
            0.0,
            5_000.0,
        )
    }
}

/// What went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum FaultKind {
    /// No valid IMU sample within `imu_timeout_ms`.
    ImuTimeout = 0,
    /// A non-finite or out-of-range hip angle or velocity.
    ImuInvalid = 1,
    /// A hip angle jump larger than `max_hip_jump_rad` between two samples.
    ImuJump = 2,
    /// No motor feedback within `motor_timeout_ms`.
    MotorTimeout = 3,
    /// Non-finite or implausible (position beyond `max_motor_position_rad`)
    /// motor feedback.
    MotorInvalid = 4,
    /// The drive reports a fault code.
    MotorDrive = 5,
    /// Motor temperature above `max_temperature_c`.
    MotorOverTemperature = 6,
    /// Measured motor speed above `max_motor_velocity_rad_s`.
    MotorOverspeed = 7,
    /// Reported by the runner: a signal, an operator stop.
    External = 8,
    /// The IMU's gyroscope or fusion calibration fell to zero after it had
    /// been full.
    ImuCalibrationLost = 9,
    /// The measured motor speed left the speed-loop model of the commands
    /// by more than `max_velocity_residual_rad_s` for `velocity_residual_ms`.
    MotorDiverge = 10,
    /// Reported by the runner: the IMU's driver failed (port gone, protocol
    /// lost beyond its retries).
    ImuDeviceError = 11,
    /// Reported by the runner: the motor's driver failed (bus-off, send
    /// refused).
    MotorDeviceError = 12,
    /// The hip angle has not changed at all for `imu_frozen_ms`: a sensor
    /// (or its driver) that repeats its last value with fresh time stamps.
    ImuFrozen = 13,
}

impl FaultKind {
    /// The kinds that concern one leg, in bit order: those before
    /// [`FaultKind::External`] and those after it.
    const PER_LEG: [[FaultKind; 8]; 2] = [
        [
            FaultKind::ImuTimeout,
            FaultKind::ImuInvalid,
            FaultKind::ImuJump,
            FaultKind::MotorTimeout,
            FaultKind::MotorInvalid,
            FaultKind::MotorDrive,
            FaultKind::MotorOverTemperature,
            FaultKind::MotorOverspeed,
        ],
        [
            FaultKind::ImuCalibrationLost,
            FaultKind::MotorDiverge,
            FaultKind::ImuDeviceError,
            FaultKind::MotorDeviceError,
            FaultKind::ImuFrozen,
            // Padding: the second row has five kinds.
            FaultKind::ImuCalibrationLost,
            FaultKind::ImuCalibrationLost,
            FaultKind::ImuCalibrationLost,
        ],
    ];

    /// Whether the fault concerns an IMU (else a motor, or neither).
    pub fn is_imu(self) -> bool {
        matches!(
            self,
            FaultKind::ImuTimeout
                | FaultKind::ImuInvalid
                | FaultKind::ImuJump
                | FaultKind::ImuCalibrationLost
                | FaultKind::ImuDeviceError
                | FaultKind::ImuFrozen
        )
    }

    /// A kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::ImuTimeout => "imu-timeout",
            FaultKind::ImuInvalid => "imu-invalid",
            FaultKind::ImuJump => "imu-jump",
            FaultKind::MotorTimeout => "motor-timeout",
            FaultKind::MotorInvalid => "motor-invalid",
            FaultKind::MotorDrive => "motor-drive-fault",
            FaultKind::MotorOverTemperature => "motor-over-temperature",
            FaultKind::MotorOverspeed => "motor-overspeed",
            FaultKind::External => "external",
            FaultKind::ImuCalibrationLost => "imu-calibration-lost",
            FaultKind::MotorDiverge => "motor-diverge",
            FaultKind::ImuDeviceError => "imu-device-error",
            FaultKind::MotorDeviceError => "motor-device-error",
            FaultKind::ImuFrozen => "imu-frozen",
        }
    }
}

/// A fault and the leg it concerns (none for [`FaultKind::External`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Fault {
    /// What went wrong.
    pub kind: FaultKind,
    /// Where, if on one leg.
    pub leg: Option<Leg>,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.leg {
            Some(leg) => write!(f, "{} ({leg})", self.kind.name()),
            None => f.write_str(self.kind.name()),
        }
    }
}

/// A set of faults, as bits (no allocation).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema,
)]
pub struct FaultSet(pub u32);

/// How far after the tick time an IMU sample may be stamped, ns: 1 s, far
/// beyond any loop's lateness, so only a corrupt time stamp (a sample from
/// the future, or one stamped near `u64::MAX`) is refused for it.
pub const MAX_SAMPLE_LEAD_NS: TimeNs = 1_000_000_000;

const EXTERNAL_BIT: u32 = 16;

impl FaultSet {
    /// No faults.
    pub const EMPTY: FaultSet = FaultSet(0);

    fn bit(fault: Fault) -> u32 {
        match (fault.kind, fault.leg) {
            (FaultKind::External, _) | (_, None) => EXTERNAL_BIT,
            (kind, Some(leg)) => kind as u32 * 2 + leg as u32,
        }
    }

    /// Adds `fault`.
    pub fn insert(&mut self, fault: Fault) {
        self.0 |= 1 << Self::bit(fault);
    }

    /// Whether `fault` is in the set.
    pub fn contains(&self, fault: Fault) -> bool {
        self.0 & (1 << Self::bit(fault)) != 0
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }

    /// The faults of `self` that are not in `other`.
    pub fn without(self, other: FaultSet) -> FaultSet {
        FaultSet(self.0 & !other.0)
    }

    /// The union.
    pub fn union(self, other: FaultSet) -> FaultSet {
        FaultSet(self.0 | other.0)
    }

    /// The faults, in bit order.
    pub fn iter(self) -> impl Iterator<Item = Fault> {
        let per_leg = |kinds: &'static [FaultKind]| {
            kinds.iter().flat_map(|&kind| {
                Leg::BOTH.into_iter().map(move |leg| Fault {
                    kind,
                    leg: Some(leg),
                })
            })
        };
        per_leg(&FaultKind::PER_LEG[0])
            .chain(std::iter::once(Fault {
                kind: FaultKind::External,
                leg: None,
            }))
            .chain(per_leg(&FaultKind::PER_LEG[1][..4]))
            .filter(move |f| self.contains(*f))
    }
}

impl fmt::Display for FaultSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for fault in self.iter() {
            if !first {
                f.write_str(", ")?;
            }
            write!(f, "{fault}")?;
            first = false;
        }
        if first {
            f.write_str("none")?;
        }
        Ok(())
    }
}

/// The supervisor's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum SafetyState {
    /// Not armed yet: motors released.
    Disarmed = 0,
    /// Assisting.
    Active = 1,
    /// A fault was detected: the command scale is falling to zero.
    Ramping = 2,
    /// Zero assistance, latched until re-armed.
    Released = 3,
}

/// What the supervisor decided this tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SafetyTelemetry {
    /// The state after this tick.
    pub state: SafetyState,
    /// Factor on every motor command, `[0, 1]`; 0 means release.
    pub scale: f64,
    /// Faults present this tick.
    pub active: FaultSet,
    /// Faults that were not present the tick before.
    pub new: FaultSet,
    /// The faults of the current trip, until re-armed.
    pub latched: FaultSet,
    /// Time of the current trip.
    pub trip_ns: Option<TimeNs>,
    /// Whether classifications are arriving within `classifier_timeout_ms`.
    pub vision_ok: bool,
    /// Whether the wearer stands still (`scale` then ramps to zero, and
    /// back once walking resumes); absent when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub standing: bool,
}

/// The supervisor, see the module doc.
#[derive(Clone, Debug)]
pub struct SafetySupervisor {
    config: SafetyConfig,
    state: SafetyState,
    start_ns: Option<TimeNs>,
    imu_last_ns: [Option<TimeNs>; 2],
    imu_last_angle: [Option<f64>; 2],
    motor_last_ns: [Option<TimeNs>; 2],
    motor_condition: [FaultSet; 2],
    pending: FaultSet,
    active: FaultSet,
    latched: FaultSet,
    trip: Option<(TimeNs, f64)>,
    scale: f64,
    clear_since_ns: Option<TimeNs>,
    vision_last_ns: Option<TimeNs>,
    /// Per leg: whether gyroscope and fusion calibration have been full.
    imu_was_calibrated: [[bool; 2]; 2],
    motor_last_velocity: [Option<f64>; 2],
    /// The speed-loop model per leg: (time, modelled speed, commanded
    /// speed), while a velocity is commanded.
    motor_model: [Option<(TimeNs, f64, f64)>; 2],
    residual_since_ns: [Option<TimeNs>; 2],
    /// Per leg: since when the hip angle has been exactly the same.
    imu_same_since_ns: [Option<TimeNs>; 2],
    standing: StandingDetector,
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms * 1e6) as u64
}

impl SafetySupervisor {
    /// A disarmed supervisor; `config` is validated.
    pub fn new(config: SafetyConfig) -> Result<Self, ConfigError> {
        config.validate("safety")?;
        Ok(Self {
            config,
            state: SafetyState::Disarmed,
            start_ns: None,
            imu_last_ns: [None; 2],
            imu_last_angle: [None; 2],
            motor_last_ns: [None; 2],
            motor_condition: [FaultSet::EMPTY; 2],
            pending: FaultSet::EMPTY,
            active: FaultSet::EMPTY,
            latched: FaultSet::EMPTY,
            trip: None,
            scale: 0.0,
            clear_since_ns: None,
            vision_last_ns: None,
            imu_was_calibrated: [[false; 2]; 2],
            motor_last_velocity: [None; 2],
            motor_model: [None; 2],
            residual_since_ns: [None; 2],
            imu_same_since_ns: [None; 2],
            standing: StandingDetector::new(
                config.standing_range_rad,
                config.standing_window_ms,
                config.standing_ramp_ms,
            ),
        })
    }

    /// The state.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// The faults found at the latest evaluation.
    pub fn active(&self) -> FaultSet {
        self.active
    }

    /// Checks one IMU sample of `leg`, taken at the tick time `now_ns`;
    /// returns whether it may be used. A sample stamped more than
    /// [`MAX_SAMPLE_LEAD_NS`] after the tick is invalid: no clock a driver
    /// reads runs that far ahead of the loop's, so its time stamp is
    /// corrupt (docs/design.md §5).
    pub fn check_imu(&mut self, leg: Leg, sample: &ImuSample, now_ns: TimeNs) -> bool {
        let angle = sample.hip_flexion_rad;
        if !angle.is_finite()
            || !sample.hip_velocity_rad_s.is_finite()
            || angle.abs() > self.config.max_hip_angle_rad
            || sample.t_ns > now_ns.saturating_add(MAX_SAMPLE_LEAD_NS)
        {
            self.pending.insert(Fault {
                kind: FaultKind::ImuInvalid,
                leg: Some(leg),
            });
            return false;
        }
        let previous = self.imu_last_angle[leg.index()].replace(angle);
        // Frozen: the very same angle, sample after sample, for
        // `imu_frozen_ms`.
        let same_since = &mut self.imu_same_since_ns[leg.index()];
        if previous.is_none_or(|p| p.to_bits() != angle.to_bits()) {
            *same_since = Some(sample.t_ns);
        }
        if self.config.imu_frozen_ms > 0.0
            && same_since.is_some_and(|since| {
                sample.t_ns.saturating_sub(since) >= ms_to_ns(self.config.imu_frozen_ms)
            })
        {
            self.pending.insert(Fault {
                kind: FaultKind::ImuFrozen,
                leg: Some(leg),
            });
            return false;
        }
        if previous.is_some_and(|p| (angle - p).abs() > self.config.max_hip_jump_rad) {
            self.pending.insert(Fault {
                kind: FaultKind::ImuJump,
                leg: Some(leg),
            });
            return false;
        }
        self.imu_last_ns[leg.index()] = Some(sample.t_ns);
        // Lost: the gyroscope's or the fusion's calibration falls to zero
        // after it had been full (a sensor still calibrating after power-up
        // is no fault).
        let c = sample.calibration;
        let i = leg.index();
        let was = &mut self.imu_was_calibrated[i];
        was[0] |= c.gyro == 3;
        was[1] |= c.system == 3;
        if (was[0] && c.gyro == 0) || (was[1] && c.system == 0) {
            self.pending.insert(Fault {
                kind: FaultKind::ImuCalibrationLost,
                leg: Some(leg),
            });
            return false;
        }
        self.standing.sample(leg, sample.t_ns, angle);
        true
    }

    /// Checks one motor feedback of `leg`; returns whether it may be used.
    pub fn check_motor(&mut self, leg: Leg, state: &MotorState) -> bool {
        let finite = state.position_rad.is_finite()
            && state.velocity_rad_s.is_finite()
            && state.current_a.is_finite()
            && state.temperature_c.is_finite()
            && state.position_rad.abs() <= self.config.max_motor_position_rad;
        if !finite {
            self.pending.insert(Fault {
                kind: FaultKind::MotorInvalid,
                leg: Some(leg),
            });
            return false;
        }
        self.motor_last_ns[leg.index()] = Some(state.t_ns);
        let mut condition = FaultSet::EMPTY;
        let mut flag = |kind, on: bool| {
            if on {
                condition.insert(Fault {
                    kind,
                    leg: Some(leg),
                });
            }
        };
        flag(FaultKind::MotorDrive, state.fault.is_fault());
        flag(
            FaultKind::MotorOverTemperature,
            state.temperature_c > self.config.max_temperature_c,
        );
        flag(
            FaultKind::MotorOverspeed,
            state.velocity_rad_s.abs() > self.config.max_motor_velocity_rad_s,
        );
        let i = leg.index();
        self.motor_last_velocity[i] = Some(state.velocity_rad_s);
        let residual = self.motor_model[i].map(|(model_ns, modelled, commanded)| {
            // The model carried forward to the feedback's time.
            let dt_s = state.t_ns.saturating_sub(model_ns) as f64 * 1e-9;
            let tau_s = self.config.motor_time_constant_ms * 1e-3;
            let slowest = modelled + (commanded - modelled) * (1.0 - (-dt_s / tau_s).exp());
            // A drive as slow as the model is at `slowest`, an instant one
            // at the command: a healthy one is between the two.
            let (lo, hi) = (slowest.min(commanded), slowest.max(commanded));
            (lo - state.velocity_rad_s)
                .max(state.velocity_rad_s - hi)
                .max(0.0)
        });
        if residual.is_some_and(|r| r > self.config.max_velocity_residual_rad_s) {
            let since = *self.residual_since_ns[i].get_or_insert(state.t_ns);
            flag(
                FaultKind::MotorDiverge,
                state.t_ns.saturating_sub(since) >= ms_to_ns(self.config.velocity_residual_ms),
            );
        } else {
            self.residual_since_ns[i] = None;
        }
        self.motor_condition[i] = condition;
        true
    }

    /// Notes the command sent to `leg`'s motor at `t_ns`: a velocity, or
    /// `None` for a release (a free motor has no expected speed). Drives the
    /// speed-loop model [`FaultKind::MotorDiverge`] is judged by.
    pub fn note_command(&mut self, leg: Leg, t_ns: TimeNs, velocity_rad_s: Option<f64>) {
        let i = leg.index();
        if self.config.motor_time_constant_ms <= 0.0 {
            return;
        }
        let tau_s = self.config.motor_time_constant_ms * 1e-3;
        self.motor_model[i] = match (velocity_rad_s, self.motor_model[i]) {
            (None, _) => {
                self.residual_since_ns[i] = None;
                None
            }
            (Some(v), Some((model_ns, modelled, commanded))) => {
                let dt_s = t_ns.saturating_sub(model_ns) as f64 * 1e-9;
                let now = modelled + (commanded - modelled) * (1.0 - (-dt_s / tau_s).exp());
                Some((t_ns, now, v))
            }
            // From a release the model starts at the measured speed.
            (Some(v), None) => Some((t_ns, self.motor_last_velocity[i].unwrap_or(0.0), v)),
        };
    }

    /// Reports that `leg`'s IMU (`imu`) or motor driver failed; the runner
    /// stops reading that device.
    pub fn report_device_error(&mut self, leg: Leg, imu: bool) {
        self.pending.insert(Fault {
            kind: if imu {
                FaultKind::ImuDeviceError
            } else {
                FaultKind::MotorDeviceError
            },
            leg: Some(leg),
        });
    }

    /// Notes a classification that arrived at `t_ns`.
    pub fn note_classification(&mut self, t_ns: TimeNs) {
        self.vision_last_ns = Some(self.vision_last_ns.map_or(t_ns, |v| v.max(t_ns)));
    }

    /// Reports a fault from outside the control law (a signal, an operator
    /// stop).
    pub fn report_external(&mut self) {
        self.pending.insert(Fault {
            kind: FaultKind::External,
            leg: None,
        });
    }

    /// Arms the supervisor if no fault was present at the latest evaluation
    /// and every IMU and motor has reported at least once; otherwise returns
    /// the faults (a device never heard from counts as timed out).
    pub fn arm(&mut self) -> Result<(), FaultSet> {
        let mut refused = self.active;
        for leg in Leg::BOTH {
            if self.imu_last_ns[leg.index()].is_none() {
                refused.insert(Fault {
                    kind: FaultKind::ImuTimeout,
                    leg: Some(leg),
                });
            }
            if self.motor_last_ns[leg.index()].is_none() {
                refused.insert(Fault {
                    kind: FaultKind::MotorTimeout,
                    leg: Some(leg),
                });
            }
        }
        if !refused.is_empty() {
            return Err(refused);
        }
        self.state = SafetyState::Active;
        self.scale = 1.0;
        self.latched = FaultSet::EMPTY;
        self.trip = None;
        self.clear_since_ns = None;
        Ok(())
    }

    /// Evaluates every check at `t_ns` and advances the ramp and the latch.
    pub fn evaluate(&mut self, t_ns: TimeNs) -> SafetyTelemetry {
        let start = *self.start_ns.get_or_insert(t_ns);
        let mut active = self
            .pending
            .union(self.motor_condition[0])
            .union(self.motor_condition[1]);
        self.pending = FaultSet::EMPTY;
        let stale = |last: Option<TimeNs>, timeout_ms: f64| {
            t_ns.saturating_sub(last.unwrap_or(start)) > ms_to_ns(timeout_ms)
        };
        for leg in Leg::BOTH {
            if stale(self.imu_last_ns[leg.index()], self.config.imu_timeout_ms) {
                active.insert(Fault {
                    kind: FaultKind::ImuTimeout,
                    leg: Some(leg),
                });
            }
            if stale(
                self.motor_last_ns[leg.index()],
                self.config.motor_timeout_ms,
            ) {
                active.insert(Fault {
                    kind: FaultKind::MotorTimeout,
                    leg: Some(leg),
                });
            }
        }
        let new = active.without(self.active);
        self.active = active;

        match self.state {
            SafetyState::Active if !active.is_empty() => {
                self.state = SafetyState::Ramping;
                self.latched = active;
                self.trip = Some((t_ns, self.scale));
            }
            SafetyState::Ramping => self.latched = self.latched.union(active),
            SafetyState::Released if self.config.auto_rearm_ms > 0.0 => {
                if active.is_empty() {
                    let since = *self.clear_since_ns.get_or_insert(t_ns);
                    if t_ns.saturating_sub(since) >= ms_to_ns(self.config.auto_rearm_ms) {
                        let _ = self.arm();
                    }
                } else {
                    self.clear_since_ns = None;
                }
            }
            _ => {}
        }
        if self.state == SafetyState::Ramping {
            let (trip_ns, scale_at_trip) = self.trip.unwrap_or((t_ns, self.scale));
            let ramp_ns = ms_to_ns(self.config.ramp_time_ms);
            let elapsed = t_ns.saturating_sub(trip_ns);
            self.scale = if elapsed >= ramp_ns {
                0.0
            } else {
                scale_at_trip * (1.0 - elapsed as f64 / ramp_ns as f64)
            };
            if self.scale <= 0.0 {
                self.scale = 0.0;
                self.state = SafetyState::Released;
            }
        }
        if matches!(self.state, SafetyState::Disarmed | SafetyState::Released) {
            self.scale = 0.0;
        }
        let vision_ok = self
            .vision_last_ns
            .is_some_and(|v| t_ns.saturating_sub(v) <= ms_to_ns(self.config.classifier_timeout_ms));
        // Standing still scales the assistance too, without a fault.
        let standing_scale = self.standing.scale(t_ns);
        SafetyTelemetry {
            state: self.state,
            scale: self.scale * standing_scale,
            active,
            new,
            latched: self.latched,
            trip_ns: self.trip.map(|(t, _)| t),
            vision_ok,
            standing: self.standing.standing(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{CalibrationStatus, MotorFault};

    /// A sample of a walking hip about `angle` (±0.2 rad at 1 Hz): a hip
    /// that stands still releases the assistance, and an angle that never
    /// changes is frozen.
    fn imu(t_ns: u64, angle: f64) -> ImuSample {
        ImuSample {
            t_ns,
            hip_flexion_rad: angle + 0.2 * (std::f64::consts::TAU * t_ns as f64 * 1e-9).sin(),
            hip_velocity_rad_s: 0.0,
            calibration: CalibrationStatus::FULL,
        }
    }

    fn motor(t_ns: u64) -> MotorState {
        MotorState {
            t_ns,
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            current_a: 0.0,
            temperature_c: 30.0,
            fault: MotorFault::NoFault,
        }
    }

    fn feed(s: &mut SafetySupervisor, t: u64) {
        for leg in Leg::BOTH {
            s.check_imu(leg, &imu(t, 0.1), t);
            s.check_motor(leg, &motor(t));
        }
    }

    #[test]
    fn a_frozen_angle_trips_after_the_frozen_time_and_a_moving_one_never() {
        let mut s = armed();
        // 10 ms samples of exactly the same angle on the left; moving on
        // the right.
        let mut tripped_at = None;
        for k in 1..200u64 {
            let t = 10_000_000 + k * 10_000_000;
            let frozen = ImuSample {
                hip_flexion_rad: 0.25,
                ..imu(t, 0.0)
            };
            s.check_imu(Leg::Left, &frozen, t);
            s.check_imu(Leg::Right, &imu(t, 0.1), t);
            for leg in Leg::BOTH {
                s.check_motor(leg, &motor(t));
            }
            let out = s.evaluate(t);
            if out.new.contains(Fault {
                kind: FaultKind::ImuFrozen,
                leg: Some(Leg::Left),
            }) {
                tripped_at.get_or_insert(t);
            }
            assert!(!out.active.contains(Fault {
                kind: FaultKind::ImuFrozen,
                leg: Some(Leg::Right),
            }));
        }
        // The same angle since the first sample at 20 ms: frozen at 1 s
        // after it.
        assert_eq!(tripped_at, Some(1_020_000_000));
        assert_eq!(FaultKind::ImuFrozen.name(), "imu-frozen");
        assert!(FaultKind::ImuFrozen.is_imu());
        // Off (0): never.
        let mut off = SafetySupervisor::new(SafetyConfig {
            imu_frozen_ms: 0.0,
            ..SafetyConfig::default()
        })
        .unwrap();
        for k in 0..300u64 {
            let t = k * 10_000_000;
            let frozen = ImuSample {
                hip_flexion_rad: 0.25,
                ..imu(t, 0.0)
            };
            assert!(off.check_imu(Leg::Left, &frozen, t));
        }
    }

    #[test]
    fn loosened_bounds_are_named_and_tightened_ones_are_not() {
        assert_eq!(SafetyConfig::default().loosened(), vec![]);
        let config = SafetyConfig {
            imu_timeout_ms: 10_000.0,
            release_bound_ms: 5_000.0,
            max_temperature_c: 60.0,
            motor_time_constant_ms: 0.0,
            ..SafetyConfig::default()
        };
        let keys: Vec<_> = config.loosened().iter().map(|b| b.key).collect();
        assert_eq!(
            keys,
            [
                "safety.imu_timeout_ms",
                "safety.release_bound_ms",
                "safety.motor_time_constant_ms"
            ]
        );
        assert_eq!(config.loosened()[0].default, 50.0);
        assert_eq!(config.loosened()[0].value, 10_000.0);
    }

    #[test]
    fn imu_timeout_ramps_then_latches() {
        let mut s = SafetySupervisor::new(SafetyConfig::default()).unwrap();
        feed(&mut s, 0);
        s.evaluate(0);
        s.arm().unwrap();
        let mut t = 0;
        for _ in 0..10 {
            t += 10_000_000;
            feed(&mut s, t);
            assert_eq!(s.evaluate(t).scale, 1.0);
        }
        // The left IMU goes silent.
        let mut trip = None;
        for _ in 0..100 {
            t += 10_000_000;
            s.check_motor(Leg::Left, &motor(t));
            s.check_motor(Leg::Right, &motor(t));
            s.check_imu(Leg::Right, &imu(t, 0.1), t);
            let out = s.evaluate(t);
            if out.state == SafetyState::Ramping && trip.is_none() {
                trip = out.trip_ns;
                assert!(out.new.contains(Fault {
                    kind: FaultKind::ImuTimeout,
                    leg: Some(Leg::Left)
                }));
            }
            if let Some(tr) = trip
                && t >= tr + 200_000_000
            {
                assert_eq!(out.scale, 0.0);
                assert_eq!(out.state, SafetyState::Released);
            }
        }
        assert!(trip.is_some());
        // The IMU comes back: still released until armed.
        t += 10_000_000;
        feed(&mut s, t);
        assert_eq!(s.evaluate(t).state, SafetyState::Released);
        s.arm().unwrap();
        t += 10_000_000;
        feed(&mut s, t);
        assert_eq!(s.evaluate(t).scale, 1.0);
    }

    #[test]
    fn arming_is_refused_while_a_fault_is_present() {
        let mut s = SafetySupervisor::new(SafetyConfig::default()).unwrap();
        feed(&mut s, 0);
        let mut hot = motor(0);
        hot.temperature_c = 95.0;
        s.check_motor(Leg::Right, &hot);
        s.evaluate(0);
        let refused = s.arm().unwrap_err();
        assert!(refused.contains(Fault {
            kind: FaultKind::MotorOverTemperature,
            leg: Some(Leg::Right)
        }));
    }

    fn armed() -> SafetySupervisor {
        let mut s = SafetySupervisor::new(SafetyConfig::default()).unwrap();
        feed(&mut s, 0);
        s.evaluate(0);
        s.arm().unwrap();
        s
    }

    #[test]
    fn calibration_lost_after_full_calibration_trips_but_never_calibrated_does_not() {
        let mut s = armed();
        let mut sample = imu(10_000_000, 0.1);
        sample.calibration = CalibrationStatus {
            system: 0,
            gyro: 1,
            accel: 0,
            mag: 0,
        };
        // Never calibrated in this run (FULL only came from the helper's
        // other leg): a right-leg sensor still calibrating is no fault.
        let mut fresh = SafetySupervisor::new(SafetyConfig::default()).unwrap();
        assert!(fresh.check_imu(Leg::Right, &sample, sample.t_ns));
        // The left sensor was fully calibrated (feed) and falls to zero.
        assert!(!s.check_imu(Leg::Left, &sample, sample.t_ns));
        s.check_imu(Leg::Right, &imu(10_000_000, 0.1), 10_000_000);
        let out = s.evaluate(10_000_000);
        assert_eq!(out.state, SafetyState::Ramping);
        assert!(out.new.contains(Fault {
            kind: FaultKind::ImuCalibrationLost,
            leg: Some(Leg::Left)
        }));
    }

    #[test]
    fn a_motor_that_does_not_follow_its_speed_loop_diverges() {
        let config = SafetyConfig::default();
        let tau_s = config.motor_time_constant_ms * 1e-3;
        // Drives that follow a 5 rad/s step as slowly as the model allows,
        // or at once; then one that runs 8 rad/s off it from 210 ms.
        for (drive, instant, offset) in [
            ("slow", false, 0.0),
            ("instant", true, 0.0),
            ("off", false, 8.0),
        ] {
            let mut s = armed();
            let mut slow = 0.0;
            let mut tripped_at = None;
            for k in 1..=60u64 {
                let t = k * 10_000_000;
                for leg in Leg::BOTH {
                    s.check_imu(leg, &imu(t, 0.1), t);
                    let mut m = motor(t);
                    let speed = if instant { 5.0 } else { slow };
                    m.velocity_rad_s = speed + if k > 20 { offset } else { 0.0 };
                    s.check_motor(leg, &m);
                }
                let out = s.evaluate(t);
                if out.new.contains(Fault {
                    kind: FaultKind::MotorDiverge,
                    leg: Some(Leg::Left),
                }) {
                    tripped_at.get_or_insert(t);
                }
                for leg in Leg::BOTH {
                    s.note_command(leg, t, Some(5.0));
                }
                slow += (5.0 - slow) * (1.0 - (-0.01 / tau_s).exp());
            }
            match (offset, tripped_at) {
                (0.0, None) => {}
                (0.0, Some(t)) => panic!("the {drive} drive, healthy, tripped at {t} ns"),
                (_, Some(t)) => {
                    // The offset starts at tick 21 (210 ms); 100 ms later it trips.
                    assert!(
                        (300_000_000..=330_000_000).contains(&t),
                        "tripped at {t} ns"
                    );
                }
                (_, None) => panic!("a diverging drive never tripped"),
            }
        }
    }

    #[test]
    fn a_device_error_trips_both_legs_and_names_the_device() {
        let mut s = armed();
        s.report_device_error(Leg::Right, false);
        feed(&mut s, 10_000_000);
        let out = s.evaluate(10_000_000);
        assert_eq!(out.state, SafetyState::Ramping);
        assert_eq!(out.new.to_string(), "motor-device-error (right)");
        let mut t = 10_000_000;
        while t < 300_000_000 {
            t += 10_000_000;
            feed(&mut s, t);
            s.evaluate(t);
        }
        assert_eq!(s.state(), SafetyState::Released);
    }

    #[test]
    fn fault_set_lists_its_members() {
        let mut f = FaultSet::EMPTY;
        f.insert(Fault {
            kind: FaultKind::MotorDrive,
            leg: Some(Leg::Right),
        });
        f.insert(Fault {
            kind: FaultKind::External,
            leg: None,
        });
        assert_eq!(f.to_string(), "motor-drive-fault (right), external");
        assert_eq!(f.iter().count(), 2);
        f.insert(Fault {
            kind: FaultKind::MotorDeviceError,
            leg: Some(Leg::Left),
        });
        f.insert(Fault {
            kind: FaultKind::ImuCalibrationLost,
            leg: Some(Leg::Right),
        });
        assert_eq!(
            f.to_string(),
            "motor-drive-fault (right), external, imu-calibration-lost (right), motor-device-error (left)"
        );
        // Bits of the kinds recorded before the later ones were added keep
        // their places (recordings store the set as a number).
        assert_eq!(f.0 & (1 << 16), 1 << 16);
    }
}
