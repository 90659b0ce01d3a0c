//! `exohal eval` on a recording whose content is known: every figure is
//! worked out by hand below and compared with what eval reports.

use exohal_core::control::{FaultSet, SafetyState, SafetyTelemetry};
use exohal_core::{
    CalibrationStatus, Classification, Frame, ImuSample, LegTelemetry, MotorCommand, PixelFormat,
    Terrain, TickInput, TickOutput,
};
use exohal_hal::record::{RecordMode, Recorder, TickEvents, TickView};
use std::f64::consts::TAU;
use std::path::PathBuf;

use crate::common;
use common::exohal;

fn temp(name: &str) -> PathBuf {
    common::temp("eval", name)
}

/// 20 s at 100 Hz: level ground for 10 s, then incline stairs, walked at
/// 1.2 m/s with one stride per second per leg. The left leg's steps start
/// at 0.25 + k s, the right's at 0.75 + k s. Every step is decided as its
/// truth except the left step starting at 9.25 s (truth LG: 0.75 s of it is
/// level), decided IS. The hip velocity is 2 sin(2π t) rad/s. Frames at
/// 10 Hz are classified as their truth, except every fifth level-ground
/// frame, answered IS.
fn known_recording(name: &str) -> PathBuf {
    known_recording_with(name, true, None)
}

/// [`known_recording`], with or without the distance walked, and with
/// `profile` (TOML) as the recorded profile.
fn known_recording_with(name: &str, distance: bool, profile: Option<&str>) -> PathBuf {
    let path = temp(name);
    let metadata: Vec<(&str, std::collections::BTreeMap<String, String>)> = profile
        .map(|toml| {
            (
                exohal_hal::record::PROFILE_METADATA,
                std::collections::BTreeMap::from([("toml".to_string(), toml.to_string())]),
            )
        })
        .into_iter()
        .collect();
    let recorder = Recorder::create(&path, RecordMode::BackPressure, 64, &metadata).unwrap();
    let sink = recorder.sink();
    let truth_at = |t: f64| {
        if t < 10.0 {
            Terrain::LevelGround
        } else {
            Terrain::InclineStairs
        }
    };
    let mut decided = [Terrain::LevelGround; 2];
    let mut frame_index = 0u64;
    for k in 0..=2000u64 {
        let t_ns = k * 10_000_000;
        let t = t_ns as f64 * 1e-9;
        let mut classifications = Vec::new();
        if k % 10 == 0 {
            let truth = truth_at(t);
            sink.frame(&Frame {
                t_ns,
                width: 8,
                height: 8,
                format: PixelFormat::Rgb8,
                data: vec![128; 8 * 8 * 3],
                truth: Some(truth),
                truth_changes: None,
            });
            let level_frames = frame_index;
            let terrain = if truth == Terrain::LevelGround && level_frames % 5 == 4 {
                Terrain::InclineStairs
            } else {
                truth
            };
            classifications.push(Classification {
                t_ns,
                terrain,
                confidence: 0.9,
                probabilities: [0.0; 3],
            });
            frame_index += 1;
        }
        let mut legs = [LegTelemetry::default(); 2];
        for (leg, offset) in [(0usize, 25u64), (1, 75)] {
            let step_start = k >= offset && (k - offset) % 100 == 0;
            if step_start {
                // Right when the step ends, where the swing lands.
                decided[leg] = truth_at(t + 0.9);
                if leg == 0 && k == 825 {
                    decided[leg] = Terrain::InclineStairs;
                }
            }
            legs[leg].step_start = step_start;
            legs[leg].decided = decided[leg];
            legs[leg].gain_class = decided[leg];
            legs[leg].phase_rad = (t * TAU) % TAU;
        }
        let imu = std::array::from_fn(|_| {
            Some(ImuSample {
                t_ns,
                hip_flexion_rad: 0.0,
                hip_velocity_rad_s: 2.0 * (TAU * t).sin(),
                calibration: CalibrationStatus::FULL,
            })
        });
        let input = TickInput {
            t_ns,
            imu,
            motor: [None; 2],
            classifications: &classifications,
        };
        let output = TickOutput {
            t_ns,
            commands: [MotorCommand::Release; 2],
            legs,
            safety: SafetyTelemetry {
                state: SafetyState::Active,
                scale: 1.0,
                active: FaultSet::default(),
                new: FaultSet::default(),
                latched: FaultSet::default(),
                trip_ns: None,
                vision_ok: true,
                standing: false,
            },
            rejected_classifications: 0,
        };
        let truth = truth_at(t);
        sink.tick(&TickView {
            input: &input,
            output: &output,
            truth: [Some(truth), Some(truth)],
            distance_m: distance.then_some(1.2 * t),
            events: TickEvents::default(),
            sent: output
                .commands
                .map(|c| Some(exohal_core::SentCommand::as_given(c))),
        });
    }
    drop(sink);
    recorder.finish().unwrap();
    path
}

