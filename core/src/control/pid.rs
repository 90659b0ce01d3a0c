//! Position PID with a velocity output: the paper's low-level controller
//! ("the position error is converted into motor angular velocity through a PID
//! controller").
//!
//! ```text
//! u = Kp·e + Ki·∫e dt − Kd·ẏf + Kff·ṙ,   e = r − y,   clamped to ±output_limit
//! ```
//!
//! * **Derivative on measurement** (`ẏf`, the measured position's rate through
//!   a first-order filter of time constant `derivative_filter_s`), so a step of
//!   the reference never kicks the output.
//! * **Anti-windup**: the integral is clamped to `±integral_limit_rad_s` and
//!   stops integrating while the output is saturated in the error's direction
//!   (conditional integration).
//! * **Feed-forward** of the reference slope `ṙ` (the spline provides it),
//!   `Kff = 0` by default, which is the paper's plain PID.
//! * **Bumpless enable**: [`Pid::enable`] adds a transfer term that makes
//!   the first output equal the motor's measured velocity, and seeds the
//!   derivative filter with the measured position. The transfer term fades
//!   with time constant `transfer_fade_s`, handing over to the PID within a
//!   few tenths of a second. (Seeding the integral instead, the textbook
//!   transfer, makes the integral cancel the proportional and feed-forward
//!   terms of the moment of enabling, and with `Ki = 2` it then takes some
//!   ten seconds to unwind: a lasting tracking offset whenever the reference
//!   is moving when the motors are armed.)

use crate::config::{ConfigError, check_range};
use crate::types::{NS_PER_S, TimeNs};
use serde::{Deserialize, Serialize};

/// Gains and limits of the PID.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidConfig {
    /// Proportional gain, (rad/s)/rad.
    pub kp: f64,
    /// Integral gain, (rad/s)/(rad·s).
    pub ki: f64,
    /// Derivative gain, (rad/s)/(rad/s).
    pub kd: f64,
    /// Reference-slope feed-forward gain, dimensionless.
    pub kff: f64,
    /// Time constant of the derivative filter, s.
    pub derivative_filter_s: f64,
    /// Largest magnitude of the integral term, rad/s.
    pub integral_limit_rad_s: f64,
    /// Largest magnitude of the output, rad/s.
    pub output_limit_rad_s: f64,
    /// Time constant of the bumpless transfer term's fade, s (0: no
    /// transfer; the first output is the PID's own).
    pub transfer_fade_s: f64,
}

impl Default for PidConfig {
    fn default() -> Self {
        Self {
            kp: 20.0,
            ki: 2.0,
            kd: 0.1,
            kff: 0.0,
            derivative_filter_s: 0.02,
            integral_limit_rad_s: 5.0,
            output_limit_rad_s: 20.0,
            transfer_fade_s: 0.1,
        }
    }
}

impl PidConfig {
    /// Checks every field; keys are reported under `prefix` (e.g. `pid`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        check_range(&key("kp"), self.kp, 0.0, 1e4)?;
        check_range(&key("ki"), self.ki, 0.0, 1e4)?;
        check_range(&key("kd"), self.kd, 0.0, 1e3)?;
        check_range(&key("kff"), self.kff, 0.0, 2.0)?;
        check_range(
            &key("derivative_filter_s"),
            self.derivative_filter_s,
            0.0,
            10.0,
        )?;
        check_range(
            &key("integral_limit_rad_s"),
            self.integral_limit_rad_s,
            0.0,
            1e3,
        )?;
        check_range(
            &key("output_limit_rad_s"),
            self.output_limit_rad_s,
            0.0,
            1e3,
        )?;
        check_range(&key("transfer_fade_s"), self.transfer_fade_s, 0.0, 10.0)
    }
}

/// The terms of one PID update, for telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PidTerms {
    /// Position error `r − y`, rad.
    pub error_rad: f64,
    /// Proportional term, rad/s.
    pub p: f64,
    /// Integral term, rad/s.
    pub i: f64,
    /// Derivative term, rad/s.
    pub d: f64,
    /// Feed-forward term, rad/s.
    pub ff: f64,
    /// The fading bumpless-transfer term, rad/s.
    #[serde(default)]
    pub transfer: f64,
    /// Clamped output, rad/s.
    pub output_rad_s: f64,
    /// Whether the output hit its limit.
    pub saturated: bool,
}

/// The PID state, see the module doc.
#[derive(Clone, Debug)]
pub struct Pid {
    config: PidConfig,
    integral: f64,
    transfer: f64,
    rate: f64,
    previous: Option<(TimeNs, f64)>,
    enabled: bool,
}

impl Pid {
    /// A disabled PID; `config` is validated.
    pub fn new(config: PidConfig) -> Result<Self, ConfigError> {
        config.validate("pid")?;
        Ok(Self {
            config,
            integral: 0.0,
            transfer: 0.0,
            rate: 0.0,
            previous: None,
            enabled: false,
        })
    }

    /// Whether the PID is enabled.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Enables the PID bumplessly: the first output continues the motor's
    /// measured state.
    pub fn enable(
        &mut self,
        t_ns: TimeNs,
        reference: f64,
        reference_rate: f64,
        position: f64,
        velocity: f64,
    ) {
        let c = &self.config;
        let error = reference - position;
        // The transfer that makes p + d + ff + transfer equal the measured
        // velocity; the integral starts from zero.
        let transfer = velocity - c.kp * error + c.kd * velocity - c.kff * reference_rate;
        let limit = c.output_limit_rad_s;
        self.transfer = if c.transfer_fade_s > 0.0 && transfer.is_finite() {
            transfer.clamp(-limit, limit)
        } else {
            0.0
        };
        self.integral = 0.0;
        self.rate = if velocity.is_finite() { velocity } else { 0.0 };
        self.previous = position.is_finite().then_some((t_ns, position));
        self.enabled = true;
    }

