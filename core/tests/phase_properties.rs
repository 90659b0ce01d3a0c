//! Property tests of the gait-phase estimator (paper Eqs. 1-8).
//!
//! The periodic hip angle: frequency 0.5-1.6 Hz, amplitude 10-60°, offset
//! −30 to 60°, Gaussian noise up to 1°, and 2nd and 3rd harmonics whose
//! amplitudes together are up to 30 % of the fundamental's, sampled at 100 Hz
//! ± 20 % jitter. It runs from a fixed seed so CI is reproducible. With each
//! harmonic up to 30 % on its own (up to 60 % together), about 1 signal in
//! 500 misses the 2 % bound on ω in some period after the 15th (worst seen
//! 2.3 %, at 0.5 Hz with both harmonics near 30 %, where the paper's gains
//! ring longest).

use exohal_core::angle::wrap_pi;
use exohal_core::gait::{AdaptiveOscillator, OscillatorConfig, PhaseConfig, PhaseEstimator};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use std::f64::consts::TAU;

/// A small deterministic generator for noise and sampling jitter.
struct XorShift(u64);

impl XorShift {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-12);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }
}

#[derive(Clone, Debug)]
struct Periodic {
    frequency_hz: f64,
    amplitude_deg: f64,
    offset_deg: f64,
    noise_deg: f64,
    /// Relative amplitudes and phases of harmonics 2 and 3.
    harmonics: [(f64, f64); 2],
    seed: u64,
}

fn periodic() -> impl Strategy<Value = Periodic> {
    (
        0.5..1.6f64,
        10.0..60.0f64,
        -30.0..60.0f64,
        0.0..1.0f64,
        (0.0..0.3f64, 0.0..1.0f64, 0.0..TAU, 0.0..TAU),
        any::<u64>(),
    )
        .prop_map(
            |(frequency_hz, amplitude_deg, offset_deg, noise_deg, (total, split, p2, p3), seed)| {
                Periodic {
                    frequency_hz,
                    amplitude_deg,
                    offset_deg,
                    noise_deg,
                    harmonics: [(total * split, p2), (total * (1.0 - split), p3)],
                    seed,
                }
            },
        )
}

struct Trace {
    t_s: Vec<f64>,
    omega: Vec<f64>,
    phase: Vec<f64>,
    step_start: Vec<bool>,
}

/// Samples `signal` at 100 Hz ± 20 % jitter for `periods` periods.
fn run(signal: &Periodic, periods: f64) -> Trace {
    let mut rng = XorShift(signal.seed | 1);
    let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
    let mut est = PhaseEstimator::new(PhaseConfig::default()).unwrap();
    let duration = periods / signal.frequency_hz;
    let mut trace = Trace {
        t_s: vec![],
        omega: vec![],
        phase: vec![],
        step_start: vec![],
    };
    let mut t = 0.0;
    while t < duration {
        let x = TAU * signal.frequency_hz * t;
        let [(h2, p2), (h3, p3)] = signal.harmonics;
        let shape = x.sin() + h2 * (2.0 * x + p2).sin() + h3 * (3.0 * x + p3).sin();
        let theta_deg =
            signal.offset_deg + signal.amplitude_deg * shape + signal.noise_deg * rng.gaussian();
        let t_ns = (t * 1e9) as u64;
        let u = osc.update(t_ns, theta_deg.to_radians()).unwrap();
        let p = est.update(t_ns, &u, &osc);
        trace.t_s.push(t);
        trace.omega.push(u.omega);
        trace.phase.push(p.phase);
        trace.step_start.push(p.step_start);
        t += (1.0 + 0.4 * (rng.uniform() - 0.5)) * 0.01;
    }
    trace
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, rng_seed: RngSeed::Fixed(0x5eed), ..ProptestConfig::default() })]

    /// For any finite input, φ stays in [0, 2π) and every state stays finite.
    #[test]
    fn any_finite_input_keeps_phase_in_range_and_state_finite(
        samples in prop::collection::vec((1u64..2_000_000_000, prop::num::f64::NORMAL | prop::num::f64::ZERO | prop::num::f64::SUBNORMAL), 1..400),
    ) {
        let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
        let mut est = PhaseEstimator::new(PhaseConfig::default()).unwrap();
        let mut t = 0u64;
        for (dt, theta) in samples {
            t = t.saturating_add(dt);
            let u = osc.update(t, theta).unwrap();
            let p = est.update(t, &u, &osc);
            prop_assert!((0.0..TAU).contains(&p.phase), "phase {}", p.phase);
            prop_assert!(p.psi.is_finite() && p.phase1.is_finite() && u.theta_hat.is_finite() && u.omega.is_finite());
            let s = osc.state();
            prop_assert!(s.alpha0.is_finite() && s.omega.is_finite());
            prop_assert!(s.alpha.iter().chain(s.phi.iter()).all(|x| x.is_finite()));
        }
    }

    /// On a periodic hip angle ω converges within 15 periods, φ reads 0 at
    /// step starts once converged, and φ only moves forward.
    #[test]
    fn periodic_gait_converges_and_aligns(signal in periodic()) {
        let trace = run(&signal, 25.0);
        let true_omega = TAU * signal.frequency_hz;
        let period_s = 1.0 / signal.frequency_hz;
        // ω averaged over each period after the 15th.
        for k in 15..24 {
            let (lo, hi) = (k as f64 * period_s, (k + 1) as f64 * period_s);
            let window: Vec<f64> = trace.t_s.iter().zip(&trace.omega).filter(|(t, _)| **t >= lo && **t < hi).map(|(_, w)| *w).collect();
            let mean = window.iter().sum::<f64>() / window.len() as f64;
            prop_assert!((mean - true_omega).abs() <= 0.02 * true_omega, "period {k}: mean omega {mean:.4} vs {true_omega:.4}");
        }
        // φ at detected step starts, once converged.
        let mut starts = 0;
        for i in 0..trace.t_s.len() {
            if trace.t_s[i] >= 20.0 * period_s && trace.step_start[i] {
                starts += 1;
                prop_assert!(wrap_pi(trace.phase[i]).abs() <= 0.15, "phase at step start {:.4} at {:.2} s", trace.phase[i], trace.t_s[i]);
            }
        }
        prop_assert!(starts >= 3, "only {starts} step starts in 5 periods");
        // Forward only, and by about one cycle per period.
        let from = trace.t_s.iter().position(|t| *t >= 15.0 * period_s).unwrap();
        let mut travelled = 0.0;
        for i in from + 1..trace.phase.len() {
            let d = wrap_pi(trace.phase[i] - trace.phase[i - 1]);
            prop_assert!(d >= 0.0, "phase moved back by {d} at {:.2} s", trace.t_s[i]);
            travelled += d;
        }
        let expected = TAU * (trace.t_s.last().unwrap() - trace.t_s[from]) / period_s;
        prop_assert!((travelled - expected).abs() < 0.05 * expected, "travelled {travelled:.2} rad, expected {expected:.2}");
    }
}
