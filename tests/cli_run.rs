//! `exohal run`, `exohal profiles` and `exohal plugins` as users run them.

use std::path::PathBuf;
use std::process::Command;

use crate::common;
use common::exohal;

fn temp(name: &str) -> PathBuf {
    common::temp("cli-run", name)
}

fn run_json(args: &[&str], name: &str) -> serde_json::Value {
    let path = temp(name);
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--json", path.to_str().unwrap()]);
    let out = exohal(&all);
    common::succeeded(&out);
    common::read_json(&path)
}

#[test]
fn the_sim_profile_walks_the_protocol_and_reports_the_papers_figures() {
    let out = exohal(&["run", "--profile", "sim"]);
    common::succeeded(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("per-step precision: IS "), "{text}");
    let json = run_json(&["--profile", "sim"], "sim.json");
    for class in ["IS", "LG", "DS"] {
        let p = json["step_precision"][class].as_f64().unwrap();
        assert!(p > 0.6 && p <= 1.0, "{class}: {p}");
    }
    for kind in ["LG->IS", "IS->LG", "LG->DS", "DS->LG"] {
        assert!(
            json["transition_accuracy"][kind]["count"].as_u64().unwrap() > 0,
            "{kind}"
        );
    }
    let steps = json["steps"]["left"].as_u64().unwrap();
    assert!((240..300).contains(&steps), "{steps} steps on the protocol");
    assert!(json["duration_s"].as_f64().unwrap() > 300.0);
    assert!(json["wall"]["speed_vs_real_time"].as_f64().unwrap() > 1.0);
    let gain = &json["time_in_gain_s"]["left"];
    assert!(
        gain["IS"].as_f64().unwrap() > 20.0 && gain["DS"].as_f64().unwrap() > 20.0,
        "{gain}"
    );
}

#[test]
fn the_same_seed_gives_identical_json_outside_wall() {
    let strip = |mut v: serde_json::Value| {
        v.as_object_mut().unwrap().remove("wall");
        v
    };
    let a = strip(run_json(
        &["--profile", "sim", "--duration", "60"],
        "a.json",
    ));
    let b = strip(run_json(
        &["--profile", "sim", "--duration", "60"],
        "b.json",
    ));
    let c = strip(run_json(
        &[
            "--profile",
            "sim",
            "--duration",
            "60",
            "--set",
            "run.seed=2",
        ],
        "c.json",
    ));
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!((a["duration_s"].as_f64().unwrap() - 60.0).abs() < 0.02);
}

#[test]
fn vision_off_and_exo_off_behave_as_specified() {
    let off = run_json(
        &["--profile", "sim-vision-off", "--duration", "120"],
        "voff.json",
    );
    for leg in ["left", "right"] {
        let g = &off["time_in_gain_s"][leg];
        assert_eq!(g["IS"].as_f64().unwrap(), 0.0);
        assert_eq!(g["DS"].as_f64().unwrap(), 0.0);
        assert!(g["LG"].as_f64().unwrap() > 100.0);
    }
    let exo = run_json(
        &["--profile", "sim-exo-off", "--duration", "120"],
        "exo.json",
    );
    for leg in ["left", "right"] {
        let g = &exo["time_in_gain_s"][leg];
        assert!(g["released"].as_f64().unwrap() > 119.0, "{g}");
        assert_eq!(g["LG"].as_f64().unwrap(), 0.0);
    }
}

fn failing(args: &[&str]) -> String {
    let out = exohal(args);
    assert!(!out.status.success(), "expected a failure: {args:?}");
    String::from_utf8(out.stderr).unwrap()
}

