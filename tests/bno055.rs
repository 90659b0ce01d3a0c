//! The BNO055 tools from the command line: `exohal emulate bno055` served on
//! a pseudo-terminal, probed by `exohal bno055 probe` and by Adafruit's
//! CircuitPython driver, and the `emulated` profile running the whole
//! controller on the real driver.

use crate::common;

use common::{
    emulated_rejects, exohal, exosuit_section, python, python_has, read_json, succeeded, temp,
};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// `exohal emulate bno055` in the background; stopped (SIGTERM) on drop.
struct Emulator {
    child: Child,
    path: String,
}

impl Emulator {
    fn start(args: &[&str]) -> Emulator {
        let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
            .args(["emulate", "bno055"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the emulator");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .expect("the emulator's first line");
        let path = line.trim().to_string();
        assert!(
            path.starts_with("/dev/pts/"),
            "first line is the port: {line:?}"
        );
        Emulator { child, path }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let _ = self.child.wait();
    }
}

#[test]
fn probe_reports_chip_self_test_calibration_and_angles_of_the_emulator() {
    let emulator = Emulator::start(&["--seed", "3"]);
    let out = exohal(&[
        "bno055",
        "probe",
        &emulator.path,
        "--json",
        "--samples",
        "4",
    ]);
    let report: serde_json::Value = serde_json::from_str(&succeeded(&out)).expect("JSON");
    assert_eq!(report["port"], emulator.path.as_str());
    assert_eq!(report["chip_id"], "0xA0");
    assert_eq!(
        report["sensor_ids"],
        serde_json::json!(["0xFB", "0x32", "0x0F"])
    );
    assert_eq!(report["software_revision"], "3.17");
    assert_eq!(report["self_test"]["passed"], true);
    let samples = report["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 4);
    for s in samples {
        let q: Vec<f64> = s["quaternion"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-3, "unit quaternion: {q:?}");
        let hip = s["hip_deg"].as_f64().unwrap();
        assert!((-40.0..80.0).contains(&hip), "a walking hip: {hip}");
        assert!(s["calibration"]["gyro"].as_u64().unwrap() <= 3);
    }
    // The walker walks: the angle changes over 300 ms.
    let first = samples[0]["hip_deg"].as_f64().unwrap();
    assert!(
        samples
            .iter()
            .any(|s| (s["hip_deg"].as_f64().unwrap() - first).abs() > 1.0)
    );
    // The text form, on the same emulator (a second client).
    let text = succeeded(&exohal(&[
        "bno055",
        "probe",
        &emulator.path,
        "--samples",
        "1",
    ]));
    assert!(
        text.contains("CHIP_ID 0xA0") && text.contains("self-test: 0x0F (all passed)"),
        "{text}"
    );
}

#[test]
fn probe_of_a_missing_port_names_it() {
    let out = exohal(&["bno055", "probe", "/dev/exohal-no-such-imu"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/dev/exohal-no-such-imu"), "{err}");
}

#[test]
fn emulate_rejects_a_bad_fault_naming_it() {
    let out = exohal(&["emulate", "bno055", "--fault", "warp=2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("warp"));
}

#[test]
fn adafruits_circuitpython_driver_runs_unmodified_against_the_emulator() {
    if !python_has(
        "adafruit_bno055, serial",
        "adafruit-circuitpython-bno055 pyserial",
    ) {
        return;
    }
    let emulator = Emulator::start(&["--seed", "4"]);
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/adafruit_bno055_probe.py"
    );
    let out = Command::new(python())
        .args([script, &emulator.path])
        .output()
        .unwrap();
    let read: serde_json::Value =
        serde_json::from_str(&succeeded(&out)).expect("JSON from the script");
    assert_eq!(
        read["mode"], 0x0C,
        "Adafruit's driver leaves the sensor in NDOF"
    );
    assert_eq!(read["temperature"], 25);
    assert!(
        (read["quaternion_norm"].as_f64().unwrap() - 1.0).abs() < 1e-3,
        "{read}"
    );
    let g: Vec<f64> = read["gravity"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!((norm - 9.81).abs() < 0.05, "gravity in m/s²: {g:?}");
    let heading = read["euler"][0].as_f64().unwrap();
    assert!(
        (0.0..360.0).contains(&heading),
        "heading in degrees: {heading}"
    );
    assert_eq!(read["accel_range"], 0x01, "the reset value: 4 g");
    assert_eq!(
        read["accel_range_after"], 0x02,
        "8 g, written on page 1 in CONFIG mode"
    );
    assert_eq!(read["mode_after"], 0x0C, "back in NDOF");
}

#[test]
fn the_emulated_profile_runs_the_controller_on_the_real_driver() {
    let json = temp("bno055", "emulated.json");
    let out = exohal(&[
        "run",
        "--profile",
        "emulated",
        "--duration",
        "6",
        "--json",
        json.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    succeeded(&out);
    assert!(
        stderr.contains("[imu.left] bno055 drives real hardware: running in real time"),
        "{stderr}"
    );
    let summary = read_json(&json);
    assert_eq!(summary["counts"]["ticks"], 601);
    for leg in ["left", "right"] {
        assert!(
            summary["steps"][leg].as_u64().unwrap() >= 3,
            "{leg}: {}",
            summary["steps"]
        );
        assert!(
            summary["time_in_gain_s"][leg]["released"].as_f64().unwrap() < 0.5,
            "assisted: {}",
            summary["time_in_gain_s"]
        );
    }
    let events = summary["safety_events"].as_array().unwrap();
    assert!(
        events
            .iter()
            .all(|e| !e["faults"].as_str().unwrap().contains("imu")),
        "the driver kept both IMUs fresh: {events:?}"
    );
    assert!(
        summary["wall"]["jitter_p99_us"].is_number(),
        "a real-time run"
    );
}

#[test]
fn the_emulated_profile_survives_injected_uart_faults() {
    let json = temp("bno055", "faults.json");
    let out = exohal(&[
        "run",
        "--profile",
        "emulated",
        "--duration",
        "4",
        "--json",
        json.to_str().unwrap(),
        "--set",
        r#"imu.left.emulator.faults=["overrun=0.05:2", "garbage=0.05", "drop=0.02"]"#,
    ]);
    succeeded(&out);
    let summary = read_json(&json);
    let events = summary["safety_events"].as_array().unwrap();
    assert!(
        events
            .iter()
            .all(|e| !e["faults"].as_str().unwrap().contains("imu")),
        "retries hide the faults from the controller: {events:?}"
    );
}

#[test]
fn bad_bno055_keys_are_named() {
    emulated_rejects(&[
        (r#"imu.left.axis_remap=["+x", "+x", "+z"]"#, "axis_remap"),
        ("imu.left.up_axis=\"+q\"", "up_axis"),
        ("imu.right.rate_hz=400", "rate_hz"),
        ("imu.left.emulator.faults=[\"warp=1\"]", "faults"),
    ]);
}

#[test]
fn the_exosuit_profile_names_the_bno055_on_both_legs_and_what_is_missing() {
    let out = exohal(&["profiles", "show", "exosuit"]);
    let err = String::from_utf8_lossy(&out.stderr);
    // No classifier weights ship for the real camera: the profile stops at
    // loading, naming the missing file.
    assert!(!out.status.success());
    assert!(
        err.contains("classifier.weights")
            && err.contains("terrain-resnet18.safetensors: no such file"),
        "{err}"
    );
    for leg in ["left", "right"] {
        exosuit_section(&format!("imu.{leg}"), "bno055", exohal_hal::DeviceKind::Imu);
    }
}

/// `--set` of the left IMU's calibration file.
fn calibration_file(path: &std::path::Path) -> String {
    format!(
        "imu.left.calibration_file={}",
        toml::Value::String(path.display().to_string())
    )
}

/// `exohal run --profile emulated` for `duration` seconds with `set`.
fn run_emulated(duration: &str, set: &str) -> std::process::Output {
    exohal(&[
        "run",
        "--profile",
        "emulated",
        "--duration",
        duration,
        "--set",
        set,
    ])
}

#[test]
fn the_calibration_profile_is_saved_at_the_end_of_a_run_and_a_failed_save_is_reported() {
    use exohal_bno055::sensor::CalibrationProfile;
    let dir = temp("bno055", "calibration");
    let _ = std::fs::remove_dir_all(&dir);
    let file = dir.join("imu-left.toml");
    // IMU fusion calibrates in about 3 s on the emulator; the run saves it.
    succeeded(&run_emulated("4", &calibration_file(&file)));
    let text = std::fs::read_to_string(&file).expect("the profile was saved");
    for key in [
        "accel_offset",
        "mag_offset",
        "gyro_offset",
        "accel_radius",
        "mag_radius",
    ] {
        assert!(text.contains(key), "{text}");
    }
    let saved = CalibrationProfile::load(&file).unwrap();
    // Without a restore, a run this short does not calibrate: no save.
    let fresh = dir.join("fresh.toml");
    succeeded(&run_emulated("0.5", &calibration_file(&fresh)));
    assert!(!fresh.exists(), "not calibrated in 0.5 s: nothing saved");
    // With the file, the next run restores it: the sensor is then fully
    // calibrated within a second, so the same short run saves it again.
    let before = std::fs::metadata(&file).unwrap().modified().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    succeeded(&run_emulated("0.5", &calibration_file(&file)));
    let after = std::fs::metadata(&file).unwrap().modified().unwrap();
    assert!(after > before, "re-saved: calibrated at once, so restored");
    assert_eq!(
        CalibrationProfile::load(&file).unwrap(),
        saved,
        "the same sensor, the same offsets"
    );
    // A profile that cannot be saved fails the run's exit status, naming it.
    let out = run_emulated(
        "4",
        &calibration_file(std::path::Path::new("/proc/exohal-no-such/imu.toml")),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/proc/exohal-no-such") && err.contains("imu.left"),
        "{err}"
    );
}

#[test]
fn a_recorded_run_on_the_real_driver_replays_bit_for_bit() {
    let path = temp("bno055", "emulated.mcap");
    let p = path.to_str().unwrap();
    succeeded(&exohal(&[
        "run",
        "--profile",
        "emulated",
        "--duration",
        "3",
        "--record",
        p,
    ]));
    let out = succeeded(&exohal(&["replay", p, "--check"]));
    assert!(out.contains("reproduced bit for bit: 301 ticks"), "{out}");
}
