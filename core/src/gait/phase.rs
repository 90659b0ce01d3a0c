//! Gait phase φ = mod(φ1′ + ψ, 2π), aligned to 0 at each step start.
//! Paper Eqs. (6)-(8).
//!
//! # Step-start detection
//!
//! The step starts at maximum hip extension, the lowest point of the hip
//! angle. Detectors on minima of the raw or estimated angle fire late or twice
//! on real gait: valleys are flat or doubled, heel strike adds bumps, and the
//! sampling jitters. Here nothing looks at the raw angle's minima:
//!
//! * The alignment target is the phase `p_min` of φ1 at which the
//!   oscillator's *learned waveform* is lowest
//!   ([`AdaptiveOscillator::waveform_minimum_phase`], which follows one dip
//!   with hysteresis when the valley is doubled). The learned waveform is a
//!   fit over about the last cycle, so `p_min` moves smoothly.
//! * With the paper's ψ the step starts when φ1 crosses `p_min`, found by
//!   following `φ1 − p_min` forward (a backward crossing is never an event);
//!   Eq. (7) then aligns φ to it.
//! * With the smoothed ψ (default) the step starts when φ itself passes 0.
//!   φ never runs backwards, so it passes 0 at most once per cycle, and φ
//!   reads 0 at every step start it detects by construction; ψ carries the
//!   alignment to `p_min`, averaged over many steps.
//!
//! Either way, a refractory period of [`PhaseConfig::refractory_fraction`] of
//! the current period 2π/ω suppresses a second event, and no step is detected
//! while the oscillator is not walking (motion amplitude below its threshold)
//! or across a sampling gap.
//!
//! # The extension fallback: every cycle gets a step start
//!
//! The vote decides once per step start, so a missed step start leaves a
//! stride without a decision. φ can miss one where the gait changes abruptly:
//! at the first stair of a flight, offset, range, shape and cadence of the
//! hip motion change within a stride, Eqs. (4)-(5) drag ω far down (to the
//! clamp, on the simulated protocol) and φ does not come round for one or
//! two strides. So an independent witness,
//! [`super::ExtensionDetector`], finds each maximum hip
//! extension on the angle itself (a peak-valley tracker with hysteresis; no
//! running mean, which lags exactly there), and confirms it once the angle
//! has risen clear of it, about a quarter cycle later. Its confirmations cut
//! the walk into cycles. A cycle that ends without a step start gets one at
//! its end: [`PhaseUpdate::fallback_step`]. On steady gait φ passes its step
//! start near the minimum, before the confirmation, so the fallback rarely
//! fires: once in all the scenarios below (in "fast"), and 15 to 19 times
//! per leg over the paper's protocol, all at stair entries. A fallback step start is late
//! and carries no information about φ1, so it does not align ψ, and φ need
//! not read 0 there.
//!
//! # The correction ψ (Eqs. 6-7)
//!
//! Eq. (6) is integrated as the pair `r' = −ω r`, `ψ' = ω r` with `r(t_s) =
//! E_ψ`, which is exactly `ψ(t) = ψ(t_s) + E_ψ (1 − e^{−ω (t − t_s)})` for
//! constant ω and stays exact tick by tick for a varying one.
//!
//! **Deviation from the paper:** Eq. (7) branches on φ1′(t_s) alone, so when
//! φ1′(t_s) dithers around π the target of ψ jumps by 2π and φ sweeps an extra
//! cycle. Here `E_ψ` is wrapped into `(−π, π]` (the same target modulo 2π, the
//! short way round), and ψ itself is wrapped into `(−π, π]` at each step start
//! (it only enters φ modulo 2π).
//!
//! Two variants, [`PsiMode`]:
//! * `Paper`: Eqs. (6)-(7) as above, each step start applying the whole
//!   correction `E_ψ`.
//! * `Smoothed` (default): a low-pass on the correction. ψ follows the
//!   alignment target `−p_min` (so that φ reads 0 where φ1 reaches the learned
//!   waveform's minimum, which is where a step start is detected and where
//!   Eq. 7 would put it) continuously, through a first-order filter whose time
//!   constant grows with the walking time (a quarter of it) up to
//!   [`PhaseConfig::psi_time_constant_s`]: nearly a running mean while the
//!   oscillator locks, a slow low-pass after. The learned waveform's minimum
//!   scatters with every cycle's shape; the paper's ψ passes that scatter,
//!   sampled once per step, straight into φ.
//!
//! **φ never runs backwards.** Noise on a small, slow hip swing can push the
//! coupling of Eq. (4) past ω for a sample, and a negative ψ correction can
//! outrun φ1; either would turn the motor reference around mid-swing. So when
//! `mod(φ1′ + ψ, 2π)` falls behind the previous φ (by less than π), φ holds
//! until it catches up. On clean steady gait it does not bind; on noisy gait
//! it removes backward flicker of a sample or two.
//!
//! On the synthetic gait of `core/tests/phase_tracking.rs` (irregular 100 Hz
//! sampling with dropouts, doubled valleys, heel-strike bumps, 4-7 % cycle
//! scatter, stops and starts) the smoothed ψ tracks the event-based phase
//! better than the paper's in every scenario, so it is the default. RMS error
//! of φ over the whole file after removing one constant offset, rad (3 % of
//! the cycle is 0.188 rad; "plain AO" is a published-style oscillator's φ1,
//! forward Euler, no guards):
//!
//! | scenario          | plain AO | paper ψ | smoothed ψ | smoothed, after 10 s |
//! |-------------------|---------:|--------:|-----------:|---------------------:|
//! | treadmill 0.95 Hz |    0.247 |   0.215 |      0.152 |                0.089 |
//! | slow 0.6 Hz       |    0.238 |   0.296 |      0.207 |                0.119 |
//! | fast 1.3 Hz       |    0.598 |   0.257 |      0.223 |                0.082 |
//! | stop-go           |    1.010 |   0.306 |      0.211 |                0.187 |
//! | standing start    |    0.264 |   0.251 |      0.168 |                0.120 |
//! | 50 Hz sampling    |    0.327 |   0.200 |      0.157 |                0.089 |
//! | 200 Hz sampling   |    0.428 |   0.214 |      0.151 |                0.089 |
//! | rough             |    0.420 |   0.276 |      0.200 |                0.162 |

