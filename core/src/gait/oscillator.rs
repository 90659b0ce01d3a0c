//! Adaptive oscillators: the hip angle as an offset plus harmonics whose
//! amplitudes, phases and common frequency are learned on line.
//! Paper Eqs. (1)-(5):
//!
//! ```text
//! θ̂ = α0 + Σn αn sin φn                       (1)
//! α0' = η F                                   (2)      F = θ − θ̂
//! αn' = η F sin φn                            (3)
//! φn' = n ω + νφ F / Σαn · cos φn             (4)
//! ω'  = νω F / Σαn · cos φ1                   (5)
//! ```
//!
//! # Choices, and why
//!
//! * **Normaliser.** `Σαn` runs over the harmonics `n ≥ 1` only, never the
//!   offset α0: with α0 in it, a large standing offset (a hip flexed by 40°)
//!   shrinks the coupling and stalls locking. The sum takes `|αn|` (an
//!   amplitude can pass through zero on its way to the other sign) and is
//!   floored at [`OscillatorConfig::normaliser_floor_rad`], so that sensor
//!   noise during a stop cannot blow `F/Σαn` up.
//! * **Integration.** Classic RK4 over the interval between two samples, with
//!   the hip angle interpolated linearly between them (first-order hold, still
//!   causal: both ends are known when the later sample arrives), in sub-steps
//!   of at most [`OscillatorConfig::max_step_s`]. Forward Euler at 100 Hz locks
//!   noticeably slower than the continuous system; RK4 at 10 ms is within a
//!   fraction of a percent of the 1 kHz solution, for four derivative
//!   evaluations.
//! * **Irregular sampling and gaps.** The real time between samples is used.
//!   Across a gap longer than [`OscillatorConfig::max_gap_s`] there is nothing
//!   to learn from: the phases run on at the learned frequency and nothing
//!   adapts.
//! * **Guards.** When the amplitude of the hip motion falls below
//!   [`OscillatorConfig::amplitude_threshold_rad`] (the wearer stands still),
//!   frequency adaptation freezes so ω keeps the last gait frequency for the
//!   restart; amplitudes and phases keep adapting, otherwise the oscillator
//!   could never re-lock. The motion amplitude is `√2·RMS(θ − θ̄)`, with θ̄ and
//!   the RMS both exponential means over [`OscillatorConfig::motion_window_s`],
//!   measured on the signal, not on the learned `αn`: standing still, the phase
//!   coupling of Eq. (4) stalls φn, and the stalled harmonics then explain part
//!   of the constant angle and barely decay, so they are no evidence of
//!   walking. That window needs a second or two to see a stop, and meanwhile
//!   ω follows the slowing, stalling φ1 down (Eqs. 4-5 have no notion of
//!   "no signal"). So ω is sampled every 0.25 s into a short inline history,
//!   and when the stop is recognised ω is put back to its value `5 ×
//!   motion_window_s` earlier, before the stop began (the window takes
//!   `2·motion_window_s·ln(A/threshold)` to fall from an amplitude A to the
//!   threshold, under `5·motion_window_s` for A up to 12 × the threshold). ω
//!   is clamped to a plausible gait range.
//! * **Start-up.** Locking from a poor initial ω is slow, and an empty model
//!   (all αn zero) drags ω far off in its first transient. So ω holds still
//!   for [`OscillatorConfig::frequency_hold_s`] after walking starts, and for
//!   the first three cycles of the first walk the period between upward
//!   crossings of `θ − θ̄` (with hysteresis) is measured and, when ω is more
//!   than 5 % off, ω is set to it and φ1 to 0 (an upward crossing of the mean
//!   is where the fundamental's phase is 0), the harmonics rotated with it;
//!   Eqs. (4)-(5) then only refine. After a stop, ω comes back from the
//!   history instead.
//! * **Lost lock.** An abrupt change of gait (a stair flight ends: offset,
//!   range and cadence change within a stride) can drag ω far off, even onto
//!   a subharmonic, faster than Eqs. (4)-(5) bring it back. The same period
//!   measurement keeps watching: when two consecutive periods agree within
//!   15 % and ω is more than 25 % off their mean, ω and φ1 are reset as at
//!   start-up (`watch_period`).
//! * **Rejection.** A non-finite angle, or a sample not later than the
//!   previous one, is rejected and leaves the state untouched.

use crate::angle::wrap_two_pi;
use crate::config::{ConfigError, check, check_positive, check_range};
use crate::types::{NS_PER_S, TimeNs};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::sync::OnceLock;

/// Largest number of harmonics an oscillator can carry (state is inline, so
/// updating never allocates).
pub const MAX_HARMONICS: usize = 8;

