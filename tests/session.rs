//! The run session driven as a live console or a test would drive it: no
//! terminal, no signal, only its [`Operator`] and its report.

use exohal::builtin::registry;
use exohal_hal::{Operator, Pacing, RunReport, run_session};

/// A simulated run of `seconds` with `sets`, whose operator `steer` is told
/// the share of the run done about once a second of run time.
fn session(seconds: f64, sets: &[&str], steer: impl Fn(&Operator, f64)) -> RunReport {
    let registry = registry();
    let mut sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    sets.push(format!("run.duration_s={seconds}"));
    let profile = registry.load_profile("sim", &sets, None).unwrap();
    let operator = Operator::new();
    let console = operator.clone();
    run_session(
        &profile,
        &registry,
        Pacing::Virtual,
        &operator,
        &mut |share| steer(&console, share),
    )
    .unwrap()
}

fn events(report: &RunReport) -> Vec<(f64, String)> {
    report
        .safety_events
        .iter()
        .map(|e| (e.t_s, e.faults.clone()))
        .collect()
}

#[test]
fn after_a_fault_assistance_stays_off_until_the_operator_re_arms() {
    // A speed limit the motors exceed as soon as they assist: a fault that
    // clears once they are released.
    let limit = "safety.max_motor_velocity_rad_s=0.5";
    let never = session(4.0, &[limit], |_, _| {});
    let asked = session(4.0, &[limit], |operator, share| {
        if share >= 0.5 {
            operator.rearm();
        }
    });
    let first_fault = |r: &RunReport| {
        events(r)
            .into_iter()
            .find(|(_, f)| f.contains("motor-overspeed"))
            .expect("an overspeed fault")
            .0
    };
    assert!(first_fault(&never) < 2.0 && first_fault(&asked) < 2.0);
    assert!(
        !events(&never).iter().any(|(_, f)| f == "re-armed"),
        "{:?}",
        events(&never)
    );
    let rearmed = events(&asked)
        .into_iter()
        .find(|(_, f)| f == "re-armed")
        .unwrap_or_else(|| panic!("re-armed on request: {:?}", events(&asked)));
    assert!((2.0..2.1).contains(&rearmed.0), "{rearmed:?}");
    // Re-armed, it assisted again (and overspeeds again): more time under
    // a gain than the run left released.
    let assisted = |r: &RunReport| {
        let g = &r.time_in_gain_s["left"];
        g.incline_stairs + g.level_ground + g.decline_stairs
    };
    assert!(
        assisted(&asked) > assisted(&never),
        "{} vs {}",
        assisted(&asked),
        assisted(&never)
    );
}

#[test]
fn the_operator_stops_a_run_which_ends_released_and_interrupted() {
    let report = session(20.0, &[], |operator, share| {
        if share >= 0.25 {
            operator.stop();
        }
    });
    assert!(report.interrupted);
    assert!(
        (5.0..6.0).contains(&report.duration_s),
        "stopped at 5 s and ramped down: {}",
        report.duration_s
    );
    let stop = events(&report);
    assert!(
        stop.iter()
            .any(|(t, f)| *t >= 5.0 && f.contains("external")),
        "{stop:?}"
    );
}

#[test]
fn a_profile_with_two_worlds_is_refused_naming_both() {
    let registry = registry();
    let profile = registry.load_profile("sim", &["replay.file=run.mcap".to_string()], None);
    let profile = match profile {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let e = run_session(
        &profile,
        &registry,
        Pacing::Virtual,
        &Operator::new(),
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("[world] and [replay]"), "{e}");
}

/// One typed error for every parameter problem: file, line, key, what was
/// expected and what was found, whichever plugin declared the parameter.
#[test]
fn a_bad_parameter_is_one_typed_error_with_its_line() {
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/sim.toml")).unwrap();
    let bad = sim.replace(
        "noise_deg = 0.5\n\n[imu.right]",
        "noise_deg = 99\n\n[imu.right]",
    );
    assert_ne!(bad, sim, "the edit applies");
    let line = bad
        .lines()
        .position(|l| l == "noise_deg = 99")
        .map(|i| i + 1);
    let document = exohal_hal::ProfileDocument::parse("bad.toml", &bad, &[], None).unwrap();
    let e = registry().resolve_profile(document).unwrap_err();
    assert_eq!(e.origin, "bad.toml");
    assert_eq!(e.line, line);
    assert_eq!(e.key.as_deref(), Some("imu.left.noise_deg"));
    let mismatch = e.mismatch.as_deref().expect("expected and found");
    assert_eq!(
        (mismatch.expected.as_str(), mismatch.found.as_str()),
        ("a number in [0, 90]", "99")
    );
    // Parsing alone loads and checks no plugin: the document is fine.
    assert!(exohal_hal::ProfileDocument::parse("bad.toml", &bad, &[], None).is_ok());
}

#[test]
fn the_real_time_rule_is_hal_s_one() {
    use exohal_hal::run::session::RealTimeBecause;
    let registry = registry();
    let sim = registry.load_profile("sim", &[], None).unwrap();
    assert_eq!(
        Pacing::for_profile(&sim, &registry, false),
        (Pacing::Virtual, None)
    );
    let (asked, because) = Pacing::for_profile(&sim, &registry, true);
    assert!(
        matches!(asked, Pacing::RealTime(c) if c.rate_hz == sim.run.rate_hz),
        "{asked:?}"
    );
    assert_eq!(because, None);
    let emulated = registry.load_profile("emulated", &[], None).unwrap();
    let (pacing, because) = Pacing::for_profile(&emulated, &registry, false);
    assert!(matches!(pacing, Pacing::RealTime(_)), "{pacing:?}");
    assert!(
        matches!(&because, Some(RealTimeBecause::Hardware(s)) if s.contains("bno055") || s.contains("ak60")),
        "{because:?}"
    );
    let live = registry
        .load_profile("sim", &["live.address=127.0.0.1:0".to_string()], None)
        .unwrap();
    let (pacing, because) = Pacing::for_profile(&live, &registry, false);
    assert!(matches!(pacing, Pacing::RealTime(_)), "{pacing:?}");
    assert_eq!(
        because,
        Some(RealTimeBecause::Live("127.0.0.1:0".to_string()))
    );
}