use crate::angle::{wrap_pi, wrap_two_pi};
use crate::config::{ConfigError, check_range};
use crate::gait::extension::ExtensionDetector;
use crate::gait::oscillator::{AdaptiveOscillator, OscillatorUpdate};
use crate::types::{NS_PER_S, TimeNs};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::fmt;
use std::str::FromStr;

/// Interval between two searches of the learned waveform's minimum with
/// the smoothed ψ, ns.
const WAVEFORM_SEARCH_INTERVAL_NS: u64 = 40_000_000;

/// While the smoothed ψ warms up, its time constant is this fraction of the
/// time walked so far: a mean over the latest three quarters of the walk,
/// which forgets the first second of locking quickly.
const PSI_WARMUP_FRACTION: f64 = 0.25;

/// How ψ follows the step-start error, see the module doc.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PsiMode {
    /// The paper's Eqs. (6)-(7), with `E_ψ` wrapped into `(−π, π]`.
    Paper,
    /// A low-pass on the correction, see the module doc.
    Smoothed,
}

impl FromStr for PsiMode {
    type Err = crate::types::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(PsiMode::Paper),
            "smoothed" => Ok(PsiMode::Smoothed),
            other => Err(crate::types::UnknownName::new(
                "psi variant",
                other,
                "paper or smoothed",
            )),
        }
    }
}

impl fmt::Display for PsiMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PsiMode::Paper => "paper",
            PsiMode::Smoothed => "smoothed",
        })
    }
}

/// Settings of step detection and of ψ.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhaseConfig {
    /// Which ψ.
    pub psi: PsiMode,
    /// Longest time constant of the smoothed ψ, s.
    pub psi_time_constant_s: f64,
    /// Shortest time between two step starts, as a fraction of 2π/ω.
    pub refractory_fraction: f64,
}

