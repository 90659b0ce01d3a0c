//! The safety supervisor (DESIGN §6): it checks every tick and takes the
//! assistance to zero on any fault.
//!
//! * **Checks.** IMU freshness, finite and plausible hip angles (range, and
//!   the jump between consecutive samples), motor feedback freshness and
//!   finiteness, the drive's own fault code, motor temperature and speed, and
//!   faults the runner reports ([`FaultKind::External`]: a device error, a
//!   signal). Classifier liveness is watched too, but losing vision is not a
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
    /// Time from a fault to zero assistance, ms.
    pub ramp_time_ms: f64,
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
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            imu_timeout_ms: 50.0,
            motor_timeout_ms: 100.0,
            classifier_timeout_ms: 1000.0,
            ramp_time_ms: 200.0,
            max_hip_angle_rad: 150f64.to_radians(),
            max_hip_jump_rad: 30f64.to_radians(),
            max_motor_velocity_rad_s: 25.0,
            max_motor_position_rad: 100.0,
            max_temperature_c: 80.0,
            auto_rearm_ms: 0.0,
        }
    }
}

impl SafetyConfig {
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
        check_range(&key("auto_rearm_ms"), self.auto_rearm_ms, 0.0, 3_600_000.0)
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
    /// Reported by the runner: a device error, a signal, an operator stop.
    External = 8,
}

impl FaultKind {
    const PER_LEG: [FaultKind; 8] = [
        FaultKind::ImuTimeout,
        FaultKind::ImuInvalid,
        FaultKind::ImuJump,
        FaultKind::MotorTimeout,
        FaultKind::MotorInvalid,
        FaultKind::MotorDrive,
        FaultKind::MotorOverTemperature,
        FaultKind::MotorOverspeed,
    ];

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
        let per_leg = FaultKind::PER_LEG.into_iter().flat_map(|kind| {
            Leg::BOTH.into_iter().map(move |leg| Fault {
                kind,
                leg: Some(leg),
            })
        });
        per_leg
            .chain(std::iter::once(Fault {
                kind: FaultKind::External,
                leg: None,
            }))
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

    /// Checks one IMU sample of `leg`; returns whether it may be used.
    pub fn check_imu(&mut self, leg: Leg, sample: &ImuSample) -> bool {
        let angle = sample.hip_flexion_rad;
        if !angle.is_finite()
            || !sample.hip_velocity_rad_s.is_finite()
            || angle.abs() > self.config.max_hip_angle_rad
        {
            self.pending.insert(Fault {
                kind: FaultKind::ImuInvalid,
                leg: Some(leg),
            });
            return false;
        }
        let previous = self.imu_last_angle[leg.index()].replace(angle);
        if previous.is_some_and(|p| (angle - p).abs() > self.config.max_hip_jump_rad) {
            self.pending.insert(Fault {
                kind: FaultKind::ImuJump,
                leg: Some(leg),
            });
            return false;
        }
        self.imu_last_ns[leg.index()] = Some(sample.t_ns);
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
        self.motor_condition[leg.index()] = condition;
        true
    }

    /// Notes a classification that arrived at `t_ns`.
    pub fn note_classification(&mut self, t_ns: TimeNs) {
        self.vision_last_ns = Some(self.vision_last_ns.map_or(t_ns, |v| v.max(t_ns)));
    }

    /// Reports a fault from outside the control law (device error, signal).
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
        SafetyTelemetry {
            state: self.state,
            scale: self.scale,
            active,
            new,
            latched: self.latched,
            trip_ns: self.trip.map(|(t, _)| t),
            vision_ok,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{CalibrationStatus, MotorFault};

    fn imu(t_ns: u64, angle: f64) -> ImuSample {
        ImuSample {
            t_ns,
            hip_flexion_rad: angle,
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
            s.check_imu(leg, &imu(t, 0.1));
            s.check_motor(leg, &motor(t));
        }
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
            s.check_imu(Leg::Right, &imu(t, 0.1));
            let out = s.evaluate(t);
            if out.state == SafetyState::Ramping && trip.is_none() {
                trip = out.trip_ns;
                assert!(out.new.contains(Fault {
                    kind: FaultKind::ImuTimeout,
                    leg: Some(Leg::Left)
                }));
            }
            if let Some(tr) = trip {
                if t >= tr + 200_000_000 {
                    assert_eq!(out.scale, 0.0);
                    assert_eq!(out.state, SafetyState::Released);
                }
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
    }
}