    /// Disables the PID; its output is zero until [`Pid::enable`].
    pub fn disable(&mut self) {
        self.enabled = false;
        self.integral = 0.0;
        self.transfer = 0.0;
        self.previous = None;
    }

    /// One update at `t_ns` with reference `reference` (rad), its slope
    /// `reference_rate` (rad/s) and the measured position `position` (rad).
    /// Disabled, or with a non-finite input, it outputs zero and keeps its
    /// state.
    pub fn update(
        &mut self,
        t_ns: TimeNs,
        reference: f64,
        reference_rate: f64,
        position: f64,
    ) -> PidTerms {
        if !(self.enabled
            && reference.is_finite()
            && reference_rate.is_finite()
            && position.is_finite())
        {
            return PidTerms::default();
        }
        let c = &self.config;
        let dt = match self.previous {
            Some((t_prev, _)) if t_ns > t_prev => (t_ns - t_prev) as f64 / NS_PER_S,
            _ => 0.0,
        };
        let mut rate = self.rate;
        if let Some((_, y_prev)) = self.previous
            && dt > 0.0
        {
            let raw = (position - y_prev) / dt;
            let alpha = dt / (c.derivative_filter_s + dt);
            rate += alpha * (raw - rate);
        }
        let error = reference - position;
        let p = c.kp * error;
        let d = -c.kd * rate;
        let ff = c.kff * reference_rate;
        let transfer = if dt > 0.0 && c.transfer_fade_s > 0.0 {
            self.transfer * (-dt / c.transfer_fade_s).exp()
        } else {
            self.transfer
        };
        let unclamped = p + self.integral + d + ff + transfer;
        let limit = c.output_limit_rad_s;
        let pushing_out =
            (unclamped >= limit && error > 0.0) || (unclamped <= -limit && error < 0.0);
        let mut integral = self.integral;
        if dt > 0.0 && !pushing_out {
            let il = c.integral_limit_rad_s;
            integral = (integral + c.ki * error * dt).clamp(-il, il);
        }
        let total = p + integral + d + ff + transfer;
        if !(total.is_finite() && rate.is_finite()) {
            // Absurd inputs (a position of 1e308 rad) overflow the terms: keep
            // the state as it was and command nothing.
            return PidTerms::default();
        }
        self.rate = rate;
        self.integral = integral;
        self.transfer = transfer;
        if self.previous.is_none_or(|(t_prev, _)| t_ns > t_prev) {
            self.previous = Some((t_ns, position));
        }
        let output = total.clamp(-limit, limit);
        PidTerms {
            error_rad: error,
            p,
            i: self.integral,
            d,
            ff,
            transfer,
            output_rad_s: output,
            saturated: output != total,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bumpless_enable_continues_the_measured_velocity() {
        let mut pid = Pid::new(PidConfig::default()).unwrap();
        pid.enable(0, 0.10, 0.0, 0.05, 1.5);
        let out = pid.update(0, 0.10, 0.0, 0.05);
        assert!((out.output_rad_s - 1.5).abs() < 1e-9, "{out:?}");
    }

    #[test]
    fn enabling_while_the_reference_moves_hands_over_within_half_a_second() {
        // Armed at rest while the reference sweeps at -6 rad/s (kff = 1):
        // the first output is the motor's velocity, 0; the transfer then
        // fades and the integral is left with nothing to unwind.
        let mut pid = Pid::new(PidConfig {
            kff: 1.0,
            ..Default::default()
        })
        .unwrap();
        pid.enable(0, -0.1, -6.0, 0.0, 0.0);
        let first = pid.update(0, -0.1, -6.0, 0.0);
        assert!(first.output_rad_s.abs() < 1e-9, "{first:?}");
        assert!((first.transfer - 8.0).abs() < 1e-9, "{first:?}");
        // Hold a small constant error for 0.5 s.
        let mut last = first;
        for k in 1..=50u64 {
            last = pid.update(k * 10_000_000, -0.05, 0.0, 0.0);
        }
        assert!(last.transfer.abs() < 0.1, "faded: {last:?}");
        assert!(last.i.abs() < 0.1, "nothing wound up: {last:?}");
        assert!(
            last.output_rad_s < -0.9,
            "the PID acts on the error: {last:?}"
        );
    }

    #[test]
    fn integral_does_not_wind_up_in_saturation() {
        let mut pid = Pid::new(PidConfig {
            ki: 50.0,
            ..Default::default()
        })
        .unwrap();
        pid.enable(0, 0.0, 0.0, 0.0, 0.0);
        for k in 1..1000u64 {
            let out = pid.update(k * 10_000_000, 5.0, 0.0, 0.0);
            assert!(out.output_rad_s <= 20.0);
        }
        // The error reverses: the output follows at once, not after unwinding.
        let out = pid.update(10_010_000_000, -0.5, 0.0, 0.0);
        assert!(out.output_rad_s < 0.0, "{out:?}");
    }

    #[test]
    fn disabled_or_non_finite_gives_zero() {
        let mut pid = Pid::new(PidConfig::default()).unwrap();
        assert_eq!(pid.update(0, 1.0, 0.0, 0.0).output_rad_s, 0.0);
        pid.enable(0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(pid.update(1, f64::NAN, 0.0, 0.0).output_rad_s, 0.0);
    }
}
