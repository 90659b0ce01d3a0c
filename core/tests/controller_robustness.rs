//! The controller never panics and never commands outside its limits, for
//! any input at all: non-finite values, times that go backwards, floods of
//! classifications, missing samples.

use exohal_core::{
    CalibrationStatus, Classification, Controller, ControllerConfig, ImuSample, MotorCommand,
    MotorFault, MotorState, Terrain, TickInput,
};
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -3.0..3.0f64,
        1 => any::<f64>(),
        1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(f64::MAX), Just(-0.0)],
    ]
}

fn imu() -> impl Strategy<Value = Option<ImuSample>> {
    let time = prop_oneof![
        8 => any::<u64>(),
        1 => prop_oneof![Just(u64::MAX), Just(u64::MAX - 1), Just(0u64)],
    ];
    prop::option::of(
        (time, any_f64(), any_f64(), any::<u8>()).prop_map(|(t_ns, a, v, c)| ImuSample {
            t_ns,
            hip_flexion_rad: a,
            hip_velocity_rad_s: v,
            calibration: CalibrationStatus {
                system: c,
                gyro: c,
                accel: c,
                mag: c,
            },
        }),
    )
}

fn motor() -> impl Strategy<Value = Option<MotorState>> {
    prop::option::of(
        (
            any::<u64>(),
            any_f64(),
            any_f64(),
            any_f64(),
            any_f64(),
            any::<u8>(),
        )
            .prop_map(|(t_ns, p, v, i, temp, code)| MotorState {
                t_ns,
                position_rad: p,
                velocity_rad_s: v,
                current_a: i,
                temperature_c: temp,
                fault: MotorFault::from_code(code % 9),
            }),
    )
}

fn classification() -> impl Strategy<Value = Classification> {
    (any::<u64>(), 0..3usize, any::<f32>()).prop_map(|(t_ns, c, confidence)| Classification {
        t_ns,
        terrain: Terrain::ALL[c],
        confidence,
        probabilities: [confidence; 3],
    })
}

#[derive(Clone, Debug)]
struct Tick {
    dt_ns: i64,
    imu: [Option<ImuSample>; 2],
    motor: [Option<MotorState>; 2],
    classifications: Vec<Classification>,
    arm: bool,
    external_fault: bool,
}

fn tick() -> impl Strategy<Value = Tick> {
    (
        prop_oneof![8 => 0i64..20_000_000, 1 => any::<i64>()],
        [imu(), imu()],
        [motor(), motor()],
        prop::collection::vec(classification(), 0..4),
        any::<bool>(),
        prop::bool::weighted(0.02),
    )
        .prop_map(
            |(dt_ns, imu, motor, classifications, arm, external_fault)| Tick {
                dt_ns,
                imu,
                motor,
                classifications,
                arm,
                external_fault,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn tick_never_panics_and_stays_within_limits(ticks in prop::collection::vec(tick(), 1..300)) {
        let config = ControllerConfig::default();
        let limit = config.pid.output_limit_rad_s;
        let mut controller = Controller::new(config).unwrap();
        let mut t: u64 = 1_000_000_000;
        for k in ticks {
            t = t.saturating_add_signed(k.dt_ns);
            if k.arm {
                let _ = controller.arm();
            }
            if k.external_fault {
                controller.report_external_fault();
            }
            let out = controller.tick(&TickInput { t_ns: t, imu: k.imu, motor: k.motor, classifications: &k.classifications });
            for c in &out.commands {
                if let MotorCommand::Velocity { velocity_rad_s } = c {
                    prop_assert!(velocity_rad_s.is_finite() && velocity_rad_s.abs() <= limit, "{c:?}");
                }
            }
            for leg in &out.legs {
                prop_assert!((0.0..std::f64::consts::TAU).contains(&leg.phase_rad));
                prop_assert!(leg.theta_r_rad.is_finite() && leg.theta_ref_rad.is_finite());
            }
            prop_assert!((0.0..=1.0).contains(&out.safety.scale));
        }
    }
}