/// Points on the grid that searches the learned waveform for its minimum.
const WAVEFORM_GRID: usize = 64;

/// Cycles after walking starts during which ω is checked against the
/// measured period.
const STARTUP_PERIODS: u32 = 3;

/// A dip of the learned waveform must be lower than the followed one by this
/// fraction of the waveform's range before the minimum moves to it.
const DIP_HYSTERESIS: f64 = 0.1;

/// Interval between two entries of the ω history, ns.
const OMEGA_HISTORY_INTERVAL_NS: u64 = 250_000_000;
/// Entries of the ω history.
const OMEGA_HISTORY_LEN: usize = 16;
/// Span of the ω history, s.
const OMEGA_HISTORY_S: f64 = OMEGA_HISTORY_LEN as f64 * OMEGA_HISTORY_INTERVAL_NS as f64 / NS_PER_S;

/// Gains and guards of the adaptive oscillators.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OscillatorConfig {
    /// Number of harmonics `n = 1..=harmonics` besides the offset (paper: 3).
    pub harmonics: usize,
    /// Amplitude learning gain η, 1/s (paper: 5).
    pub eta: f64,
    /// Phase coupling gain νφ, 1/s (paper: 20).
    pub nu_phi: f64,
    /// Frequency learning gain νω, 1/s² (paper: 20).
    pub nu_omega: f64,
    /// Frequency at start-up, rad/s.
    pub omega_init_rad_s: f64,
    /// Lowest plausible gait frequency, rad/s (ω is clamped).
    pub omega_min_rad_s: f64,
    /// Highest plausible gait frequency, rad/s (ω is clamped).
    pub omega_max_rad_s: f64,
    /// Below this amplitude of the hip motion, rad, frequency adaptation
    /// freezes and no step is detected.
    pub amplitude_threshold_rad: f64,
    /// Time constant of the window the motion amplitude is measured over, s.
    pub motion_window_s: f64,
    /// ω holds still this long after walking starts, s, while the first
    /// amplitudes and phases form (the transient of an empty model otherwise
    /// drags ω far off).
    pub frequency_hold_s: f64,

    /// Floor of the normaliser `Σ|αn|`, rad.
    pub normaliser_floor_rad: f64,
    /// Longest RK4 sub-step, s.
    pub max_step_s: f64,
    /// Longest interval between samples that is still integrated, s.
    pub max_gap_s: f64,
}

impl Default for OscillatorConfig {
    fn default() -> Self {
        Self {
            harmonics: 3,
            eta: 5.0,
            nu_phi: 20.0,
            nu_omega: 20.0,
            omega_init_rad_s: TAU * 0.9,
            omega_min_rad_s: TAU * 0.25,
            omega_max_rad_s: TAU * 2.5,
            amplitude_threshold_rad: 4f64.to_radians(),
            motion_window_s: 0.6,
            frequency_hold_s: 0.3,

            normaliser_floor_rad: 2f64.to_radians(),
            max_step_s: 0.01,
            max_gap_s: 0.5,
        }
    }
}

impl OscillatorConfig {
    /// Checks every field; keys are reported under `prefix` (e.g. `oscillator`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        check(
            &key("harmonics"),
            (1..=MAX_HARMONICS).contains(&self.harmonics),
            &format!("an integer in 1..={MAX_HARMONICS}"),
            self.harmonics,
        )?;
        check_range(&key("eta"), self.eta, 0.0, 1e3)?;
        check_range(&key("nu_phi"), self.nu_phi, 0.0, 1e3)?;
        check_range(&key("nu_omega"), self.nu_omega, 0.0, 1e3)?;
        check_positive(&key("omega_min_rad_s"), self.omega_min_rad_s)?;
        check_range(
            &key("omega_max_rad_s"),
            self.omega_max_rad_s,
            self.omega_min_rad_s,
            1e3,
        )?;
        check_range(
            &key("omega_init_rad_s"),
            self.omega_init_rad_s,
            self.omega_min_rad_s,
            self.omega_max_rad_s,
        )?;
        check_range(
            &key("amplitude_threshold_rad"),
            self.amplitude_threshold_rad,
            0.0,
            10.0,
        )?;
        check_range(
            &key("motion_window_s"),
            self.motion_window_s,
            0.01,
            OMEGA_HISTORY_S / 5.0,
        )?;
        check_range(&key("frequency_hold_s"), self.frequency_hold_s, 0.0, 60.0)?;
        check_positive(&key("normaliser_floor_rad"), self.normaliser_floor_rad)?;
        check_range(&key("max_step_s"), self.max_step_s, 1e-5, 0.1)?;
        check_range(&key("max_gap_s"), self.max_gap_s, self.max_step_s, 60.0)?;
        Ok(())
    }
}

