//! `exohal ak60 decode` and `exohal ak60 encode`: candump logs in, one JSON
//! object per frame out, every line it does not understand reported with
//! its number; commands out as `cansend` takes them; and logs written by
//! python-can read back. `exohal ak60 probe` against `exohal emulate ak60`
//! over slcan on a pseudo-terminal, and the emulated profile driving two
//! emulated drives through the real driver, faults included.

use crate::common;

use common::{
    emulated_rejects, exohal, exosuit_section, python, python_has, read_json, succeeded, temp,
};
use std::io::{BufRead, BufReader};
use std::process::Command;

/// `exohal emulate ak60 ARGS` on a pseudo-terminal; stopped when dropped.
struct Emulator {
    child: std::process::Child,
    port: String,
}

impl Emulator {
    fn start(args: &[&str]) -> Emulator {
        let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
            .args(["emulate", "ak60"])
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut port = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut port)
            .unwrap();
        let port = port.trim().to_string();
        assert!(port.starts_with("/dev/pts/"), "{port:?}");
        Emulator { child, port }
    }

    fn bus(&self) -> String {
        format!("slcan:{}", self.port)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let _ = self.child.wait();
    }
}

const LOG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ak60-candump.log");

fn decode(args: &[&str]) -> (Vec<serde_json::Value>, String) {
    let mut all = vec!["ak60", "decode"];
    all.extend_from_slice(args);
    let out = exohal(&all);
    let stdout = succeeded(&out);
    let frames = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    (frames, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn decodes_servo_frames_and_reports_every_other_line_by_number() {
    let (frames, stderr) = decode(&[LOG]);
    let lines: Vec<u64> = frames.iter().map(|f| f["line"].as_u64().unwrap()).collect();
    assert_eq!(lines, [1, 2, 3, 4, 11], "{stderr}");
    // The real bring-up frame: driver 3 at 7.5° of the output, 33 °C.
    let fb = &frames[0];
    assert_eq!(fb["kind"], "servo_feedback");
    assert_eq!(fb["driver_id"], 3);
    assert!((fb["position_rad"].as_f64().unwrap() - 7.5f64.to_radians()).abs() < 1e-12);
    assert_eq!(fb["temperature_c"], 33.0);
    assert_eq!(fb["error_name"], "none");
    assert_eq!(fb["t_s"], 1_700_000_000.000_1);
    // The manual's worked examples, read back.
    assert_eq!(frames[1]["kind"], "position");
    assert!((frames[1]["position_rad"].as_f64().unwrap() - 600f64.to_radians()).abs() < 1e-9);
    assert_eq!(frames[2]["kind"], "position_speed");
    assert_eq!(frames[3]["current_a"], 4.0);
    assert_eq!(frames[4]["kind"], "mit_v3_command");
    for n in [5, 6, 7, 8, 9] {
        assert!(
            stderr.contains(&format!("line {n}: ")),
            "line {n} reported: {stderr}"
        );
    }
    assert!(stderr.contains("8 bytes, not 4"), "{stderr}");
    assert!(
        stderr.contains("5 frames decoded, 5 lines or frames not understood"),
        "{stderr}"
    );
}

#[test]
fn mit_mode_reads_legacy_frames_and_rotor_side_feedback_divides_by_the_gearbox() {
    let (frames, stderr) = decode(&["--mode", "mit", LOG]);
    let kinds: Vec<&str> = frames.iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert_eq!(
        kinds,
        [
            "servo_feedback",
            "position",
            "position_speed",
            "current",
            "mit_special",
            "mit_reply",
            "mit_v3_command"
        ],
        "{stderr}"
    );
    let reply = &frames[5];
    assert_eq!(
        reply["driver_id"], 3,
        "byte 0 names the driver of a reply on id 0"
    );
    assert_eq!(reply["temperature_c"], 65.0);
    assert!(
        stderr.contains("line 9: ") && stderr.contains("beyond a driver id"),
        "another node's frame: {stderr}"
    );
    let (frames, _) = decode(&["--position-side", "rotor", LOG]);
    assert!((frames[0]["position_rad"].as_f64().unwrap() - 1.25f64.to_radians()).abs() < 1e-12);
    let (frames, _) = decode(&["--mode", "mit", "--temperature", "offset40", LOG]);
    assert_eq!(frames[5]["temperature_c"], 25.0);
}

#[test]
fn encode_prints_the_manuals_frames() {
    let p600 = 600f64.to_radians().to_string();
    let p1000 = 1000f64.to_radians().to_string();
    let v = (10_000.0 * 2.0 * std::f64::consts::PI / (60.0 * 14.0 * 6.0)).to_string();
    for (args, expected) in [
        (
            vec![
                "--mode",
                "servo",
                "--id",
                "0x68",
                &format!("position_rad={p600}"),
            ],
            "00000468#005B8D80",
        ),
        (
            vec![
                "--mode",
                "servo",
                "--id",
                "104",
                &format!("position_rad={p1000}"),
                &format!("velocity_rad_s={v}"),
                &format!("acceleration_rad_s2={v}"),
            ],
            "00000668#0098968003E803E8",
        ),
        (
            vec!["--mode", "servo", "--id", "0x68", "current_a=4"],
            "00000168#00000FA0",
        ),
        (
            vec!["--mode", "servo", "--id", "3", "origin=temporary"],
            "00000503#00",
        ),
        (
            vec!["--mode", "mit", "--id", "1", "special=exit"],
            "001#FFFFFFFFFFFFFFFD",
        ),
        (vec!["--mode", "mit", "--id", "1"], "001#8000800000000800"),
    ] {
        let mut all = vec!["ak60", "encode"];
        all.extend(args.iter().copied());
        let out = succeeded(&exohal(&all));
        assert_eq!(out.trim(), expected, "{args:?}");
    }
}

#[test]
fn encode_names_what_is_wrong() {
    for (args, needle) in [
        (
            vec!["--mode", "servo", "--id", "1", "current_a=61"],
            "current_a = 61 is outside -60 to 60",
        ),
        (
            vec!["--mode", "servo", "--id", "1", "current_a=4", "kp=3"],
            "kp: not a field",
        ),
        (
            vec!["--mode", "servo", "--id", "1", "warp=9"],
            "servo mode takes one of",
        ),
        (
            vec![
                "--mode",
                "mit",
                "--firmware",
                "v3",
                "--id",
                "1",
                "special=enter",
            ],
            "no special frames",
        ),
        (
            vec!["--mode", "mit", "--id", "1", "kp=x"],
            "kp=x: not a number",
        ),
        (
            vec!["--mode", "servo", "--id", "0x1FF", "current_a=1"],
            "driver id",
        ),
    ] {
        let mut all = vec!["ak60", "encode"];
        all.extend(args.iter().copied());
        let out = exohal(&all);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn reads_a_log_written_by_python_can() {
    if !python_has("can", "python-can") {
        return;
    }
    let python = python();
    let encoded: Vec<String> = [
        vec!["--mode", "servo", "--id", "2", "velocity_rad_s=3.5"],
        vec![
            "--mode",
            "mit",
            "--id",
            "2",
            "position_rad=0.5",
            "kp=20",
            "kd=1",
            "torque_nm=-2",
        ],
        vec![
            "--mode",
            "mit",
            "--firmware",
            "v3",
            "--id",
            "2",
            "velocity_rad_s=-4",
        ],
    ]
    .iter()
    .map(|args| {
        let mut all = vec!["ak60", "encode"];
        all.extend(args.iter().copied());
        succeeded(&exohal(&all)).trim().to_string()
    })
    .collect();
    let log = temp("ak60", "python-can.log");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/python_can_candump.py"
    );
    let out = Command::new(&python)
        .arg(script)
        .arg(&log)
        .args(&encoded)
        .output()
        .unwrap();
    succeeded(&out);
    let (frames, stderr) = decode(&["--mode", "mit", log.to_str().unwrap()]);
    assert_eq!(frames.len(), 3, "{stderr}");
    assert!(
        (frames[0]["velocity_rad_s"].as_f64().unwrap() - 3.5).abs() < 2e-3,
        "{}",
        frames[0]
    );
    assert_eq!(frames[1]["kind"], "mit_command");
    assert!(
        (frames[1]["kp"].as_f64().unwrap() - 20.0).abs() < 0.13,
        "{}",
        frames[1]
    );
    assert!(
        (frames[1]["torque_nm"].as_f64().unwrap() + 2.0).abs() < 0.008,
        "{}",
        frames[1]
    );
    assert!(
        (frames[2]["velocity_rad_s"].as_f64().unwrap() + 4.0).abs() < 0.03,
        "{}",
        frames[2]
    );
    assert_eq!(frames[2]["interface"], "can0");
}

#[test]
fn python_cans_slcan_interface_drives_the_emulated_motor() {
    if !python_has("can", "python-can") {
        return;
    }
    let emulator = Emulator::start(&["--id", "3"]);
    let port = emulator.port.clone();
    let speed = succeeded(&exohal(&[
        "ak60",
        "encode",
        "--mode",
        "servo",
        "--id",
        "3",
        "velocity_rad_s=6",
    ]));
    let python = python();
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/python_can_slcan.py"
    );
    let out = Command::new(&python)
        .args([script, &port, "0.8", speed.trim()])
        .output()
        .unwrap();
    drop(emulator);
    let received = succeeded(&out);
    let feedback: Vec<_> = received
        .lines()
        .map(|l| exohal_hal::transport::can::parse_frame(l).unwrap())
        .map(|f| {
            exohal_ak60::servo::decode_feedback(&f, exohal_ak60::servo::PositionSide::Output)
                .unwrap()
        })
        .collect();
    assert!(
        feedback.len() >= 25,
        "about 50 Hz for 0.8 s: {}",
        feedback.len()
    );
    assert!(feedback.iter().all(|f| f.driver_id == 3));
    let last = feedback.last().unwrap();
    assert!(
        (last.velocity_rad_s - 6.0).abs() < 0.2,
        "the motor follows the speed command: {last:?}"
    );
}

fn probe(bus: &str, args: &[&str]) -> std::process::Output {
    let mut all = vec!["ak60", "probe", bus, "--json", "--listen-ms", "600"];
    all.extend_from_slice(args);
    exohal(&all)
}

#[test]
fn probe_reports_a_servo_drive_its_feedback_rate_and_leaves_it_still() {
    let emulator = Emulator::start(&["--id", "0x21"]);
    let out = probe(&emulator.bus(), &["--id", "0x21"]);
    let report: serde_json::Value = serde_json::from_str(succeeded(&out).trim()).unwrap();
    assert_eq!(report["driver_id"], 0x21);
    assert_eq!(report["firmware"], "servo");
    let hz = report["feedback_hz"].as_f64().unwrap();
    assert!(
        (40.0..=60.0).contains(&hz),
        "the drive uploads at 50 Hz: {hz}"
    );
    assert_eq!(report["fault"], "no_fault");
    assert_eq!(report["velocity_rad_s"], 0.0, "a probe commands no motion");
    assert_eq!(report["temperature_c"], 25.0);
}

#[test]
fn probe_speaks_legacy_and_v3_mit() {
    for (mode, args) in [
        ("mit", vec!["--mode", "mit"]),
        ("mit-v3", vec!["--mode", "mit", "--firmware", "v3"]),
    ] {
        let emulator = Emulator::start(&["--id", "4", "--mode", mode]);
        let mut all = vec!["--id", "4"];
        all.extend(args);
        let out = probe(&emulator.bus(), &all);
        let report: serde_json::Value = serde_json::from_str(succeeded(&out).trim()).unwrap();
        let hz = report["feedback_hz"].as_f64().unwrap();
        let expected = if mode == "mit" { 100.0 } else { 50.0 };
        assert!(
            (hz - expected).abs() < expected * 0.25,
            "{mode}: {hz} Hz, expected about {expected} (a reply per release, or the upload)"
        );
        // At rest, within one LSB of the reply's 12-bit velocity (90/4095
        // rad/s) and 16-bit position fields.
        assert!(
            report["velocity_rad_s"].as_f64().unwrap().abs() < 0.023
                && report["position_rad"].as_f64().unwrap().abs() < 0.001,
            "{mode}: released, the shaft stays put: {report}"
        );
    }
}

#[test]
fn probe_of_a_silent_id_says_what_to_check_and_which_ids_answered() {
    let emulator = Emulator::start(&["--id", "3"]);
    let out = probe(&emulator.bus(), &["--id", "5"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for needle in [
        "0x2905",
        "driver id(s) 3",
        "UART cable",
        "periodic status upload",
    ] {
        assert!(err.contains(needle), "{needle:?}: {err}");
    }
    let out = exohal(&["ak60", "probe", "exohal-no-can9", "--id", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("exohal-no-can9: cannot open"), "{err}");
}

/// `exohal run --profile emulated` for `seconds` with `sets`; the JSON
/// summary when it succeeded.
fn run_emulated(seconds: &str, sets: &[&str]) -> (std::process::Output, Option<serde_json::Value>) {
    static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let json = temp("ak60", &format!("run-{n}.json"));
    let mut args = vec![
        "run",
        "--profile",
        "emulated",
        "--duration",
        seconds,
        "--json",
        json.to_str().unwrap(),
    ];
    for set in sets {
        args.extend(["--set", set]);
    }
    let out = exohal(&args);
    let summary = json.exists().then(|| read_json(&json));
    (out, summary)
}

#[test]
fn the_emulated_profile_drives_both_emulated_motors_through_the_driver() {
    let (out, summary) = run_emulated("5", &[]);
    succeeded(&out);
    let summary = summary.unwrap();
    for leg in ["left", "right"] {
        // Tracking is computed from the driver's feedback: a driver that
        // lost frames, confused the ids or flipped a sign would not track.
        let rms = summary["tracking_rms_rad"][leg].as_f64().unwrap();
        assert!(rms > 0.01 && rms < 0.35, "{leg}: {rms} rad RMS");
        assert!(
            summary["time_in_gain_s"][leg]["released"].as_f64().unwrap() < 0.5,
            "{}",
            summary["time_in_gain_s"]
        );
    }
    assert_eq!(summary["safety_events"], serde_json::json!([]));
}

#[test]
fn a_drive_error_code_is_a_safety_event_and_assistance_ends() {
    // Written with the old spelling of `over-current`: still read, with a
    // warning that names the new one.
    let (out, summary) = run_emulated("4", &[r#"motor.left.emulator.faults=["overcurrent=2"]"#]);
    succeeded(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("motor.left.emulator.faults") && err.contains("\"over-current=2\""),
        "{err}"
    );
    let summary = summary.unwrap();
    let events = summary["safety_events"].as_array().unwrap();
    let event = events
        .iter()
        .find(|e| {
            e["faults"]
                .as_str()
                .unwrap()
                .contains("motor-drive-fault (left)")
        })
        .unwrap_or_else(|| panic!("{events:?}"));
    let t = event["t_s"].as_f64().unwrap();
    assert!(
        (2.0..2.2).contains(&t),
        "within a feedback period of the fault: {t}"
    );
    for leg in ["left", "right"] {
        let released = summary["time_in_gain_s"][leg]["released"].as_f64().unwrap();
        assert!(released > 1.5, "{leg}: released {released} s");
    }
}

#[test]
fn a_silent_drive_or_a_bus_off_stops_assistance_and_fails_the_run_naming_it() {
    for (fault, needles) in [
        (
            "silent=1.5",
            vec!["motor.left", "no feedback for", "feedback_timeout_ms = 100"],
        ),
        ("bus-off=1.5", vec!["bus-off", "emulated-can0"]),
    ] {
        let set = format!("motor.left.emulator.faults=[\"{fault}\"]");
        let (out, _) = run_emulated("4", &[&set]);
        assert!(!out.status.success(), "{fault}");
        let err = String::from_utf8_lossy(&out.stderr);
        for needle in needles {
            assert!(err.contains(needle), "{fault}: {needle:?} in {err}");
        }
    }
}

#[test]
fn bad_ak60_keys_are_named() {
    emulated_rejects(&[
        ("motor.left.id=0", "id"),
        ("motor.left.bus=\"/dev/ttyACM0\"", "slcan:/dev/ttyACM0"),
        ("motor.right.mode=\"torque\"", "mode"),
        ("motor.right.mit_kd=50", "mit_kd"),
        ("motor.left.emulator.faults=[\"warp=1\"]", "faults"),
    ]);
}

#[test]
fn the_exosuit_profile_names_the_ak60_on_can0_for_both_legs() {
    let mut ids = Vec::new();
    for leg in ["left", "right"] {
        let section = exosuit_section(
            &format!("motor.{leg}"),
            "ak60",
            exohal_hal::DeviceKind::Motor,
        );
        assert_eq!(section["bus"].as_str(), Some("can0"));
        ids.push(section["id"].as_integer().unwrap());
    }
    assert_ne!(ids[0], ids[1], "two drives on one bus need two ids");
}

#[test]
fn decode_takes_the_firmware_variant_from_a_profile_and_flags_override_it() {
    let profile = temp("ak60", "rotor.toml");
    std::fs::write(
        &profile,
        "[motor.left]\nplugin = \"ak60\"\nbus = \"can0\"\nid = 3\nfeedback_position = \"rotor\"\n\
         [motor.right]\nplugin = \"sim\"\n",
    )
    .unwrap();
    let p = profile.to_str().unwrap();
    let (frames, _) = decode(&["--profile", p, LOG]);
    let rad = frames[0]["position_rad"].as_f64().unwrap();
    assert!(
        (rad - 7.5f64.to_radians() / 6.0).abs() < 1e-12,
        "rotor side: {rad}"
    );
    let (frames, _) = decode(&["--profile", p, "--position-side", "output", LOG]);
    let rad = frames[0]["position_rad"].as_f64().unwrap();
    assert!(
        (rad - 7.5f64.to_radians()).abs() < 1e-12,
        "the flag wins: {rad}"
    );
    let out = exohal(&["ak60", "decode", "--profile", p, "--motor", "right", LOG]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("[motor.right]") && err.contains("\"sim\""),
        "{err}"
    );
    // The shipped exosuit profile loads for this even before its camera
    // driver exists.
    let (frames, _) = decode(&["--profile", "exosuit", LOG]);
    assert_eq!(frames.len(), 5);
}

#[test]
fn the_emulated_profile_runs_legacy_mit_drives_too() {
    // Legacy MIT drives answer only commands: the driver's watchdog must
    // not count the time the other devices take to start.
    let (out, summary) = run_emulated(
        "3",
        &[
            "motor.left.mode=\"mit\"",
            "motor.right.mode=\"mit\"",
            "motor.right.mit_framing=\"v3\"",
        ],
    );
    succeeded(&out);
    let summary = summary.unwrap();
    for leg in ["left", "right"] {
        let rms = summary["tracking_rms_rad"][leg].as_f64().unwrap();
        assert!(rms > 0.005 && rms < 0.35, "{leg}: {rms} rad RMS");
    }
    assert_eq!(summary["safety_events"], serde_json::json!([]));
}
