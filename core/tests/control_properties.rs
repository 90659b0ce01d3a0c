//! Property tests of the reference, the spline, the PID and the supervisor,
//! alone and composed in the controller.

mod support;

use exohal_core::assist::{CausalSpline, reference_angle};
use exohal_core::control::{Pid, PidConfig, SafetyConfig, SafetyState};
use exohal_core::{
    Classification, Controller, ControllerConfig, MotorCommand, MotorFault, Terrain, TickInput,
};
use proptest::prelude::*;
use support::rig::Rig;

fn classification(t_ns: u64, class: usize, confidence: f32) -> Classification {
    Classification {
        t_ns,
        terrain: Terrain::ALL[class],
        confidence,
        probabilities: [0.0; 3],
    }
}

fn command_velocity(c: &MotorCommand) -> f64 {
    match *c {
        MotorCommand::Release => 0.0,
        MotorCommand::Velocity { velocity_rad_s } => velocity_rad_s,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The gain changes only at a step start, where θr moves by exactly
    /// |ΔM|·|sin φ(t_s)|, and φ(t_s) is near 0 so that is small.
    #[test]
    fn gain_changes_only_at_step_starts(
        schedule in prop::collection::vec((0..3usize, 1.0..4.0f64), 3..8),
        gait_hz in 0.7..1.3f64,
        seed in any::<u64>(),
    ) {
        let mut controller = Controller::new(ControllerConfig::default()).unwrap();
        let mut rig = Rig::new(100.0, gait_hz);
        let mut state = seed | 1;
        let mut previous_gain = [None::<f64>; 2];
        let mut segment = 0;
        let mut segment_end = schedule[0].1;
        let mut changes = 0;
        let mut armed = false;
        while segment < schedule.len() {
            let t_s = rig.t_ns as f64 * 1e-9;
            if t_s > 8.0 + segment_end {
                segment += 1;
                if segment < schedule.len() {
                    segment_end += schedule[segment].1;
                }
                continue;
            }
            // One classification per 33 ms, of the segment's class mostly.
            let mut classes = Vec::new();
            if rig.t_ns % 30_000_000 < rig.period_ns {
                state ^= state << 13; state ^= state >> 7; state ^= state << 17;
                let class = if state % 10 < 8 { schedule[segment].0 } else { (state % 3) as usize };
                classes.push(classification(rig.t_ns, class, 0.5 + (state % 500) as f32 / 1000.0));
            }
            let input = TickInput {
                t_ns: rig.t_ns,
                imu: [Some(rig.imu(0)), Some(rig.imu(1))],
                motor: [Some(rig.motor(0)), Some(rig.motor(1))],
                classifications: &classes,
            };
            let out = controller.tick(&input);
            if !armed {
                armed = controller.arm().is_ok();
            }
            for leg in 0..2 {
                let l = &out.legs[leg];
                if let Some(g) = previous_gain[leg]
                    && g != l.gain_rad {
                        changes += 1;
                        prop_assert!(l.step_start, "gain changed from {g} to {} outside a step start", l.gain_rad);
                        let before = reference_angle(g, l.phase_rad);
                        let moved = (l.theta_r_rad - before).abs();
                        let expected = (l.gain_rad - g).abs() * l.phase_rad.sin().abs();
                        prop_assert!((moved - expected).abs() < 1e-12, "moved {moved}, expected {expected}");
                        if t_s > 8.0 {
                            prop_assert!(exohal_core::angle::wrap_pi(l.phase_rad).abs() < 0.2, "phase at step start {}", l.phase_rad);
                        }
                    }
                previous_gain[leg] = Some(l.gain_rad);
            }
            rig.step(&out.commands);
        }
        // A change of class that lasts two and a half strides holds at least
        // one whole stride, whose vote it wins; a shorter one may legitimately
        // end before any step of its own is decided.
        let lasting_change = schedule
            .windows(2)
            .any(|w| w[0].0 != w[1].0 && w[1].1 * gait_hz >= 2.5);
        prop_assert!(changes > 0 || !lasting_change, "no gain change happened");
    }

    /// An operator's change of gains and mode, made between any two ticks,
    /// reaches each leg at its next step start and never mid-step: the gain
    /// moves only at step starts, and Exo Off releases a leg's motor only
    /// from its next step start on.
    #[test]
    fn an_operators_change_waits_for_each_legs_step_start(
        changes in prop::collection::vec((200..1500u64, 0.0..2.0f64, 0..3usize), 1..6),
        gait_hz in 0.7..1.3f64,
    ) {
        use exohal_core::{AssistSettings, Mode};
        let mut controller = Controller::new(ControllerConfig::default()).unwrap();
        let mut rig = Rig::new(100.0, gait_hz);
        let mut previous_gain = [None::<f64>; 2];
        let mut mode_in_force = [Mode::VisionOn; 2];
        let mut pending_mode = Mode::VisionOn;
        let mut armed = false;
        let mut tick = 0u64;
        let mut next = 0;
        let mut at = 800 + changes[0].0;
        while tick < at + 1500 {
            if tick == at && next < changes.len() {
                let (_, gain, mode) = changes[next];
                let mode = [Mode::VisionOn, Mode::VisionOff, Mode::ExoOff][mode];
                let mut gains = controller.assist().gains;
                gains.level_ground = gain;
                let settings = AssistSettings { mode, gains };
                controller.set_assist(settings).unwrap();
                prop_assert_eq!(controller.assist().mode, mode, "reads back at once");
                pending_mode = mode;
                next += 1;
                if next < changes.len() {
                    at += changes[next].0;
                }
            }
            let input = TickInput {
                t_ns: rig.t_ns,
                imu: [Some(rig.imu(0)), Some(rig.imu(1))],
                motor: [Some(rig.motor(0)), Some(rig.motor(1))],
                classifications: &[],
            };
            let out = controller.tick(&input);
            if !armed {
                armed = controller.arm().is_ok();
            }
            for leg in 0..2 {
                let l = &out.legs[leg];
                if l.step_start {
                    mode_in_force[leg] = pending_mode;
                }
                if let Some(g) = previous_gain[leg] {
                    prop_assert!(g == l.gain_rad || l.step_start, "gain {g} -> {} mid-step", l.gain_rad);
                }
                previous_gain[leg] = Some(l.gain_rad);
                if armed && mode_in_force[leg] == Mode::ExoOff {
                    prop_assert_eq!(out.commands[leg], MotorCommand::Release);
                }
            }
            rig.step(&out.commands);
            tick += 1;
        }
        let mut gains = controller.assist().gains;
        gains.level_ground = f64::NAN;
        let mode = controller.assist().mode;
        let refused = controller.set_assist(AssistSettings { mode, gains });
        prop_assert!(refused.is_err(), "a NaN gain is refused");
    }

    /// θref has no jump at all: after the first knot (which sets the start),
    /// at every knot its value and slope continue exactly, whatever the knots
    /// (value steps included) and their timing.
    #[test]
    fn spline_is_continuous_in_value_and_slope(
        first in -2.0..2.0f64,
        knots in prop::collection::vec((5_000_000u64..15_000_000, -2.0..2.0f64), 1..200),
    ) {
        let mut spline = CausalSpline::new(0.01);
        spline.push(0, first);
        let mut t = 0;
        for (dt, value) in knots {
            t += dt;
            let before = spline.eval(t);
            spline.push(t, value);
            let after = spline.eval(t);
            prop_assert!((before.0 - after.0).abs() < 1e-12, "value jumped {before:?} -> {after:?}");
            prop_assert!((before.1 - after.1).abs() < 1e-9, "slope jumped {before:?} -> {after:?}");
        }
    }

    /// A step in θr's slope: θref stays continuous in value and slope, rounds
    /// the corner within one period, and from two periods after the corner
    /// on is θr delayed by exactly one reference period again. (No causal C¹
    /// curve can stay within one period of a corner it has not seen yet: the
    /// slope at the knot before the corner is fixed before the corner
    /// arrives. The rounding is bounded by 4/27 of |Δslope|·T.)
    #[test]
    fn slope_step_is_smoothed_with_one_period_lag(
        slope_before in -3.0..3.0f64,
        slope_after in -3.0..3.0f64,
        kink_tick in 5..50u64,
    ) {
        let period_ns = 10_000_000u64;
        let period_s = period_ns as f64 * 1e-9;
        let kink_s = (kink_tick * period_ns) as f64 * 1e-9;
        let theta_r = |t_s: f64| {
            if t_s <= kink_s { slope_before * t_s } else { slope_before * kink_s + slope_after * (t_s - kink_s) }
        };
        let rounding = 4.0 / 27.0 * (slope_after - slope_before).abs() * period_s;
        let mut spline = CausalSpline::new(period_s);
        for k in 0..100u64 {
            let t = k * period_ns;
            let before = spline.eval(t);
            spline.push(t, theta_r(t as f64 * 1e-9));
            let after = spline.eval(t);
            if k > 0 {
                prop_assert!((before.0 - after.0).abs() < 1e-12 && (before.1 - after.1).abs() < 1e-9);
            }
            if k < 2 {
                continue;
            }
            for sub in 0..10u64 {
                let tq = t + sub * period_ns / 10;
                let tq_s = tq as f64 * 1e-9;
                let (y, _) = spline.eval(tq);
                let delayed = theta_r(tq_s - period_s);
                if tq_s >= kink_s + 2.0 * period_s {
                    prop_assert!((y - delayed).abs() < 1e-9, "θref {y} is not θr(t − T) = {delayed} at {tq}");
                } else {
                    prop_assert!((y - delayed).abs() <= rounding + 1e-9, "θref {y} vs θr(t − T) = {delayed} at {tq}: beyond the corner rounding {rounding}");
                }
            }
        }
    }

    /// The PID output never leaves its limits, whatever the gains and inputs.
    #[test]
    fn pid_output_stays_within_limits(
        kp in 0.0..200.0f64, ki in 0.0..200.0f64, kd in 0.0..5.0f64, kff in 0.0..2.0f64,
        limit in 0.1..30.0f64, integral_limit in 0.0..30.0f64,
        inputs in prop::collection::vec((1u64..50_000_000, -10.0..10.0f64, -50.0..50.0f64, -10.0..10.0f64), 1..300),
    ) {
        let config = PidConfig { kp, ki, kd, kff, output_limit_rad_s: limit, integral_limit_rad_s: integral_limit, ..Default::default() };
        let mut pid = Pid::new(config).unwrap();
        pid.enable(0, 0.0, 0.0, 0.0, 0.0);
        let mut t = 0;
        for (dt, reference, rate, position) in inputs {
            t += dt;
            let out = pid.update(t, reference, rate, position);
            prop_assert!(out.output_rad_s.abs() <= limit, "{out:?}");
            prop_assert!(out.i.abs() <= integral_limit + 1e-12);
        }
    }

    /// A fault brings every command to zero assistance within the ramp time,
    /// and no command ever exceeds the PID limit.
    #[test]
    fn a_fault_releases_the_motors_within_the_ramp(
        fault_kind in 0..6usize,
        fault_leg in 0..2usize,
        fault_at_s in 6.0..12.0f64,
        ramp_ms in 0.0..500.0f64,
        limit in 1.0..20.0f64,
    ) {
        let config = ControllerConfig {
            safety: SafetyConfig {
                ramp_time_ms: ramp_ms,
                release_bound_ms: (ramp_ms + 100.0).max(500.0),
                ..Default::default()
            },
            pid: PidConfig { output_limit_rad_s: limit, ..Default::default() },
            ..Default::default()
        };
        let mut controller = Controller::new(config).unwrap();
        let mut rig = Rig::new(100.0, 1.0);
        // Faults appear in the inputs from the first tick at or after this time.
        let fault_ns = (fault_at_s * 100.0).ceil() as u64 * 10_000_000;
        let mut armed = false;
        let mut assisted = false;
        while rig.t_ns < fault_ns + 2_000_000_000 {
            let mut imu = [Some(rig.imu(0)), Some(rig.imu(1))];
            let mut motor = [Some(rig.motor(0)), Some(rig.motor(1))];
            let faulty = rig.t_ns >= fault_ns;
            if faulty {
                match fault_kind {
                    0 => imu[fault_leg].as_mut().unwrap().hip_flexion_rad = f64::NAN,
                    1 => motor[fault_leg].as_mut().unwrap().fault = MotorFault::OverCurrent,
                    2 => motor[fault_leg].as_mut().unwrap().temperature_c = 120.0,
                    3 => motor[fault_leg].as_mut().unwrap().velocity_rad_s = f64::INFINITY,
                    4 => controller.report_external_fault(),
                    // A corrupt time stamp: the oscillator's loop over it
                    // once never ended (issue 35).
                    _ => imu[fault_leg].as_mut().unwrap().t_ns = u64::MAX,
                }
            }
            let classes = [classification(rig.t_ns, 1, 0.9)];
            let out = controller.tick(&TickInput { t_ns: rig.t_ns, imu, motor, classifications: &classes });
            if !armed && rig.t_ns > 500_000_000 {
                armed = controller.arm().is_ok();
            }
            for c in &out.commands {
                prop_assert!(command_velocity(c).abs() <= limit, "{c:?} over the limit {limit}");
                if !faulty && armed && !c.is_release() {
                    assisted = true;
                }
            }
            if faulty && rig.t_ns >= fault_ns + (ramp_ms * 1e6).ceil() as u64 {
                prop_assert!(out.commands.iter().all(|c| c.is_release()), "at {} ns, {:?} after the ramp", rig.t_ns, out.commands);
                prop_assert_eq!(out.safety.state, SafetyState::Released);
            }
            rig.step(&out.commands);
        }
        prop_assert!(assisted, "the controller never assisted before the fault");
        prop_assert_eq!(controller.safety_state(), SafetyState::Released);
    }
}