/// The learned quantities. Harmonic `n` is at index `n - 1`; entries past
/// `harmonics` stay zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OscillatorState {
    /// Offset α0, rad.
    pub alpha0: f64,
    /// Amplitudes αn, rad.
    pub alpha: [f64; MAX_HARMONICS],
    /// Phases φn, rad, kept in `[0, 2π)` between updates.
    pub phi: [f64; MAX_HARMONICS],
    /// Fundamental frequency ω, rad/s.
    pub omega: f64,
}

/// Why a sample was not used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SampleRejected {
    /// The angle was NaN or infinite.
    #[error("hip angle is not finite")]
    NonFinite,
    /// The sample's time was not after the previous sample's.
    #[error("sample time is not after the previous sample")]
    NotAfterPrevious,
}

/// What one accepted sample did to the oscillator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OscillatorUpdate {
    /// θ̂ after the update, Eq. (1), rad.
    pub theta_hat: f64,
    /// F = θ − θ̂ after the update, rad.
    pub error: f64,
    /// ω after the update, rad/s.
    pub omega: f64,
    /// φ1' = mod(φ1, 2π) after the update, rad.
    pub phase1: f64,
    /// How far φ1 moved during this update (unwrapped), rad.
    pub phase1_advance: f64,
    /// Time since the previous sample, s (0 for the first).
    pub dt_s: f64,
    /// Whether ω was adapting (the motion amplitude is above threshold).
    pub adapting_frequency: bool,
    /// Amplitude of the hip motion, `√2·RMS(θ − θ̄)`, rad.
    pub motion_amplitude: f64,
    /// Whether the interval was a gap that was run through without learning.
    pub gap: bool,
}

/// Adaptive oscillators of one leg, Eqs. (1)-(5).
#[derive(Clone, Debug)]
pub struct AdaptiveOscillator {
    config: OscillatorConfig,
    state: OscillatorState,
    previous: Option<(TimeNs, f64)>,
    /// Exponentially windowed mean θ̄ of θ, rad.
    motion_mean: f64,
    /// Exponentially windowed mean of `(θ − θ̄)²`, rad².
    motion_mean_square: f64,
    /// ω every 0.25 s (ring buffer), newest at `omega_history_next - 1`.
    omega_history: [f64; OMEGA_HISTORY_LEN],
    omega_history_next: usize,
    omega_history_due_ns: TimeNs,
    /// Start-up period measurement: whether θ − θ̄ went below the lower
    /// hysteresis level since the last upward crossing.
    crossing_armed: bool,
    /// Time of the latest upward crossing of θ − θ̄.
    last_upcrossing_ns: Option<TimeNs>,
    /// Periods measured since walking started.
    startup_periods: u32,
    /// The latest measured period, s.
    last_period_s: Option<f64>,
    /// Time walked since the latest start, s.
    walking_s: f64,
    /// The search grid's tables (shared, immutable).
    grid: &'static WaveformGrid,
}

/// `sin(n·p_k)` and `cos(n·p_k)` on the search grid `p_k = 2πk/64`, per
/// harmonic `n` (index `n − 1`).
#[derive(Debug)]
struct WaveformGrid {
    sin: [[f64; WAVEFORM_GRID]; MAX_HARMONICS],
    cos: [[f64; WAVEFORM_GRID]; MAX_HARMONICS],
}

/// The grid tables, computed once per process (the first oscillator built
/// computes them; reading them later is one atomic load).
fn waveform_grid() -> &'static WaveformGrid {
    static GRID: OnceLock<WaveformGrid> = OnceLock::new();
    GRID.get_or_init(|| {
        let mut grid = WaveformGrid {
            sin: [[0.0; WAVEFORM_GRID]; MAX_HARMONICS],
            cos: [[0.0; WAVEFORM_GRID]; MAX_HARMONICS],
        };
        for n in 0..MAX_HARMONICS {
            for k in 0..WAVEFORM_GRID {
                let angle = TAU * ((n + 1) * k) as f64 / WAVEFORM_GRID as f64;
                (grid.sin[n][k], grid.cos[n][k]) = angle.sin_cos();
            }
        }
        grid
    })
}