fn close(a: &serde_json::Value, expected: f64, tolerance: f64, what: &str) {
    let a = a.as_f64().unwrap_or_else(|| panic!("{what}: {a}"));
    assert!(
        (a - expected).abs() <= tolerance,
        "{what}: {a}, expected {expected}"
    );
}

#[test]
fn eval_reports_the_known_figures() {
    let recording = known_recording("known.mcap");
    // Gas-analyser data: rest before the walk, then a level and a stairs
    // plateau (mL/min).
    let csv = temp("k5.csv");
    let mut rows = String::from("t_s,VO2,VCO2,HR\n");
    for i in -60..0 {
        rows += &format!("{i},300,250,70\n");
    }
    for i in 0..20 {
        let (vo2, vco2) = if i < 10 { (900, 750) } else { (1500, 1300) };
        rows += &format!("{}.5,{vo2},{vco2},100\n", i);
    }
    std::fs::write(&csv, rows).unwrap();
    let json = temp("eval.json");
    let plots = temp("plots");
    let out = exohal(&[
        "eval",
        recording.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
        "--metabolic",
        csv.to_str().unwrap(),
        "--mass",
        "70",
        "--rest",
        "-60:-1",
    ]);
    common::succeeded(&out);
    let e = common::read_json(&json);

    // Left: starts 0.25 .. 19.25 (20), the last never closed: 19 scored;
    // right: 0.75 .. 19.75, 19 scored.
    assert_eq!(e["steps"], serde_json::json!({"left": 19, "right": 19}));
    // Truth of a step is the terrain under it when it ends (where its
    // swing landed): left steps from 0.25 to 8.25 are LG (9), 9.25 .. 18.25
    // IS (10: the one at 9.25 is 0.75 s on LG, then lands on the stairs at
    // 10.0); right steps 0.75 .. 8.75 LG (9), 9.75 .. 18.75 IS (10). One LG
    // step (left, 8.25) was decided IS.
    assert_eq!(
        e["confusion"],
        serde_json::json!([[20, 0, 0], [1, 17, 0], [0, 0, 0]])
    );
    close(
        &e["step_precision"]["IS"],
        20.0 / 21.0,
        1e-12,
        "IS precision",
    );
    close(&e["step_precision"]["LG"], 1.0, 1e-12, "LG precision");
    assert!(e["step_precision"]["DS"].is_null());
    // LG -> IS once per leg: the left's step before (8.25, decided IS) is
    // wrong, the right's (8.75) right; both steps after are right.
    let t = &e["transition_accuracy"]["LG->IS"];
    assert_eq!(t["count"], 2);
    close(&t["before"], 0.5, 1e-12, "before");
    close(&t["after"], 1.0, 1e-12, "after");

    // Frames: 100 LG (every fifth answered IS: 20), 101 IS (t = 10.0 .. 20.0).
    assert_eq!(
        e["frame_confusion"],
        serde_json::json!([[101, 0, 0], [20, 80, 0], [0, 0, 0]])
    );
    close(
        &e["frame_precision"]["IS"],
        101.0 / 121.0,
        1e-12,
        "frame IS",
    );
    close(&e["frame_precision"]["LG"], 1.0, 1e-12, "frame LG");

    // Segments: one stride per second per leg is 120 steps/min; the hip
    // velocity 2 sin(2πt) peaks at 2 rad/s within every stride.
    for class in ["LG", "IS"] {
        let g = &e["segments"][class];
        close(&g["cadence_steps_per_min"], 120.0, 1e-9, "cadence");
        close(&g["peak_swing_velocity_rad_s"], 2.0, 1e-3, "peak");
        assert!(g["sparc"].as_f64().unwrap() < -1.0, "{g}");
        close(&g["time_s"], 10.0, 0.011, "time");
        close(&g["distance_m"], 12.0, 0.013, "distance");
    }
    // Péronnet and Massicotte: rest 16.89·5 + 4.84·250/60 W.
    let rest = 16.89 * 300.0 / 60.0 + 4.84 * 250.0 / 60.0;
    close(&e["rest_metabolic_w"], rest, 1e-9, "rest");
    let lg = 16.89 * 900.0 / 60.0 + 4.84 * 750.0 / 60.0 - rest;
    let is = 16.89 * 1500.0 / 60.0 + 4.84 * 1300.0 / 60.0 - rest;
    close(&e["segments"]["LG"]["net_metabolic_w"], lg, 1e-9, "LG net");
    close(&e["segments"]["IS"]["net_metabolic_w"], is, 1e-9, "IS net");
    let cot = |p: f64, g: &serde_json::Value| {
        let v = g["distance_m"].as_f64().unwrap() / g["time_s"].as_f64().unwrap();
        p / (70.0 * 9.80665 * v)
    };
    close(
        &e["segments"]["LG"]["cost_of_transport"],
        cot(lg, &e["segments"]["LG"]),
        1e-9,
        "LG CoT",
    );

    for name in ["terrain.png", "phase.png", "confusion.png", "sparc.png"] {
        let bytes = std::fs::read(plots.join(name)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
        assert!(bytes.len() > 5_000, "{name} is {} bytes", bytes.len());
    }
}

#[test]
fn bad_metabolic_input_is_named() {
    let recording = known_recording("known-bad-csv.mcap");
    let csv = temp("bad.csv");
    std::fs::write(&csv, "t_s,VO2,VCO2\n0,300,250\n1,abc,250\n").unwrap();
    let out = exohal(&[
        "eval",
        recording.to_str().unwrap(),
        "--metabolic",
        csv.to_str().unwrap(),
        "--mass",
        "70",
        "--rest",
        "0:1",
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("bad.csv:3: column VO2: \"abc\" is not a number"),
        "{stderr}"
    );
}

#[test]
fn without_a_recorded_distance_the_profiles_course_gives_it() {
    // A real run records no distance; its profile says what was walked.
    let course = r#"
[course]
segments = [
  { kind = "level", length_m = 15.0 },
  { kind = "stairs-up", steps = 30, rise_m = 0.18, tread_m = 0.3 },
]
"#;
    let recording = known_recording_with("course.mcap", false, Some(course));
    let json = temp("course.json");
    let out = exohal(&[
        "eval",
        recording.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    common::succeeded(&out);
    let e = common::read_json(&json);
    close(&e["segments"]["LG"]["distance_m"], 15.0, 1e-12, "LG");
    close(&e["segments"]["IS"]["distance_m"], 9.0, 1e-12, "IS");
    close(&e["segments"]["DS"]["distance_m"], 0.0, 1e-12, "DS");

    // And with neither, the distance is unknown rather than made up.
    let bare = known_recording_with("bare.mcap", false, None);
    let json = temp("bare.json");
    let out = exohal(&[
        "eval",
        bare.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let e = common::read_json(&json);
    assert!(e["segments"]["LG"]["distance_m"].is_null());
}
