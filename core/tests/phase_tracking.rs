//! The phase estimator on synthetic gait shaped like real recordings
//! (irregular sampling, dropouts, doubled valleys, heel-strike bumps,
//! step-to-step scatter, stops and starts), scored as the held-out checks
//! score `exohal phase`: RMS of the wrapped error against the event-based
//! phase after removing one constant offset per file, compared with a plain
//! adaptive oscillator as published implementations write it
//! ([`support::PlainOscillator`]) under the same offset removal.
//!
//! Run with `--nocapture` to see the table; the figures in the doc of
//! `gait::phase` come from it.

mod support;

use exohal_core::gait::{
    AdaptiveOscillator, OscillatorConfig, PhaseConfig, PhaseEstimator, PsiMode,
};
use std::f64::consts::{PI, TAU};
use support::{GaitSpec, PlainOscillator, generate, rms_after_offset};

struct Score {
    /// Our φ, whole file.
    phase: f64,
    /// Our φ after the first 10 s.
    phase_locked: f64,
    /// The plain published-style AO's φ1, whole file.
    plain: f64,
    /// Gait cycles of the reference (mid-swing to mid-swing) after the first
    /// 5 s, walked without a stop, that held other than exactly one step start.
    cycles_without_one_step: Vec<(f64, u32)>,
    /// Such cycles in all.
    cycles: usize,
    /// Step starts that came from the extension fallback.
    fallback_steps: u32,
}

fn score(spec: &GaitSpec, psi: PsiMode) -> Score {
    let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
    let mut phase = PhaseEstimator::new(PhaseConfig {
        psi,
        ..Default::default()
    })
    .unwrap();
    let mut peer = PlainOscillator::new();
    let (mut ours, mut ours_locked, mut plain) = (Vec::new(), Vec::new(), Vec::new());
    // The reference cycle being walked: (start time, whole so far, steps).
    let mut cycle: Option<(f64, bool, u32)> = None;
    let (mut cycles_without_one_step, mut cycles, mut fallback_steps) = (Vec::new(), 0, 0);
    let mut previous_reference = None;
    for s in generate(spec) {
        let t_ns = (s.t_s * 1e9) as u64;
        let u = osc.update(t_ns, s.theta_rad).unwrap();
        let p = phase.update(t_ns, &u, &osc);
        let peer_phase = peer.update(s.t_s, s.theta_rad);
        fallback_steps += u32::from(p.fallback_step);
        // Cycles counted from mid-swing to mid-swing (reference phase π),
        // each with a step start, at maximum extension, in its middle.
        let mid_swing = matches!(
            (previous_reference, s.reference_phase),
            (Some(a), Some(b)) if a < PI && b >= PI
        );
        if mid_swing {
            if let Some((start, true, steps)) = cycle
                && start > 5.0
            {
                cycles += 1;
                if steps != 1 {
                    cycles_without_one_step.push((start, steps));
                }
            }
            cycle = Some((s.t_s, true, 0));
        }
        if let Some(c) = cycle.as_mut() {
            c.1 &= s.reference_phase.is_some();
            c.2 += u32::from(p.step_start);
        }
        previous_reference = s.reference_phase;
        if let Some(r) = s.reference_phase {
            ours.push((p.phase, r));
            plain.push((peer_phase, r));
            if s.t_s > 10.0 {
                ours_locked.push((p.phase, r));
            }
        }
    }
    Score {
        phase: rms_after_offset(&ours),
        phase_locked: rms_after_offset(&ours_locked),
        plain: rms_after_offset(&plain),
        cycles_without_one_step,
        cycles,
        fallback_steps,
    }
}