impl AdaptiveOscillator {
    /// A fresh oscillator; `config` is validated.
    pub fn new(config: OscillatorConfig) -> Result<Self, ConfigError> {
        config.validate("oscillator")?;
        Ok(Self {
            config,
            state: Self::initial_state(&config, 0.0),
            previous: None,
            motion_mean: 0.0,
            motion_mean_square: 0.0,
            omega_history: [config.omega_init_rad_s; OMEGA_HISTORY_LEN],
            omega_history_next: 0,
            omega_history_due_ns: 0,
            crossing_armed: false,
            last_upcrossing_ns: None,
            startup_periods: 0,
            last_period_s: None,
            walking_s: 0.0,
            grid: waveform_grid(),
        })
    }

    fn initial_state(config: &OscillatorConfig, theta: f64) -> OscillatorState {
        OscillatorState {
            alpha0: theta,
            alpha: [0.0; MAX_HARMONICS],
            phi: [0.0; MAX_HARMONICS],
            omega: config.omega_init_rad_s,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &OscillatorConfig {
        &self.config
    }

    /// The learned state.
    pub fn state(&self) -> &OscillatorState {
        &self.state
    }

    /// Forgets everything learned; the next sample starts afresh.
    pub fn reset(&mut self) {
        self.state = Self::initial_state(&self.config, 0.0);
        self.previous = None;
        self.motion_mean = 0.0;
        self.motion_mean_square = 0.0;
        self.omega_history = [self.config.omega_init_rad_s; OMEGA_HISTORY_LEN];
        self.omega_history_next = 0;
        self.omega_history_due_ns = 0;
        self.crossing_armed = false;
        self.last_upcrossing_ns = None;
        self.startup_periods = 0;
        self.last_period_s = None;
        self.walking_s = 0.0;
    }

    /// Amplitude of the hip motion, `√2·RMS(θ − θ̄)` over the motion window, rad.
    pub fn motion_amplitude(&self) -> f64 {
        (2.0 * self.motion_mean_square).sqrt()
    }

    /// Whether the hip moves enough to be walking (motion amplitude above
    /// [`OscillatorConfig::amplitude_threshold_rad`]).
    pub fn is_walking(&self) -> bool {
        self.motion_amplitude() >= self.config.amplitude_threshold_rad
    }

    /// Whether ω adapts: walking, for at least
    /// [`OscillatorConfig::frequency_hold_s`] since the latest start.
    pub fn adapts_frequency(&self) -> bool {
        self.is_walking() && self.walking_s >= self.config.frequency_hold_s
    }

    /// θ̂ of the current state, Eq. (1), rad.
    pub fn estimate(&self) -> f64 {
        estimate(&self.state, self.config.harmonics)
    }

    /// Takes one sample of the hip angle `theta_rad` acquired at `t_ns`.
    ///
    /// The first sample starts the offset at `theta_rad`. A non-finite angle or
    /// a time not after the previous sample is rejected and changes nothing.
    pub fn update(
        &mut self,
        t_ns: TimeNs,
        theta_rad: f64,
    ) -> Result<OscillatorUpdate, SampleRejected> {
        if !theta_rad.is_finite() {
            return Err(SampleRejected::NonFinite);
        }
        let Some((t_prev, theta_prev)) = self.previous else {
            self.state = Self::initial_state(&self.config, theta_rad);
            self.previous = Some((t_ns, theta_rad));
            self.motion_mean = theta_rad;
            self.motion_mean_square = 0.0;
            self.omega_history_due_ns = t_ns;
            return Ok(self.report(theta_rad, 0.0, 0.0, false));
        };
        if t_ns <= t_prev {
            return Err(SampleRejected::NotAfterPrevious);
        }
        let dt = (t_ns - t_prev) as f64 / NS_PER_S;
        let phi1_before = self.state.phi[0];
        let gap = dt > self.config.max_gap_s;
        if gap {
            for n in 0..self.config.harmonics {
                self.state.phi[n] += (n + 1) as f64 * self.state.omega * dt;
            }
        } else {
            // ceil(dt / max_step) sub-steps; dt <= max_gap, so this is bounded.
            let steps = (dt / self.config.max_step_s).ceil().max(1.0) as usize;
            let h = dt / steps as f64;
            for k in 0..steps {
                let a = theta_prev + (theta_rad - theta_prev) * (k as f64 / steps as f64);
                let b = theta_prev + (theta_rad - theta_prev) * ((k + 1) as f64 / steps as f64);
                self.rk4_step(h, a, b);
            }
        }
        let advance = self.state.phi[0] - phi1_before;
        let was_walking = self.is_walking();
        let weight = 1.0 - (-dt / self.config.motion_window_s).exp();
        self.motion_mean += weight * (theta_rad - self.motion_mean);
        let deviation = theta_rad - self.motion_mean;
        self.motion_mean_square += weight * (deviation * deviation - self.motion_mean_square);
        if was_walking && !self.is_walking() {
            self.state.omega = self.omega_before_stop();
        }
        if !gap {
            self.watch_period(t_ns, deviation);
        }
        self.walking_s = if self.is_walking() {
            self.walking_s + dt
        } else {
            0.0
        };
        // At most `OMEGA_HISTORY_LEN + 2` entries per sample: the first jumps
        // the due time to within the history of `t_ns`, the rest step it past
        // `t_ns`. The bound also ends the loop where the due time saturates
        // (a sample stamped near `u64::MAX`), which `t_ns >= due` alone never
        // would.
        for _ in 0..OMEGA_HISTORY_LEN + 2 {
            if t_ns < self.omega_history_due_ns {
                break;
            }
            self.omega_history[self.omega_history_next] = self.state.omega;
            self.omega_history_next = (self.omega_history_next + 1) % OMEGA_HISTORY_LEN;
            self.omega_history_due_ns = self
                .omega_history_due_ns
                .saturating_add(OMEGA_HISTORY_INTERVAL_NS)
                .max(t_ns.saturating_sub(OMEGA_HISTORY_INTERVAL_NS * OMEGA_HISTORY_LEN as u64));
        }
        for n in 0..self.config.harmonics {
            self.state.phi[n] = wrap_two_pi(self.state.phi[n]);
        }
        self.sanitize();
        self.previous = Some((t_ns, theta_rad));
        Ok(self.report(theta_rad, advance, dt, gap))
    }

    /// Phase of the fundamental, `p ∈ [0, 2π)`, at which the learned waveform
    /// is lowest: the waveform `α0 + Σ αn sin(n·p + φn − n·φ1)` is θ̂ as a
    /// function of where φ1 is in its cycle. Searched on a 64-point grid
    /// (tabulated `sin(n·p)`, `cos(n·p)`: no trigonometry inside the loop),
    /// refined by a parabola through the lowest point and its neighbours.
    ///
    /// With `previous`, the last answer, the search has hysteresis: it follows
    /// the dip that `previous` lies in, and moves to another only when that one
    /// is lower by more than a tenth of the waveform's range. A doubled valley
    /// has two dips of nearly equal depth; without hysteresis the answer flips
    /// between them from cycle to cycle.
    pub fn waveform_minimum_phase(&self, previous: Option<f64>) -> f64 {
        let harmonics = self.config.harmonics;
        let s = &self.state;
        // αn·sin(δn + n·p) = αn·cos δn · sin(n·p) + αn·sin δn · cos(n·p).
        let mut values = [0.0; WAVEFORM_GRID];
        for n in 0..harmonics {
            let delta = s.phi[n] - (n + 1) as f64 * s.phi[0];
            let (sin, cos) = delta.sin_cos();
            let (b, a) = (s.alpha[n] * cos, s.alpha[n] * sin);
            let (grid_sin, grid_cos) = (&self.grid.sin[n], &self.grid.cos[n]);
            for k in 0..WAVEFORM_GRID {
                values[k] += b * grid_sin[k] + a * grid_cos[k];
            }
        }
        let (mut k_min, mut k_max) = (0, 0);
        for k in 1..WAVEFORM_GRID {
            if values[k] < values[k_min] {
                k_min = k;
            }
            if values[k] > values[k_max] {
                k_max = k;
            }
        }
        if let Some(previous) = previous.filter(|p| p.is_finite()) {
            // Walk downhill from the previous answer to the bottom of its dip.
            let mut k = (wrap_two_pi(previous) * WAVEFORM_GRID as f64 / TAU).round() as usize
                % WAVEFORM_GRID;
            for _ in 0..WAVEFORM_GRID {
                let left = (k + WAVEFORM_GRID - 1) % WAVEFORM_GRID;
                let right = (k + 1) % WAVEFORM_GRID;
                let lower = if values[left] < values[right] {
                    left
                } else {
                    right
                };
                if values[lower] >= values[k] {
                    break;
                }
                k = lower;
            }
            let margin = DIP_HYSTERESIS * (values[k_max] - values[k_min]);
            if values[k] <= values[k_min] + margin {
                k_min = k;
            }
        }
        let before = values[(k_min + WAVEFORM_GRID - 1) % WAVEFORM_GRID];
        let after = values[(k_min + 1) % WAVEFORM_GRID];
        let curvature = before - 2.0 * values[k_min] + after;
        let offset = if curvature > 0.0 {
            (0.5 * (before - after) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        wrap_two_pi((k_min as f64 + offset) * TAU / WAVEFORM_GRID as f64)
    }

    /// The period watchdog: the period between two upward crossings of
    /// `θ − θ̄` (with a hysteresis of 30 % of the motion amplitude, so
    /// heel-strike bumps and doubled valleys do not count) is measured all
    /// along the walk.
    ///
    /// * Start-up, the first [`STARTUP_PERIODS`] periods of the first walk:
    ///   if ω is more than 5 % off the measured period, ω is set to it.
    /// * After that, a lost lock: if two consecutive periods agree within
    ///   15 % and ω is more than 25 % off their mean, ω is set to it. An
    ///   abrupt change of gait (a stair flight ending: offset, range and
    ///   cadence change within a stride) can drag ω far off faster than
    ///   Eqs. (4)-(5) bring it back.
    ///
    /// When ω is set, φ1 is set to 0 (an upward crossing of the mean is where
    /// the fundamental's phase is 0) with the harmonics rotated along, so the
    /// new lock starts aligned. After a stop, ω comes back from the history
    /// instead, and the next walk is not a start-up.
    fn watch_period(&mut self, t_ns: TimeNs, deviation: f64) {
        if !self.is_walking() {
            self.crossing_armed = false;
            self.last_upcrossing_ns = None;
            self.last_period_s = None;
            return;
        }
        let hysteresis = 0.3 * self.motion_amplitude();
        if deviation < -hysteresis {
            self.crossing_armed = true;
            return;
        }
        if !(self.crossing_armed && deviation > hysteresis) {
            return;
        }
        self.crossing_armed = false;
        let previous = self.last_upcrossing_ns.replace(t_ns);
        let Some(previous) = previous else { return };
        let period_s = t_ns.saturating_sub(previous) as f64 / NS_PER_S;
        let last_period_s = self.last_period_s.replace(period_s);
        let measured = if self.startup_periods < STARTUP_PERIODS {
            self.startup_periods += 1;
            Some((TAU / period_s, 0.05))
        } else {
            last_period_s
                .filter(|last| (period_s - last).abs() < 0.15 * last)
                .map(|last| (2.0 * TAU / (period_s + last), 0.25))
        };
        let Some((omega, tolerance)) = measured else {
            return;
        };
        let omega = omega.clamp(self.config.omega_min_rad_s, self.config.omega_max_rad_s);
        if (self.state.omega - omega).abs() > tolerance * omega {
            self.state.omega = omega;
            let shift = -self.state.phi[0];
            for n in 0..self.config.harmonics {
                self.state.phi[n] = wrap_two_pi(self.state.phi[n] + (n + 1) as f64 * shift);
            }
        }
    }

    /// ω from `5 × motion_window_s` ago, out of the history.
    fn omega_before_stop(&self) -> f64 {
        let lookback =
            5.0 * self.config.motion_window_s * NS_PER_S / OMEGA_HISTORY_INTERVAL_NS as f64;
        let back = (lookback.ceil() as usize).clamp(1, OMEGA_HISTORY_LEN);
        self.omega_history[(self.omega_history_next + OMEGA_HISTORY_LEN - back) % OMEGA_HISTORY_LEN]
    }

    fn report(&self, theta: f64, advance: f64, dt_s: f64, gap: bool) -> OscillatorUpdate {
        let theta_hat = self.estimate();
        OscillatorUpdate {
            theta_hat,
            error: theta - theta_hat,
            omega: self.state.omega,
            phase1: self.state.phi[0],
            phase1_advance: advance,
            dt_s,
            adapting_frequency: self.adapts_frequency(),
            motion_amplitude: self.motion_amplitude(),
            gap,
        }
    }

    /// One classic Runge-Kutta step of length `h`, with θ linear from
    /// `theta_start` to `theta_end` across the step.
    fn rk4_step(&mut self, h: f64, theta_start: f64, theta_end: f64) {
        let n = self.config.harmonics;
        let adapt_omega = self.adapts_frequency();
        let theta_mid = 0.5 * (theta_start + theta_end);
        let s0 = self.state;
        let k1 = self.derivative(&s0, theta_start, adapt_omega);
        let k2 = self.derivative(&axpy(&s0, 0.5 * h, &k1, n), theta_mid, adapt_omega);
        let k3 = self.derivative(&axpy(&s0, 0.5 * h, &k2, n), theta_mid, adapt_omega);
        let k4 = self.derivative(&axpy(&s0, h, &k3, n), theta_end, adapt_omega);
        let w = h / 6.0;
        let s = &mut self.state;
        s.alpha0 += w * (k1.alpha0 + 2.0 * k2.alpha0 + 2.0 * k3.alpha0 + k4.alpha0);
        for i in 0..n {
            s.alpha[i] += w * (k1.alpha[i] + 2.0 * k2.alpha[i] + 2.0 * k3.alpha[i] + k4.alpha[i]);
            s.phi[i] += w * (k1.phi[i] + 2.0 * k2.phi[i] + 2.0 * k3.phi[i] + k4.phi[i]);
        }
        s.omega += w * (k1.omega + 2.0 * k2.omega + 2.0 * k3.omega + k4.omega);
        s.omega = s
            .omega
            .clamp(self.config.omega_min_rad_s, self.config.omega_max_rad_s);
    }

    /// The right-hand side of Eqs. (2)-(5) at state `s` and angle `theta`.
    fn derivative(&self, s: &OscillatorState, theta: f64, adapt_omega: bool) -> OscillatorState {
        let c = &self.config;
        let n = c.harmonics;
        let mut sin = [0.0; MAX_HARMONICS];
        let mut cos = [0.0; MAX_HARMONICS];
        let mut theta_hat = s.alpha0;
        let mut norm = 0.0;
        for i in 0..n {
            let (si, ci) = s.phi[i].sin_cos();
            sin[i] = si;
            cos[i] = ci;
            theta_hat += s.alpha[i] * si;
            norm += s.alpha[i].abs();
        }
        let f = theta - theta_hat;
        let coupling = f / norm.max(c.normaliser_floor_rad);
        let mut d = OscillatorState {
            alpha0: c.eta * f,
            alpha: [0.0; MAX_HARMONICS],
            phi: [0.0; MAX_HARMONICS],
            omega: if adapt_omega {
                c.nu_omega * coupling * cos[0]
            } else {
                0.0
            },
        };
        for i in 0..n {
            d.alpha[i] = c.eta * f * sin[i];
            d.phi[i] = (i + 1) as f64 * s.omega + c.nu_phi * coupling * cos[i];
        }
        d
    }

    /// A state driven non-finite (only reachable with absurd inputs, e.g.
    /// 1e300 rad) is thrown away rather than poisoning every later tick.
    fn sanitize(&mut self) {
        let s = &self.state;
        let finite = s.alpha0.is_finite()
            && s.omega.is_finite()
            && self.motion_mean.is_finite()
            && self.motion_mean_square.is_finite()
            && s.alpha.iter().chain(s.phi.iter()).all(|x| x.is_finite());
        if !finite {
            self.reset();
        }
    }
}

fn estimate(s: &OscillatorState, harmonics: usize) -> f64 {
    s.alpha0
        + (0..harmonics)
            .map(|i| s.alpha[i] * s.phi[i].sin())
            .sum::<f64>()
}

/// `s + h·d` over the first `n` harmonics.
fn axpy(s: &OscillatorState, h: f64, d: &OscillatorState, n: usize) -> OscillatorState {
    let mut out = *s;
    out.alpha0 += h * d.alpha0;
    for i in 0..n {
        out.alpha[i] += h * d.alpha[i];
        out.phi[i] += h * d.phi[i];
    }
    out.omega += h * d.omega;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_sine(
        osc: &mut AdaptiveOscillator,
        freq_hz: f64,
        seconds: f64,
        rate_hz: f64,
    ) -> Vec<OscillatorUpdate> {
        let n = (seconds * rate_hz) as usize;
        (0..n)
            .map(|k| {
                let t = k as f64 / rate_hz;
                let theta = 0.2 + 0.4 * (TAU * freq_hz * t).sin();
                osc.update((t * NS_PER_S) as u64, theta).unwrap()
            })
            .collect()
    }

    #[test]
    fn locks_onto_a_sinusoid() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        let out = run_sine(&mut osc, 1.2, 20.0, 100.0);
        let last = out.last().unwrap();
        assert!(
            (last.omega - TAU * 1.2).abs() < 0.02 * TAU * 1.2,
            "omega {}",
            last.omega
        );
        assert!(last.error.abs() < 0.02, "error {}", last.error);
        assert!((osc.state().alpha0 - 0.2).abs() < 0.02);
    }

    #[test]
    fn rejects_non_finite_and_out_of_order_without_change() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        run_sine(&mut osc, 1.0, 2.0, 100.0);
        let before = *osc.state();
        assert_eq!(
            osc.update(3_000_000_000, f64::NAN),
            Err(SampleRejected::NonFinite)
        );
        assert_eq!(
            osc.update(3_000_000_000, f64::INFINITY),
            Err(SampleRejected::NonFinite)
        );
        assert_eq!(
            osc.update(1_000_000_000, 0.1),
            Err(SampleRejected::NotAfterPrevious)
        );
        assert_eq!(*osc.state(), before);
    }

    #[test]
    fn a_sample_stamped_at_the_end_of_time_returns() {
        // The omega history's due time saturates at u64::MAX: the loop that
        // fills the history once spun forever on it.
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
            run_sine(&mut osc, 1.0, 2.0, 100.0);
            let first = osc.update(u64::MAX, 0.1).is_ok();
            let second = osc.update(u64::MAX, 0.1);
            let _ = done.send((first, second));
        });
        let (first, second) = finished
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("update at t = u64::MAX never returned");
        assert!(first);
        assert_eq!(second, Err(SampleRejected::NotAfterPrevious));
    }