impl Default for PhaseConfig {
    fn default() -> Self {
        Self {
            psi: PsiMode::Smoothed,
            psi_time_constant_s: 10.0,
            refractory_fraction: 0.6,
        }
    }
}

impl PhaseConfig {
    /// Checks every field; keys are reported under `prefix` (e.g. `phase`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            &format!("{prefix}.psi_time_constant_s"),
            self.psi_time_constant_s,
            0.01,
            600.0,
        )?;
        check_range(
            &format!("{prefix}.refractory_fraction"),
            self.refractory_fraction,
            0.0,
            0.95,
        )?;
        Ok(())
    }
}

/// The phase after one oscillator update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseUpdate {
    /// φ1′ = mod(φ1, 2π), rad.
    pub phase1: f64,
    /// ψ, rad.
    pub psi: f64,
    /// φ = mod(φ1′ + ψ, 2π), Eq. (8), rad.
    pub phase: f64,
    /// Whether a step started at this sample.
    pub step_start: bool,
    /// Whether that step start came from the extension fallback (a hip
    /// cycle in which φ never passed its step start), not from φ.
    pub fallback_step: bool,
    /// The phase of φ1 at which the learned waveform is lowest, rad.
    pub waveform_minimum: f64,
}

/// Step detection and the correction ψ of one leg.
#[derive(Clone, Debug)]
pub struct PhaseEstimator {
    config: PhaseConfig,
    /// φ1 − p_min, followed forward, in `[0, 2π)`; `None` before the first update.
    since_minimum: Option<f64>,
    /// When the learned waveform's minimum is searched again (smoothed ψ).
    waveform_due_ns: Option<TimeNs>,
    /// Whether no update has happened yet.
    first_update: bool,
    waveform_minimum: f64,
    last_step_ns: Option<TimeNs>,
    psi: f64,
    psi_remaining: f64,
    phase: f64,
    phase1: f64,
    steps: u64,
    /// Time spent walking, s (the running mean's window of the smoothed ψ).
    walking_s: f64,
    /// The independent witness of maximum hip extension.
    extension: ExtensionDetector,
    /// Whether a confirmed maximum extension opened the current cycle.
    cycle_open: bool,
    /// Whether a step started since that confirmation.
    stepped_in_cycle: bool,
}

impl PhaseEstimator {
    /// A fresh estimator; `config` is validated.
    pub fn new(config: PhaseConfig) -> Result<Self, ConfigError> {
        config.validate("phase")?;
        Ok(Self::fresh(config))
    }

    fn fresh(config: PhaseConfig) -> Self {
        Self {
            config,
            since_minimum: None,
            first_update: true,
            waveform_due_ns: None,
            waveform_minimum: 0.0,
            last_step_ns: None,
            psi: 0.0,
            psi_remaining: 0.0,
            phase: 0.0,
            phase1: 0.0,
            steps: 0,
            walking_s: 0.0,
            extension: ExtensionDetector::new(),
            cycle_open: false,
            stepped_in_cycle: false,
        }
    }

    /// Forgets the alignment; the next update starts afresh.
    pub fn reset(&mut self) {
        *self = Self::fresh(self.config);
    }

    /// The latest φ, rad.
    pub fn phase(&self) -> f64 {
        self.phase
    }

    /// The latest ψ, rad.
    pub fn psi(&self) -> f64 {
        self.psi
    }

    /// Step starts detected so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Time of the latest step start.
    pub fn last_step_ns(&self) -> Option<TimeNs> {
        self.last_step_ns
    }

