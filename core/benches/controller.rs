//! Criterion benchmarks of the control law: one two-leg controller tick
//! (steady, and at a step start where a vote is decided, under the default
//! decision rule), the decision stage taking one classification under each
//! rule, and one oscillator update alone. Run: `cargo bench -p exohal-core --bench controller`.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use exohal_core::assist::{DecisionRule, TerrainDecider, VoteConfig};
use exohal_core::gait::{AdaptiveOscillator, OscillatorConfig};
use exohal_core::{
    CalibrationStatus, Classification, Controller, ControllerConfig, ImuSample, MotorFault,
    MotorState, Terrain, TickInput,
};
use std::f64::consts::{PI, TAU};
use std::hint::black_box;

const PERIOD_NS: u64 = 10_000_000;

fn hip(t_ns: u64, leg: usize) -> f64 {
    let x = TAU * t_ns as f64 * 1e-9 + leg as f64 * PI;
    0.15 + 0.35 * x.sin() + 0.06 * (2.0 * x + 0.7).sin()
}

fn input(t_ns: u64, classifications: &[Classification]) -> TickInput<'_> {
    let imu = |leg| {
        Some(ImuSample {
            t_ns,
            hip_flexion_rad: hip(t_ns, leg),
            hip_velocity_rad_s: 0.0,
            calibration: CalibrationStatus::FULL,
        })
    };
    let motor = Some(MotorState {
        t_ns,
        position_rad: 0.0,
        velocity_rad_s: 0.0,
        current_a: 0.0,
        temperature_c: 30.0,
        fault: MotorFault::NoFault,
    });
    TickInput {
        t_ns,
        imu: [imu(0), imu(1)],
        motor: [motor, motor],
        classifications,
    }
}

/// A controller walked for 20 s, armed and locked, and the time of its next tick.
fn walked() -> (Controller, u64) {
    walked_under(DecisionRule::default())
}

/// [`walked`] under `rule`.
fn walked_under(rule: DecisionRule) -> (Controller, u64) {
    let mut c = Controller::new(ControllerConfig {
        decision: rule,
        ..ControllerConfig::default()
    })
    .unwrap();
    let mut t = 0;
    for k in 0..2000 {
        let cl = [Classification {
            t_ns: t,
            terrain: Terrain::ALL[(k / 300) % 3],
            confidence: 0.8,
            probabilities: [0.1, 0.8, 0.1],
        }];
        c.tick(&input(t, &cl));
        if k == 10 {
            c.arm().unwrap();
        }
        t += PERIOD_NS;
    }
    (c, t)
}

fn benches(crit: &mut Criterion) {
    let cl = [Classification {
        t_ns: 0,
        terrain: Terrain::InclineStairs,
        confidence: 0.8,
        probabilities: [0.8, 0.1, 0.1],
    }];

    let (mut steady, mut t) = walked();
    crit.bench_function("controller tick, two legs, steady gait", |b| {
        b.iter(|| {
            t += PERIOD_NS;
            black_box(steady.tick(black_box(&input(t, &cl))));
        })
    });

    // The same under the paper's vote (both rules run under either; the
    // telemetry differs).
    let (mut steady_paper, mut t) = walked_under(DecisionRule::Paper);
    crit.bench_function(
        "controller tick, two legs, steady gait (paper's vote)",
        |b| {
            b.iter(|| {
                t += PERIOD_NS;
                black_box(steady_paper.tick(black_box(&input(t, &cl))));
            })
        },
    );

    // Find the tick at which a leg starts a step (its vote is decided there).
    let (mut c, mut t) = walked();
    let (before, t_step) = loop {
        let snapshot = c.clone();
        let out = c.tick(&input(t, &cl));
        if out.legs.iter().any(|l| l.step_start) {
            break (snapshot, t);
        }
        t += PERIOD_NS;
    };
    crit.bench_function(
        "controller tick, two legs, at a step start (vote decided)",
        |b| {
            b.iter_batched_ref(
                || before.clone(),
                |c| {
                    let out = c.tick(black_box(&input(t_step, &cl)));
                    debug_assert!(out.legs.iter().any(|l| l.step_start));
                    black_box(out)
                },
                BatchSize::SmallInput,
            )
        },
    );

    // The same measurement on a tick without a step start, to show what the
    // per-iteration clone of the state costs the batched measurement above.
    let (mut c, t) = walked();
    let mut t = t;
    let (plain, t_plain) = loop {
        let snapshot = c.clone();
        let out = c.tick(&input(t, &cl));
        if out.legs.iter().all(|l| !l.step_start) {
            break (snapshot, t);
        }
        t += PERIOD_NS;
    };
    crit.bench_function(
        "controller tick, two legs, no step start (same batched method)",
        |b| {
            b.iter_batched_ref(
                || plain.clone(),
                |c| black_box(c.tick(black_box(&input(t_plain, &cl)))),
                BatchSize::SmallInput,
            )
        },
    );

    // The decision stage alone: one classification taken (a 30 fps frame),
    // under each rule; both rules run under either (the paper's vote is
    // kept beside the filter).
    for rule in DecisionRule::ALL {
        let mut decider = TerrainDecider::new(rule, VoteConfig::default()).unwrap();
        let mut t = 0u64;
        crit.bench_function(
            &format!("decision stage, one classification ({rule})"),
            |b| {
                b.iter(|| {
                    t += 33_333_333;
                    let c = Classification { t_ns: t, ..cl[0] };
                    black_box(decider.push(black_box(&c), t)).ok();
                })
            },
        );
    }

    let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
    let mut t = 0;
    for _ in 0..2000 {
        osc.update(t, hip(t, 0)).unwrap();
        t += PERIOD_NS;
    }
    crit.bench_function("oscillator update (3 harmonics, 10 ms, RK4)", |b| {
        b.iter(|| {
            t += PERIOD_NS;
            black_box(osc.update(t, black_box(hip(t, 0))).unwrap());
        })
    });
    crit.bench_function("learned waveform minimum search", |b| {
        b.iter(|| black_box(osc.waveform_minimum_phase(black_box(Some(4.0)))))
    });
}

criterion_group!(benches_group, benches);
criterion_main!(benches_group);
