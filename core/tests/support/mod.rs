//! Test support: synthetic hip-angle recordings shaped like real gait.
#![allow(dead_code)]

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::f64::consts::{PI, TAU};

/// One sample of a synthetic recording.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub t_s: f64,
    pub theta_rad: f64,
    /// Event-based reference phase in [0, 2π): linear between true cycle
    /// starts (maximum hip extension); None while standing.
    pub reference_phase: Option<f64>,
}

/// Shape and timing of a synthetic walk.
#[derive(Clone, Debug)]
pub struct GaitSpec {
    pub seed: u64,
    pub duration_s: f64,
    pub frequency_hz: f64,
    /// Peak-to-peak half amplitude of the main flexion swing, rad.
    pub amplitude_rad: f64,
    pub offset_rad: f64,
    /// Fraction of the cycle spent rising from extension to peak flexion.
    pub rise_fraction: f64,
    /// Bump in the valley that doubles it, rad (0 = clean valley).
    pub valley_bump_rad: f64,
    /// Heel-strike bump, rad.
    pub heel_strike_rad: f64,
    /// Step-to-step relative scatter of the period and amplitude.
    pub cycle_scatter: f64,
    /// Sensor noise standard deviation, rad.
    pub noise_rad: f64,
    /// Nominal sampling rate, Hz.
    pub rate_hz: f64,
    /// Relative jitter of the sampling interval (uniform ±).
    pub sample_jitter: f64,
    /// Probability per sample of a dropout of 30-100 ms.
    pub dropout_probability: f64,
    /// (start_s, duration_s) of standing still.
    pub stops: Vec<(f64, f64)>,
}

impl Default for GaitSpec {
    fn default() -> Self {
        Self {
            seed: 1,
            duration_s: 60.0,
            frequency_hz: 0.95,
            amplitude_rad: 20f64.to_radians(),
            offset_rad: 10f64.to_radians(),
            rise_fraction: 0.38,
            valley_bump_rad: 2f64.to_radians(),
            heel_strike_rad: 2f64.to_radians(),
            cycle_scatter: 0.04,
            noise_rad: 0.5f64.to_radians(),
            rate_hz: 100.0,
            sample_jitter: 0.2,
            dropout_probability: 0.005,
            stops: Vec::new(),
        }
    }
}

