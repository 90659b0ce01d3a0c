//! The run session driven as a live console or a test would drive it: no
//! terminal, no signal, only its [`Operator`] and its report.

use exohal::builtin::registry;
use exohal_hal::{Operator, Pacing, RunReport, load_profile, run_session};

/// A simulated run of `seconds` with `sets`, whose operator `steer` is told
/// the share of the run done about once a second of run time.
fn session(seconds: f64, sets: &[&str], steer: impl Fn(&Operator, f64)) -> RunReport {
    let registry = registry();
    let mut sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    sets.push(format!("run.duration_s={seconds}"));
    let profile = load_profile("sim", &sets, &registry, None).unwrap();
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
    let profile = load_profile(
        "sim",
        &["replay.file=run.mcap".to_string()],
        &registry,
        None,
    );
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