fn scenarios() -> Vec<(&'static str, GaitSpec)> {
    vec![
        ("treadmill 0.95 Hz", GaitSpec::default()),
        (
            "slow 0.6 Hz",
            GaitSpec {
                frequency_hz: 0.6,
                seed: 2,
                ..Default::default()
            },
        ),
        (
            "fast 1.3 Hz",
            GaitSpec {
                frequency_hz: 1.3,
                seed: 3,
                ..Default::default()
            },
        ),
        (
            "stop-go",
            GaitSpec {
                seed: 4,
                duration_s: 90.0,
                stops: vec![(20.0, 6.0), (45.0, 4.0), (70.0, 8.0)],
                ..Default::default()
            },
        ),
        (
            "stand then walk",
            GaitSpec {
                seed: 6,
                stops: vec![(0.0, 8.0)],
                ..Default::default()
            },
        ),
        (
            "50 Hz sampling",
            GaitSpec {
                seed: 7,
                rate_hz: 50.0,
                ..Default::default()
            },
        ),
        (
            "200 Hz sampling",
            GaitSpec {
                seed: 8,
                rate_hz: 200.0,
                ..Default::default()
            },
        ),
        (
            "rough",
            GaitSpec {
                seed: 5,
                valley_bump_rad: 4f64.to_radians(),
                heel_strike_rad: 4f64.to_radians(),
                cycle_scatter: 0.07,
                noise_rad: 1f64.to_radians(),
                sample_jitter: 0.4,
                dropout_probability: 0.02,
                ..Default::default()
            },
        ),
    ]
}

#[test]
fn phase_tracks_the_event_based_reference() {
    let three_percent = 0.03 * TAU;
    println!(
        "{:<18} {:>13} {:>13} {:>13} {:>13}",
        "scenario", "plain AO rad", "paper rad", "smoothed rad", "smoothed >10s"
    );
    for (name, spec) in scenarios() {
        let paper = score(&spec, PsiMode::Paper);
        let smoothed = score(&spec, PsiMode::Smoothed);
        println!(
            "{:<18} {:>13.4} {:>13.4} {:>13.4} {:>13.4}",
            name, smoothed.plain, paper.phase, smoothed.phase, smoothed.phase_locked
        );
        // The held-out criterion, with the plain AO standing in for the
        // published implementation.
        let bound = smoothed.plain.max(three_percent);
        assert!(
            smoothed.phase <= bound,
            "{name}: smoothed {:.4} > bound {bound:.4}",
            smoothed.phase
        );
        // The default is the better variant.
        assert!(
            smoothed.phase < paper.phase,
            "{name}: smoothed {:.4} >= paper {:.4}",
            smoothed.phase,
            paper.phase
        );
        // Once locked, well within 3 % of the cycle.
        assert!(
            smoothed.phase_locked < three_percent,
            "{name}: {:.4}",
            smoothed.phase_locked
        );
        // Every gait cycle walked gets exactly one step start, so one vote.
        for (psi, score) in [("paper", &paper), ("smoothed", &smoothed)] {
            println!(
                "{:<18} {psi:>8} ψ: {} cycles, {} without exactly one step start, {} fallback steps",
                "",
                score.cycles,
                score.cycles_without_one_step.len(),
                score.fallback_steps
            );
            assert!(score.cycles > 20, "{name}: {} cycles", score.cycles);
            assert!(
                score.cycles_without_one_step.is_empty(),
                "{name}, {psi} ψ: cycles (start s, step starts) {:?}",
                score.cycles_without_one_step
            );
        }
    }
}

#[test]
#[ignore = "diagnostic trace; SCEN=index picks the scenario"]
fn trace() {
    let idx: usize = std::env::var("SCEN")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let (_, spec) = scenarios().remove(idx);
    let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
    let mut phase = PhaseEstimator::new(PhaseConfig::default()).unwrap();
    let mut next = 0.0;
    for s in generate(&spec) {
        let t_ns = (s.t_s * 1e9) as u64;
        let u = osc.update(t_ns, s.theta_rad).unwrap();
        let p = phase.update(t_ns, &u, &osc);
        if s.t_s >= next {
            next += 0.25;
            let err = s.reference_phase.map(|r| support::wrap_pi(p.phase - r));
            println!(
                "t {:6.2} omega {:6.3} motion {:5.3} phase {:5.2} err {:?}",
                s.t_s,
                u.omega,
                u.motion_amplitude,
                p.phase,
                err.map(|e| (e * 100.0).round() / 100.0)
            );
        }
    }
}