fn gaussian(rng: &mut StdRng) -> f64 {
    // Box-Muller.
    let u1: f64 = rng.random::<f64>().max(1e-12);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// The waveform over one cycle, p in [0, 1) from maximum extension.
fn shape(spec: &GaitSpec, p: f64, amplitude: f64) -> f64 {
    let r = spec.rise_fraction;
    let warped = if p < r {
        p / (2.0 * r)
    } else {
        0.5 + (p - r) / (2.0 * (1.0 - r))
    };
    let main = -amplitude * (TAU * warped).cos();
    let dp = if p > 0.5 { p - 1.0 } else { p };
    let valley = spec.valley_bump_rad * (-(dp / 0.035).powi(2)).exp();
    let heel = spec.heel_strike_rad * (-((p - r - 0.06) / 0.02).powi(2)).exp();
    main + valley + heel
}

/// Generates the recording described by `spec`.
pub fn generate(spec: &GaitSpec) -> Vec<Sample> {
    let mut rng = StdRng::seed_from_u64(spec.seed);
    // Cycle boundaries, each with its own period and amplitude; standing
    // intervals stop the cycle clock.
    let mut cycles: Vec<(f64, f64, f64)> = Vec::new(); // start, period, amplitude
    let mut t = 0.0;
    let mut stops = spec.stops.clone();
    stops.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    let mut stop_iter = stops.iter().peekable();
    let mut standing: Vec<(f64, f64)> = Vec::new();
    while t < spec.duration_s + 5.0 {
        if let Some(&&(start, len)) = stop_iter.peek()
            && t >= start
        {
            standing.push((t, t + len));
            t += len;
            stop_iter.next();
            continue;
        }
        let period = (1.0 + spec.cycle_scatter * gaussian(&mut rng)) / spec.frequency_hz;
        let amplitude = spec.amplitude_rad * (1.0 + spec.cycle_scatter * gaussian(&mut rng));
        cycles.push((t, period, amplitude));
        t += period;
    }
    let mut out = Vec::new();
    let mut t = 0.0;
    let mut ci = 0;
    let stand_angle = spec.offset_rad - spec.amplitude_rad * 0.2;
    while t < spec.duration_s {
        let in_stop = standing.iter().find(|(a, b)| t >= *a && t < *b).copied();
        let (theta, reference) = if let Some((a, b)) = in_stop {
            // Settle from the end of the last cycle into a still stance.
            let settle = ((t - a) / 0.3).min(1.0).min(((b - t) / 0.3).min(1.0));
            let _ = settle;
            (stand_angle + 0.3f64.to_radians() * (0.5 * t).sin(), None)
        } else {
            while ci + 1 < cycles.len() && cycles[ci + 1].0 <= t {
                ci += 1;
            }
            let (start, period, amplitude) = cycles[ci];
            let p = ((t - start) / period).clamp(0.0, 0.999_999);
            let theta = spec.offset_rad + shape(spec, p, amplitude);
            (theta, Some(TAU * p))
        };
        let theta = theta + spec.noise_rad * gaussian(&mut rng);
        out.push(Sample {
            t_s: t,
            theta_rad: theta,
            reference_phase: reference,
        });
        let mut dt = (1.0 + spec.sample_jitter * (2.0 * rng.random::<f64>() - 1.0)) / spec.rate_hz;
        if rng.random::<f64>() < spec.dropout_probability {
            dt += 0.03 + 0.07 * rng.random::<f64>();
        }
        t += dt;
    }
    out
}

/// Wraps into (−π, π].
pub fn wrap_pi(x: f64) -> f64 {
    let r = x.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// RMS of the wrapped difference between `estimate` and `reference` after
/// removing their circular mean offset, over the pairs given.
pub fn rms_after_offset(pairs: &[(f64, f64)]) -> f64 {
    if pairs.is_empty() {
        return f64::NAN;
    }
    let (s, c) = pairs.iter().fold((0.0, 0.0), |(s, c), (e, r)| {
        let d = e - r;
        (s + d.sin(), c + d.cos())
    });
    let offset = s.atan2(c);
    let ms = pairs
        .iter()
        .map(|(e, r)| wrap_pi(e - r - offset).powi(2))
        .sum::<f64>()
        / pairs.len() as f64;
    ms.sqrt()
}

/// A plain adaptive oscillator as published implementations write it
/// (Eqs. 1-5, forward Euler once per sample, normaliser Σαn over n ≥ 1, no
/// guards, ω starting at 2π rad/s): the peer `exohal phase` is compared with.
pub struct PlainOscillator {
    alpha0: f64,
    alpha: [f64; 3],
    phi: [f64; 3],
    omega: f64,
    last_t: Option<f64>,
}

impl PlainOscillator {
    pub fn new() -> Self {
        Self {
            alpha0: 0.0,
            alpha: [0.0; 3],
            phi: [0.0; 3],
            omega: TAU,
            last_t: None,
        }
    }

    /// Takes one sample; returns φ1 mod 2π.
    pub fn update(&mut self, t_s: f64, theta: f64) -> f64 {
        let dt = self.last_t.map_or(0.0, |t| t_s - t).min(0.1);
        self.last_t = Some(t_s);
        let (eta, nu_phi, nu_omega) = (5.0, 20.0, 20.0);
        let theta_hat = self.alpha0
            + (0..3)
                .map(|i| self.alpha[i] * self.phi[i].sin())
                .sum::<f64>();
        let f = theta - theta_hat;
        let norm = self.alpha.iter().map(|a| a.abs()).sum::<f64>().max(1e-3);
        let omega_dot = nu_omega * f / norm * self.phi[0].cos();
        self.alpha0 += dt * eta * f;
        for i in 0..3 {
            let n = (i + 1) as f64;
            let (s, c) = self.phi[i].sin_cos();
            self.alpha[i] += dt * eta * f * s;
            self.phi[i] += dt * (n * self.omega + nu_phi * f / norm * c);
        }
        self.omega = (self.omega + dt * omega_dot).clamp(0.1, 30.0);
        self.phi[0].rem_euclid(TAU)
    }
}

/// A closed loop for controller tests: two legs walking a clean periodic
/// gait in anti-phase, motors that follow their velocity command through a
/// first-order lag, and a classification stream.
pub mod rig {
    use exohal_core::{CalibrationStatus, ImuSample, MotorCommand, MotorFault, MotorState};
    use std::f64::consts::{PI, TAU};

    pub struct Rig {
        pub t_ns: u64,
        pub period_ns: u64,
        pub gait_hz: f64,
        pub motor_position: [f64; 2],
        pub motor_velocity: [f64; 2],
    }

    impl Rig {
        pub fn new(rate_hz: f64, gait_hz: f64) -> Self {
            Self {
                t_ns: 0,
                period_ns: (1e9 / rate_hz) as u64,
                gait_hz,
                motor_position: [0.0; 2],
                motor_velocity: [0.0; 2],
            }
        }

        /// Hip angle of `leg` at the current time, rad.
        pub fn hip(&self, leg: usize) -> f64 {
            let x = TAU * self.gait_hz * self.t_ns as f64 * 1e-9 + leg as f64 * PI;
            0.15 + 0.35 * x.sin() + 0.06 * (2.0 * x + 0.7).sin()
        }

        pub fn imu(&self, leg: usize) -> ImuSample {
            ImuSample {
                t_ns: self.t_ns,
                hip_flexion_rad: self.hip(leg),
                hip_velocity_rad_s: 0.0,
                calibration: CalibrationStatus::FULL,
            }
        }

        pub fn motor(&self, leg: usize) -> MotorState {
            MotorState {
                t_ns: self.t_ns,
                position_rad: self.motor_position[leg],
                velocity_rad_s: self.motor_velocity[leg],
                current_a: 0.0,
                temperature_c: 35.0,
                fault: MotorFault::NoFault,
            }
        }

        /// Applies `commands` for one period and advances time.
        pub fn step(&mut self, commands: &[MotorCommand; 2]) {
            let dt = self.period_ns as f64 * 1e-9;
            for leg in 0..2 {
                let target = match commands[leg] {
                    MotorCommand::Release => 0.0,
                    MotorCommand::Velocity { velocity_rad_s } => velocity_rad_s,
                };
                // First-order velocity loop, 20 ms.
                self.motor_velocity[leg] +=
                    (target - self.motor_velocity[leg]) * (dt / 0.02).min(1.0);
                self.motor_position[leg] += self.motor_velocity[leg] * dt;
            }
            self.t_ns += self.period_ns;
        }
    }
}