#[test]
fn bad_profiles_name_the_file_the_line_and_the_key() {
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/sim.toml")).unwrap();
    let write = |name: &str, text: &str| {
        let p = temp(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };

    let unknown = write(
        "unknown.toml",
        &sim.replace(
            "noise_deg = 0.5\n\n[imu.right]",
            "noise_deg = 0.5\nnoise_dgr = 1\n\n[imu.right]",
        ),
    );
    let err = failing(&["run", "--profile", &unknown]);
    let line = sim
        .lines()
        .position(|l| l.starts_with("[imu.right]"))
        .unwrap();
    assert!(
        err.contains(&format!("{unknown}:{line} imu.left.noise_dgr")),
        "{err}"
    );
    assert!(
        err.contains("expected one of the keys noise_deg, found an unknown key"),
        "{err}"
    );

    let typed = write(
        "typed.toml",
        &sim.replace("rate_hz = 100", "rate_hz = \"fast\""),
    );
    let err = failing(&["run", "--profile", &typed]);
    assert!(
        err.contains(&format!("{typed}:")) && err.contains("rate_hz"),
        "{err}"
    );

    let plugin = write(
        "plugin.toml",
        &sim.replace("plugin = \"stub\"", "plugin = \"resnet\""),
    );
    let err = failing(&["run", "--profile", &plugin]);
    assert!(
        err.contains(
            "classifier.plugin: no classifier plugin \"resnet\"; expected one of stub, constant, replay"
        ),
        "{err}"
    );

    let range = write(
        "range.toml",
        &format!("{sim}\n[oscillator]\nharmonics = 0\n"),
    );
    let err = failing(&["run", "--profile", &range]);
    let line = sim.lines().count() + 3;
    assert!(
        err.contains(&format!(
            "{range}:{line} oscillator.harmonics: expected an integer in 1..=8, found 0"
        )),
        "{err}"
    );

    let err = failing(&["run", "--profile", "sim", "--set", "phase.psi=sideways"]);
    assert!(
        err.contains("phase.psi=sideways") && err.contains("sideways"),
        "{err}"
    );
    let err = failing(&["run", "--profile", "sim", "--set", "pid.kp=-1"]);
    assert!(
        err.contains("pid.kp: expected a number in [0, 10000], found -1 (set by --set pid.kp=-1)"),
        "{err}"
    );
    let err = failing(&[
        "run",
        "--profile",
        "sim",
        "--set",
        "camera.mount.vertical_fov_deg=0",
    ]);
    assert!(
        err.contains(
            "camera.mount.vertical_fov_deg: expected a number in [1, 170], found 0 (set by --set camera.mount.vertical_fov_deg=0)"
        ),
        "{err}"
    );
    // Each [live] key is checked, named, before a server opens.
    for (set, expected) in [
        (
            "live.address=\"localhost\"",
            "live.address: expected an IP address and a port, such as 127.0.0.1:8765, found \"localhost\"",
        ),
        (
            "live.camera_fps=-1",
            "live.camera_fps: expected a number in [0, 1000], found -1",
        ),
        (
            "live.gain_range_rad=[1.5, 1.0]",
            "live.gain_range_rad: expected a number in [1.5, 20], found 1",
        ),
        (
            "live.queue_len=0",
            "live.queue_len: expected a number in [1, 1000000], found 0",
        ),
        (
            "live.client_backlog=4",
            "live.client_backlog: expected a number in [16, 1000000], found 4",
        ),
    ] {
        let err = failing(&["run", "--profile", "sim", "--set", set]);
        assert!(err.contains(expected), "{set}: {err}");
    }
    let err = failing(&["run", "--profile", "nonesuch"]);
    assert!(
        err.contains(
            "no such profile; known profiles: sim, sim-vision-off, sim-exo-off, sim-candle, replay"
        ),
        "{err}"
    );
}

#[test]
fn profiles_and_plugins_are_listed_and_shown() {
    let out = exohal(&["profiles", "list"]);
    let text = String::from_utf8(out.stdout).unwrap();
    for name in ["sim ", "sim-vision-off", "sim-exo-off"] {
        assert!(text.contains(name), "{text}");
    }
    let out = exohal(&["profiles", "show", "sim", "--set", "run.rate_hz=1000"]);
    assert!(out.status.success());
    let shown: toml::Table = String::from_utf8(out.stdout).unwrap().parse().unwrap();
    assert_eq!(
        shown["run"]["rate_hz"]
            .as_float()
            .or(shown["run"]["rate_hz"].as_integer().map(|i| i as f64)),
        Some(1000.0)
    );
    assert_eq!(
        shown["oscillator"]["eta"].as_float(),
        Some(5.0),
        "defaults are filled in"
    );
    assert_eq!(shown["imu"]["left"]["noise_deg"].as_float(), Some(0.5));
    let out = exohal(&["plugins", "list"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("sim ") && text.contains("[camera, imu, motor]"),
        "{text}"
    );
    assert!(
        text.contains("stub ") && text.contains("constant "),
        "{text}"
    );
    assert!(text.contains("noise_deg = 0.5"), "{text}");
    // Every world plugin's tables, with their parameters.
    let worlds = text
        .split("worlds (")
        .nth(1)
        .and_then(|w| w.split("faults (").next())
        .expect("a worlds section");
    for (table, key) in [
        (
            "[world] (plugin sim; runs in its world)",
            "walker.level_speed_m_s = 0.95",
        ),
        (
            "[course] (plugin sim; read, no world of its own)",
            "segments = (optional)",
        ),
        ("[replay] (plugin replay; runs in its world)", "file = \"\""),
    ] {
        assert!(worlds.contains(table), "{table} in {worlds}");
        assert!(worlds.contains(key), "{key} in {worlds}");
    }
    // Every fault kind, under the devices that take it, one spelling each.
    let faults = text.split("faults (").nth(1).expect("a faults section");
    assert!(faults.contains("motor.left, motor.right:"), "{faults}");
    for kind in [
        "over-temperature:",
        "bus-off:",
        "calibration-lost:",
        "disk-full:",
    ] {
        assert!(faults.contains(kind), "{kind} in {faults}");
    }
    assert!(!faults.contains("busoff") && !faults.contains("overtemperature"));
}

#[test]
fn sigterm_ramps_to_zero_writes_the_summary_and_exits_non_zero() {
    a_signal_ramps_to_zero_writes_the_summary_and_exits_non_zero("TERM", libc::SIGTERM, false);
}

/// A closed terminal or ssh session (SIGHUP, its output gone with it) and
/// SIGQUIT end a run as SIGTERM does: they once killed it at once.
#[test]
fn sighup_and_sigquit_end_a_run_as_sigterm_does() {
    a_signal_ramps_to_zero_writes_the_summary_and_exits_non_zero("HUP", libc::SIGHUP, true);
    a_signal_ramps_to_zero_writes_the_summary_and_exits_non_zero("QUIT", libc::SIGQUIT, false);
}

fn a_signal_ramps_to_zero_writes_the_summary_and_exits_non_zero(
    name: &str,
    number: i32,
    terminal_gone: bool,
) {
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/sim.toml")).unwrap();
    // A walk long enough to still be running when the signal comes: in real
    // time (a virtual-time run of it ends at its one-hour cap within about
    // a second and a half, which a loaded machine can let it reach first).
    let long = sim.replace(
        "path = \"paper\"",
        "segments = [{ kind = \"level\", length_m = 400000.0 }]",
    );
    let profile = temp(&format!("long-{name}.toml"));
    std::fs::write(&profile, long).unwrap();
    let json = temp(&format!("{name}.json"));
    let recording = temp(&format!("{name}.mcap"));
    let _ = std::fs::remove_file(&recording);
    let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args([
            "run",
            "--profile",
            profile.to_str().unwrap(),
            "--realtime",
            "--json",
            json.to_str().unwrap(),
            "--record",
            recording.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The signal once the run catches it (Linux: its bit in the process's
    // caught-signals mask), and some ticks later.
    let started = std::time::Instant::now();
    while !catches(child.id(), number) {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it caught SIGTERM"
        );
        assert!(
            started.elapsed() < std::time::Duration::from_secs(30),
            "the run never installed its signal handler"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    if terminal_gone {
        // What the run prints from now on goes nowhere (EPIPE), as to a
        // terminal that closed.
        drop(child.stdout.take());
        drop(child.stderr.take());
    }
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "SIG{name}: an interrupted run exits 1, neither killed nor panicking\n{stderr}"
    );
    if !terminal_gone {
        assert!(
            stderr.contains("interrupted: motors ramped to zero and released"),
            "{stderr}"
        );
    }
    // The recording is whole: it reads to its end.
    let check = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args(["replay", recording.to_str().unwrap(), "--check"])
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "SIG{name}: {}",
        String::from_utf8_lossy(&check.stderr)
    );
    let summary = common::read_json(&json);
    assert_eq!(summary["interrupted"], true);
    let events = summary["safety_events"].as_array().unwrap();
    assert!(
        events.iter().any(|e| e["faults"] == "external"),
        "{events:?}"
    );
    assert!(summary["duration_s"].as_f64().unwrap() < 399_000.0);
}

#[test]
fn a_real_time_run_reports_its_loop_statistics() {
    for rate in [100u64, 1000] {
        let json = run_json(
            &[
                "--profile",
                "sim",
                "--realtime",
                "--duration",
                "2",
                "--set",
                &format!("run.rate_hz={rate}"),
            ],
            &format!("rt{rate}.json"),
        );
        let wall = &json["wall"];
        for key in ["jitter_p50_us", "jitter_p99_us", "jitter_max_us"] {
            let v = wall[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} missing: {wall}"));
            assert!((0.0..2e6).contains(&v), "{key} = {v}");
        }
        assert!(wall["jitter_p50_us"].as_f64() <= wall["jitter_p99_us"].as_f64());
        assert!(wall["deadline_misses"].as_u64().is_some());
        assert!(
            !wall["privileges"].as_array().unwrap().is_empty(),
            "the outcome of SCHED_FIFO and mlockall is reported"
        );
        let ticks = json["counts"]["ticks"].as_u64().unwrap();
        assert!(
            ticks.abs_diff(2 * rate + 1) <= 1,
            "{ticks} ticks at {rate} Hz for 2 s"
        );
        // Wall time follows run time in real time.
        let speed = wall["speed_vs_real_time"].as_f64().unwrap();
        assert!((0.9..1.1).contains(&speed), "speed {speed}");
        assert!(
            json["counts"]["classified"].as_u64().unwrap() > 40,
            "the vision thread classified frames"
        );
    }
}

#[test]
fn step_precision_is_consistent_with_the_stubs_matrix() {
    // Camera at the feet: the frame truth is the terrain underfoot, so step
    // errors come from the matrix (and the vote's one-step lag) alone.
    let precision = |matrix: &str, name: &str| {
        let json = run_json(
            &[
                "--profile",
                "sim",
                "--set",
                "camera.view_near_m=0.0",
                "--set",
                "camera.view_far_m=0.0",
                "--set",
                "classifier.model=independent",
                "--set",
                &format!("classifier.matrix={matrix}"),
            ],
            name,
        );
        ["IS", "LG", "DS"].map(|c| json["step_precision"][c].as_f64().unwrap())
    };
    let perfect = precision(
        "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
        "m1.json",
    );
    let default = precision(
        "[[0.80, 0.17, 0.03], [0.06, 0.90, 0.04], [0.03, 0.12, 0.85]]",
        "m2.json",
    );
    let poor = precision(
        "[[0.45, 0.35, 0.20], [0.25, 0.50, 0.25], [0.20, 0.35, 0.45]]",
        "m3.json",
    );
    for k in 0..3 {
        assert!(
            perfect[k] >= default[k] - 0.02 && default[k] > poor[k],
            "class {k}: {perfect:?} {default:?} {poor:?}"
        );
        // Voting ~30 frames a step beats any single frame.
        let per_frame_diagonal = [0.45, 0.50, 0.45][k];
        assert!(
            poor[k] > per_frame_diagonal,
            "class {k}: step precision {} not above the per-frame {per_frame_diagonal}",
            poor[k]
        );
    }
    // Even a perfect classifier misses the first step of each flight: the
    // vote decides it from the frames of the step before (the one-step lag
    // of the paper's procedure), and the flights are 11 stairs long.
    assert!(perfect.iter().all(|&p| p > 0.75), "{perfect:?}");
}

#[test]
fn after_a_fault_assistance_stays_off_until_the_operator_re_arms() {
    use std::io::Write;
    // A speed limit the motors exceed as soon as they assist: a fault.
    let json = temp("rearm.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args([
            "run",
            "--profile",
            "sim",
            "--realtime",
            "--duration",
            "4",
            "--set",
            "safety.max_motor_velocity_rad_s=0.5",
        ])
        .args(["--json", json.to_str().unwrap()])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    child.stdin.as_mut().unwrap().write_all(b"arm\n").unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let summary = common::read_json(&json);
    let events: Vec<(f64, String)> = summary["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["t_s"].as_f64().unwrap(),
                e["faults"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let first_fault = events
        .iter()
        .find(|(_, f)| f.contains("motor-overspeed"))
        .expect("an overspeed fault");
    let rearmed = events
        .iter()
        .find(|(_, f)| f == "re-armed")
        .expect("re-armed on request");
    assert!(first_fault.0 < 2.0 && rearmed.0 > 2.0, "{events:?}");
}

/// Whether process `pid` catches `signal`, from `SigCgt` in
/// `/proc/PID/status`.
fn catches(pid: u32, signal: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|status| {
            let mask = status.lines().find_map(|l| l.strip_prefix("SigCgt:"))?;
            u64::from_str_radix(mask.trim(), 16).ok()
        })
        .is_some_and(|mask| mask & (1 << (signal - 1)) != 0)
}

/// `exohal ARGS` must fail, saying `expected` on stderr, within 60 s (an
/// endless input once grew to gigabytes before the kernel killed it).
fn refused(args: &[&str], expected: &str) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("exohal {args:?} did not end within 60 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exohal {args:?}: {stderr}");
    assert!(stderr.contains(expected), "exohal {args:?}: {stderr}");
}

#[test]
fn an_output_never_destroys_an_input_or_a_recording() {
    let recording = temp("clobber.mcap");
    let _ = std::fs::remove_file(&recording);
    let r = recording.to_str().unwrap();
    // The same file for the recording and the JSON: refused before the run.
    refused(
        &["run", "--duration", "1", "--record", r, "--json", r],
        "--json",
    );
    assert!(!recording.exists(), "nothing was created");
    common::succeeded(&exohal(&["run", "--duration", "1", "--record", r]));
    let before = std::fs::read(&recording).unwrap();
    // eval's JSON onto its input, by the same and by another path.
    refused(
        &["eval", r, "--json", r],
        "which this command reads or writes",
    );
    let link = temp("clobber-link.mcap");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&recording, &link).unwrap();
    refused(
        &["eval", r, "--json", link.to_str().unwrap()],
        "which this command reads or writes",
    );
    // Any existing recording, input or not.
    let other = temp("clobber-other.json");
    let _ = std::fs::remove_file(&other);
    refused(
        &["run", "--duration", "1", "--json", r],
        "is a recording (MCAP)",
    );
    assert_eq!(
        std::fs::read(&recording).unwrap(),
        before,
        "the recording is intact"
    );
    // phase's output onto its input.
    let csv = temp("clobber.csv");
    std::fs::write(&csv, "t_s,hip_deg\n0,1\n0.01,2\n").unwrap();
    let c = csv.to_str().unwrap();
    refused(
        &["phase", "--input", c, "--output", c],
        "which this command reads or writes",
    );
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap(),
        "t_s,hip_deg\n0,1\n0.01,2\n"
    );
    // Otherwise --json replaces its file as before.
    std::fs::write(&other, "old").unwrap();
    common::succeeded(&exohal(&["eval", r, "--json", other.to_str().unwrap()]));
    assert!(common::read_json(&other).is_object());
}

#[test]
fn endless_and_impossible_inputs_are_refused_naming_them() {
    refused(&["run", "--profile", "/dev/zero"], "not a profile");
    refused(
        &["phase", "--input", "/dev/zero"],
        "line 1 is longer than 65536 bytes",
    );
    refused(
        &["ak60", "decode", "/dev/zero"],
        "line 1 is longer than 65536 bytes",
    );
    for (bad, said) in [("nan", "NaN"), ("1e308", "1e308"), ("-1", "-1.0")] {
        refused(
            &["run", &format!("--duration={bad}")],
            &format!("--duration {said}: expected seconds"),
        );
    }
    refused(&["run", "--set", "run=5"], "run is a table of settings");
    refused(
        &[
            "run",
            "--set",
            "run.rate_hz=100\nsafety.imu_timeout_ms=10000",
        ],
        "the value has a line break",
    );
}

#[test]
fn loosened_safety_bounds_are_said_summarised_and_recorded() {
    let json = temp("loosened.json");
    let recording = temp("loosened.mcap");
    let _ = std::fs::remove_file(&recording);
    let out = exohal(&[
        "run",
        "--duration",
        "2",
        "--set",
        "safety.imu_timeout_ms=10000",
        "--set",
        "safety.release_bound_ms=5000",
        "--set",
        "safety.max_temperature_c=60",
        "--json",
        json.to_str().unwrap(),
        "--record",
        recording.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let said =
        "safety.imu_timeout_ms 10000 (default 50), safety.release_bound_ms 5000 (default 500)";
    assert!(
        stderr.contains(&format!(
            "safety bounds loosened beyond their defaults (recorded with the run): {said}"
        )),
        "{stderr}"
    );
    // A tightened bound (60 °C) is no news.
    assert!(!stderr.contains("max_temperature_c"), "{stderr}");
    let summary = common::read_json(&json);
    let keys: Vec<&str> = summary["loosened_bounds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["key"].as_str().unwrap())
        .collect();
    assert_eq!(keys, ["safety.imu_timeout_ms", "safety.release_bound_ms"]);
    assert_eq!(summary["loosened_bounds"][0]["default"], 50.0);
    let read = exohal_hal::record::reader::Recording::read(&recording).unwrap();
    let profile = &read.metadata[exohal_hal::record::PROFILE_METADATA];
    assert_eq!(profile["safety_loosened"], said);
    // Defaults are said nowhere.
    let plain = temp("plain.json");
    let out = exohal(&["run", "--duration", "1", "--json", plain.to_str().unwrap()]);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("loosened"));
    assert!(common::read_json(&plain).get("loosened_bounds").is_none());
}

#[test]
fn vision_dead_from_the_start_is_reported_as_lost() {
    let json = temp("camera-dead.json");
    let out = exohal(&[
        "run",
        "--duration",
        "4",
        "--fault",
        "camera:stall@0",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = common::read_json(&json);
    let lost: Vec<&serde_json::Value> = summary["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "vision-lost")
        .collect();
    assert_eq!(lost.len(), 1, "{}", summary["safety_events"]);
    assert!(
        lost[0]["action"]
            .as_str()
            .unwrap()
            .contains("vision never started"),
        "{}",
        lost[0]
    );
    // One classifier timeout (1 s) after the start.
    assert!(
        (lost[0]["t_s"].as_f64().unwrap() - 1.0).abs() < 0.02,
        "{}",
        lost[0]
    );
    // A classifier that fails at once: vision lost, the message says so and
    // names no recording that was not made.
    let out = exohal(&["run", "--duration", "2", "--fault", "classifier:panic@0"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr
            .contains("vision was lost, assistance went on at Vision Off gains; the run went on)"),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("vision never started"), "{stdout}");
}

/// Standing still in the middle of a walk: the reference no longer swings
/// (φ runs on at the frozen ω), assistance ramps to zero within 2 s and
/// the motors are released; walking resumes it. Said on /tick (`standing`).
#[test]
fn standing_still_releases_the_assistance_and_walking_resumes_it() {
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/sim.toml")).unwrap();
    let with_stop = sim.replace(
        "path = \"paper\"",
        "path = \"paper\"\nstops = [{ at_m = 5.0, duration_s = 6.0 }]",
    );
    assert_ne!(with_stop, sim);
    let profile = temp("stop.toml");
    std::fs::write(&profile, with_stop).unwrap();
    let recording = temp("stop.mcap");
    let _ = std::fs::remove_file(&recording);
    common::succeeded(&exohal(&[
        "run",
        "--profile",
        profile.to_str().unwrap(),
        "--duration",
        "20",
        "--record",
        recording.to_str().unwrap(),
    ]));
    let read = exohal_hal::record::reader::Recording::read_with(
        &recording,
        exohal_hal::record::reader::Pixels::Skip,
    )
    .unwrap();
    let mut ticks = Vec::new();
    let mut released = std::collections::BTreeMap::new();
    for m in &read.messages {
        match &m.recorded {
            exohal_hal::record::reader::Recorded::Tick(t) => ticks.push(*t),
            exohal_hal::record::reader::Recorded::Command(_, c) => {
                *released.entry(c.t_ns).or_insert(true) &= c.command.is_release();
            }
            _ => {}
        }
    }
    // The stop: from the first tick the walker's distance stands still at
    // about 5 m until it grows again.
    let still = |w: &[exohal_hal::record::TickMessage]| w[1].distance_m == w[0].distance_m;
    let stopped = ticks
        .windows(2)
        .position(|w| w[0].distance_m >= Some(4.5) && still(w))
        .unwrap();
    let stopped_at = ticks[stopped].t_ns;
    let moving_at = ticks[stopped..]
        .windows(2)
        .find(|w| !still(w))
        .map(|w| w[1].t_ns)
        .unwrap();
    let s = 1_000_000_000u64;
    assert!(
        (5 * s..7 * s).contains(&(moving_at - stopped_at)),
        "{stopped_at} {moving_at}"
    );
    for t in &ticks {
        let standing_for = t.t_ns.saturating_sub(stopped_at);
        if t.t_ns >= stopped_at + 2 * s && t.t_ns < moving_at {
            assert!(
                t.safety.standing,
                "standing for {standing_for} ns: {:?}",
                t.safety
            );
            assert_eq!(t.safety.scale, 0.0, "at {} ns", t.t_ns);
            assert!(released[&t.t_ns], "motors released at {} ns", t.t_ns);
        }
        // Walking again: full assistance within 2 s, as before the stop.
        if t.t_ns >= moving_at + 2 * s || (t.t_ns > 2 * s && t.t_ns < stopped_at) {
            assert!(!t.safety.standing, "walking at {} ns", t.t_ns);
            assert_eq!(t.safety.scale, 1.0, "at {} ns", t.t_ns);
        }
    }
    // Replays bit for bit.
    let check = common::succeeded(&exohal(&["replay", recording.to_str().unwrap(), "--check"]));
    assert!(check.contains("reproduced bit for bit"), "{check}");
}

/// A recording whose header cannot be written (here: no file may grow,
/// `ulimit -f 0`) leaves no empty file to block the retry; one whose folder
/// is removed while the run writes it is an error, not "recorded to".
#[test]
fn a_recording_that_cannot_be_kept_says_so_and_leaves_nothing_behind() {
    let dir = temp("gone");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let recording = dir.join("run.mcap");
    let exe = env!("CARGO_BIN_EXE_exohal");
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f 0; exec {exe} run --duration 1 --record {}",
            recording.display()
        ))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("run.mcap"), "{stderr}");
    assert!(
        !recording.exists(),
        "an empty recording was left behind: {stderr}"
    );
    // The retry is not blocked.
    common::succeeded(&exohal(&[
        "run",
        "--duration",
        "1",
        "--record",
        recording.to_str().unwrap(),
    ]));
    assert!(recording.exists());

    // The folder removed mid-run.
    let doomed = dir.join("doomed");
    std::fs::create_dir_all(&doomed).unwrap();
    let target = doomed.join("run.mcap");
    let child = Command::new(exe)
        .args([
            "run",
            "--realtime",
            "--duration",
            "4",
            "--record",
            target.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !target.exists() {
        assert!(started.elapsed() < std::time::Duration::from_secs(30));
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    std::fs::remove_dir_all(&doomed).unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stderr.contains("removed during the run"), "{stderr}");
    assert!(!stdout.contains("recorded to"), "{stdout}");
}

/// A fault's time to zero is kept once assistance reached zero, even when
/// the operator re-arms afterwards (it once said "NEVER reached zero").
#[test]
fn an_injected_faults_time_to_zero_survives_a_re_arm() {
    use std::io::Write;
    let json = temp("rearm-injected.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args([
            "run",
            "--profile",
            "emulated",
            "--duration",
            "5",
            "--fault",
            "imu.left:jump@1.5",
            "--json",
            json.to_str().unwrap(),
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(3500));
    child.stdin.as_mut().unwrap().write_all(b"arm\n").unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = common::read_json(&json);
    assert!(
        summary["safety_events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "re-armed"),
        "{}",
        summary["safety_events"]
    );
    let zero = summary["injected_faults"][0]["time_to_zero_s"].as_f64();
    assert!(
        zero.is_some_and(|z| z < 0.5),
        "{}",
        summary["injected_faults"]
    );
    assert!(!stdout.contains("NEVER"), "{stdout}");
}

/// An image that does not decode is said once (the summary, the JSON and
/// the recording's /log name it) and the others play on.
#[test]
fn an_image_that_does_not_decode_is_named_once_and_counted() {
    let dir = temp("bad-images");
    let _ = std::fs::remove_dir_all(&dir);
    let samples = concat!(env!("CARGO_MANIFEST_DIR"), "/data/terrain-samples");
    for entry in std::fs::read_dir(samples).unwrap() {
        let class = entry.unwrap().path();
        if !class.is_dir() {
            continue;
        }
        let to = dir.join(class.file_name().unwrap());
        std::fs::create_dir_all(&to).unwrap();
        for image in std::fs::read_dir(&class).unwrap().take(3) {
            let image = image.unwrap().path();
            std::fs::copy(&image, to.join(image.file_name().unwrap())).unwrap();
        }
    }
    std::fs::write(dir.join("LG/broken.jpg"), b"\xFF\xD8\xFF\xE0 not an image").unwrap();
    let json = temp("bad-images.json");
    let recording = temp("bad-images.mcap");
    let _ = std::fs::remove_file(&recording);
    let out = exohal(&[
        "run",
        "--profile",
        "images",
        "--duration",
        "3",
        "--set",
        &format!(
            "camera.dir={}",
            toml::Value::String(dir.display().to_string())
        ),
        "--json",
        json.to_str().unwrap(),
        "--record",
        recording.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(stdout.matches("broken.jpg").count(), 1, "{stdout}");
    let summary = common::read_json(&json);
    let errors = summary["camera_errors"].as_array().unwrap();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].as_str().unwrap().contains("broken.jpg"),
        "{errors:?}"
    );
    assert!(summary["counts"]["unreadable_frames"].as_u64() >= Some(1));
    assert!(
        summary["counts"]["frames"].as_u64() > Some(30),
        "the rest played"
    );
    let read = exohal_hal::record::reader::Recording::read_with(
        &recording,
        exohal_hal::record::reader::Pixels::Skip,
    )
    .unwrap();
    let logged = read
        .messages
        .iter()
        .filter(|m| matches!(&m.recorded, exohal_hal::record::reader::Recorded::Log(_, t) if t.contains("broken.jpg")))
        .count();
    assert_eq!(logged, 1);
}

/// A recording damaged in the middle is an error of every reader (replay
/// --check, eval), exit 1, naming the damage; one cut short by a kill
/// reads to its last chunk and says so, exit 0: the status tells them
/// apart.
#[test]
fn damage_and_a_short_file_are_told_apart() {
    let recording = temp("whole-for-damage.mcap");
    let _ = std::fs::remove_file(&recording);
    common::succeeded(&exohal(&[
        "run",
        "--duration",
        "6",
        "--record",
        recording.to_str().unwrap(),
    ]));
    let bytes = std::fs::read(&recording).unwrap();
    let damaged = temp("damaged.mcap");
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x55;
    std::fs::write(&damaged, &flipped).unwrap();
    for args in [vec!["replay", "--check"], vec!["eval"]] {
        let mut args = args.clone();
        args.insert(1, damaged.to_str().unwrap());
        let out = exohal(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains("damaged after"), "{args:?}: {stderr}");
    }
    let short = temp("short.mcap");
    std::fs::write(&short, &bytes[..bytes.len() / 2]).unwrap();
    let out = exohal(&["replay", short.to_str().unwrap(), "--check"]);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    assert!(text.contains("reproduced bit for bit"), "{text}");
}