    /// Advances the phase after `oscillator` took the sample at `t_ns`, whose
    /// result was `update`.
    pub fn update(
        &mut self,
        t_ns: TimeNs,
        update: &OscillatorUpdate,
        oscillator: &AdaptiveOscillator,
    ) -> PhaseUpdate {
        // The smoothed ψ filters p_min over seconds, so a fresh p_min every
        // 40 ms is plenty; the paper's detection follows φ1 − p_min sample by
        // sample.
        let due = self.config.psi == PsiMode::Paper
            || self.since_minimum.is_none()
            || self.waveform_due_ns.is_none_or(|due| t_ns >= due);
        let p_min = if due {
            self.waveform_due_ns = Some(t_ns.saturating_add(WAVEFORM_SEARCH_INTERVAL_NS));
            oscillator.waveform_minimum_phase(self.since_minimum.map(|_| self.waveform_minimum))
        } else {
            self.waveform_minimum
        };
        let phase1 = update.phase1;

        let walking = !update.gap && oscillator.is_walking();
        match self.config.psi {
            PsiMode::Paper => {
                // Eq. (6): ψ' = ω r, r' = −ω r over this interval.
                let decay = (-update.omega * update.dt_s).exp();
                self.psi += self.psi_remaining * (1.0 - decay);
                self.psi_remaining *= decay;
            }
            PsiMode::Smoothed if self.since_minimum.is_none() => self.psi = wrap_pi(-p_min),
            PsiMode::Smoothed if walking => {
                self.walking_s += update.dt_s;
                let tau = (PSI_WARMUP_FRACTION * self.walking_s)
                    .clamp(update.dt_s, self.config.psi_time_constant_s);
                let weight = 1.0 - (-update.dt_s / tau).exp();
                self.psi = wrap_pi(self.psi + weight * wrap_pi(-p_min - self.psi));
            }
            PsiMode::Smoothed => {}
        }

        let mut crossed = false;
        let since = match self.since_minimum {
            None => wrap_two_pi(phase1 - p_min),
            Some(previous) => {
                let moved =
                    previous + update.phase1_advance - wrap_pi(p_min - self.waveform_minimum);
                crossed = moved >= TAU;
                wrap_two_pi(moved)
            }
        };
        self.since_minimum = Some(since);
        self.waveform_minimum = p_min;

        // Eq. (8), then held rather than moved backwards (see the module doc).
        self.phase1 = phase1;
        let previous_phase = self.phase;
        let raw = wrap_two_pi(phase1 + self.psi);
        let first = self.first_update;
        self.first_update = false;
        if raw.is_finite() && (first || wrap_pi(raw - self.phase) > 0.0) {
            self.phase = raw;
        }
        let phase_wrapped = !first && self.phase < previous_phase;

        let refractory_ns = self.config.refractory_fraction * TAU / update.omega * NS_PER_S;
        let rested = self
            .last_step_ns
            .is_none_or(|t| (t_ns.saturating_sub(t) as f64) >= refractory_ns);
        let event = match self.config.psi {
            PsiMode::Paper => crossed,
            PsiMode::Smoothed => phase_wrapped,
        };
        let mut step_start = event && rested && walking;
        // The fallback: a cycle of the hip angle (one confirmed maximum
        // extension to the next) in which φ never passed its step start.
        let extension = if walking {
            self.extension.update(
                t_ns,
                update.theta_hat + update.error,
                update.motion_amplitude,
            )
        } else {
            self.extension.reset();
            self.cycle_open = false;
            None
        };
        let mut fallback = false;
        if extension.is_some() {
            fallback = !step_start && self.cycle_open && !self.stepped_in_cycle;
            step_start |= fallback;
            self.cycle_open = true;
            self.stepped_in_cycle = false;
        } else if step_start {
            self.stepped_in_cycle = true;
        }
        if step_start {
            self.steps += 1;
            self.last_step_ns = Some(t_ns);
            // A fallback step start is late (the minimum is confirmed a
            // quarter cycle after it) and says nothing about φ1 there, so it
            // does not align ψ.
            if self.config.psi == PsiMode::Paper && !fallback {
                self.psi = wrap_pi(self.psi);
                // Eq. (7), wrapped into (−π, π] (see the module doc).
                let error = if phase1 < PI {
                    -phase1 - self.psi
                } else {
                    TAU - phase1 - self.psi
                };
                self.psi_remaining = wrap_pi(error);
            }
        }

        PhaseUpdate {
            phase1,
            psi: self.psi,
            phase: self.phase,
            step_start,
            fallback_step: fallback,
            waveform_minimum: p_min,
        }
    }
}