    #[test]
    fn frequency_freezes_when_standing_still() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        run_sine(&mut osc, 1.0, 20.0, 100.0);
        let omega_walking = osc.state().omega;
        // Standing: a constant angle with a little noise-like wobble.
        for k in 0..3000 {
            let t = 20.0 + k as f64 / 100.0;
            let theta = 0.1 + 0.002 * ((k * 7919) % 13) as f64 / 13.0;
            osc.update((t * NS_PER_S) as u64, theta).unwrap();
        }
        assert!(!osc.is_walking());
        let omega = osc.state().omega;
        assert!(
            (omega - omega_walking).abs() < 0.05 * omega_walking,
            "{omega} vs {omega_walking}"
        );
    }

    #[test]
    fn waveform_minimum_of_a_pure_sine_is_three_quarters() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        osc.state.alpha[0] = 0.5;
        osc.state.phi = [0.3, 0.6, 0.9, 0.0, 0.0, 0.0, 0.0, 0.0];
        let p = osc.waveform_minimum_phase(None);
        assert!((p - 1.5 * std::f64::consts::PI).abs() < 1e-3, "{p}");
    }

    #[test]
    fn a_gap_runs_the_phase_on_without_learning() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        run_sine(&mut osc, 1.0, 10.0, 100.0);
        let before = *osc.state();
        let u = osc.update(12_000_000_000, 0.3).unwrap();
        assert!(u.gap);
        assert_eq!(osc.state().alpha, before.alpha);
        assert!((u.phase1_advance - before.omega * 2.01).abs() < 1e-9);
    }

    #[test]
    fn a_subharmonic_lock_is_recovered() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        run_sine(&mut osc, 1.0, 20.0, 100.0);
        // Force the state a lost lock can leave: ω at a third of the gait
        // frequency, the gait carried by the third harmonic. The period
        // watchdog brings it back.
        let phi1 = osc.state.phi[0];
        osc.state.omega = TAU / 3.0;
        osc.state.alpha = [0.05, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0];
        osc.state.phi[2] = phi1;
        osc.state.phi[0] = phi1 / 3.0;
        let mut t = 20.0;
        while t < 30.0 {
            let theta = 0.2 + 0.4 * (TAU * t).sin();
            osc.update((t * NS_PER_S) as u64, theta).unwrap();
            t += 0.01;
        }
        assert!(
            (osc.state().omega - TAU).abs() < 0.03 * TAU,
            "omega {}",
            osc.state().omega
        );
        assert!(osc.state().alpha[0].abs() > osc.state().alpha[2].abs());
    }

    #[test]
    fn the_period_watchdog_recovers_an_abrupt_gait_change() {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        run_sine(&mut osc, 0.65, 30.0, 100.0);
        // A flight of stairs ends: the cadence jumps from 0.65 to 0.9 Hz and
        // the mean hip angle drops by 25 degrees within a stride.
        let mut t = 30.0;
        let mut late = Vec::new();
        while t < 45.0 {
            let theta = 0.2 - 0.44 + 0.33 * (TAU * 0.9 * (t - 30.0)).sin();
            let u = osc.update((t * NS_PER_S) as u64, theta).unwrap();
            if t > 40.0 {
                late.push(u.omega);
            }
            t += 0.01;
        }
        let mean = late.iter().sum::<f64>() / late.len() as f64;
        assert!((mean - TAU * 0.9).abs() < 0.03 * TAU * 0.9, "omega {mean}");
    }

    #[test]
    fn invalid_config_names_the_key() {
        let cfg = OscillatorConfig {
            harmonics: 0,
            ..Default::default()
        };
        let e = AdaptiveOscillator::new(cfg).unwrap_err();
        assert_eq!(e.key, "oscillator.harmonics");
        let cfg = OscillatorConfig {
            eta: f64::NAN,
            ..Default::default()
        };
        assert_eq!(
            AdaptiveOscillator::new(cfg).unwrap_err().key,
            "oscillator.eta"
        );
    }
}
