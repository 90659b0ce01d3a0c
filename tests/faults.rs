//! The fault matrix (docs/design.md §6): every injected fault on the `emulated`
//! profile (the real BNO055 and AK60-6 drivers against their wire-level
//! emulators), each checked from the recording itself, not from the
//! controller's own report:
//!
//! * the motor commands (every topic with `motor` and `command` in its
//!   name) are zero assistance within the profile's bound after the fault's
//!   onset, and were not before it;
//! * the safety event is on `/safety`;
//! * every message recorded before the onset is intact (each channel's
//!   sequence numbers run without a gap, one `/tick` per period, each
//!   message parses);
//! * the file reads with the MCAP reader.
//!
//! Vision faults check the opposite: assistance goes on, degraded to Vision
//! Off. The recorder's full disk: the file reads up to its last complete
//! chunk and the summary says recording stopped. Signals: SIGINT and
//! SIGTERM release the motors and close the file; after SIGKILL the file
//! reads up to its last chunk.

use crate::common;

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Onset of every injected fault, s of run time.
const ONSET_S: f64 = 1.5;
/// Length of each run, s.
const RUN_S: f64 = 3.0;
const TICK_NS: u64 = 10_000_000;

/// One message as the test reads it.
struct Message {
    topic: String,
    log_ns: u64,
    sequence: u32,
    json: Option<Value>,
}

/// Everything `path` holds that a streaming MCAP reader can read, and
/// whether it stopped on a truncated or broken record (rather than at the
/// end of a closed file).
struct Recording {
    messages: Vec<Message>,
    truncated: bool,
    profile_toml: Option<String>,
}

fn read(path: &Path) -> Recording {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut messages = Vec::new();
    let mut truncated = false;
    let stream = mcap::MessageStream::new(&bytes).expect("an MCAP file: magic and header");
    for m in stream {
        match m {
            Ok(m) => messages.push(Message {
                topic: m.channel.topic.clone(),
                log_ns: m.log_time,
                sequence: m.sequence,
                json: serde_json::from_slice(&m.data).ok(),
            }),
            Err(_) => {
                truncated = true;
                break;
            }
        }
    }
    let mut profile_toml = None;
    if let Ok(records) = mcap::read::LinearReader::new(&bytes) {
        for r in records {
            match r {
                Ok(mcap::records::Record::Metadata(m)) if m.name == "exohal.profile" => {
                    profile_toml = m.metadata.get("toml").cloned();
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
    }
    Recording {
        messages,
        truncated,
        profile_toml,
    }
}

/// Whether a recorded command releases the motor: zero current in servo
/// mode, zero torque and zero gains in MIT mode.
fn is_release(command: &Value) -> bool {
    let zero = |k: &str| command[k].as_f64() == Some(0.0);
    match command["mode"].as_str() {
        Some("current") => zero("current_a"),
        Some("impedance") => zero("torque_nm") && zero("kp") && zero("kd"),
        _ => false,
    }
}

fn is_command_topic(topic: &str) -> bool {
    topic.contains("motor") && topic.contains("command")
}

/// The first tick from which every command recorded is a release, ns (the
/// run's end if the last command assists); whether any command before
/// `onset_ns` assisted; how many commands there are.
fn zero_from(rec: &Recording, onset_ns: u64) -> (u64, bool, u64) {
    let mut last_assist = None;
    let mut assisted_before = false;
    let mut count = 0;
    for m in rec.messages.iter().filter(|m| is_command_topic(&m.topic)) {
        count += 1;
        let json = m.json.as_ref().expect("a command parses");
        if !is_release(json) {
            last_assist = Some(m.log_ns);
            if m.log_ns < onset_ns {
                assisted_before = true;
            }
        }
    }
    (
        last_assist.map_or(0, |t| t + TICK_NS),
        assisted_before,
        count,
    )
}

/// Checks that nothing recorded before `onset_ns` was lost or damaged:
/// each channel's sequence numbers run from 1 without a gap through the
/// file (in the order written), every message parses, and `/tick` has one
/// message per period from 0 to the onset. Returns how many messages have
/// a log time before the onset, or the first problem.
fn intact_before(rec: &Recording, onset_ns: u64) -> Result<usize, String> {
    let mut next: BTreeMap<&str, u32> = BTreeMap::new();
    let mut ticks = 0u64;
    let mut n = 0;
    for m in &rec.messages {
        let expected = next.entry(m.topic.as_str()).or_insert(1);
        if m.sequence != *expected {
            return Err(format!(
                "{}: message {} follows {} (a gap)",
                m.topic,
                m.sequence,
                *expected - 1
            ));
        }
        *expected += 1;
        if m.log_ns >= onset_ns {
            continue;
        }
        n += 1;
        if m.json.is_none() {
            return Err(format!("{} at {} ns does not parse", m.topic, m.log_ns));
        }
        if m.topic == "/tick" {
            let t = m
                .json
                .as_ref()
                .and_then(|j| j["t_ns"].as_u64())
                .unwrap_or(0);
            if t != ticks * TICK_NS {
                return Err(format!("/tick at {t} ns, expected {} ns", ticks * TICK_NS));
            }
            ticks += 1;
        }
    }
    let expected_ticks = onset_ns.div_ceil(TICK_NS);
    if ticks != expected_ticks {
        return Err(format!(
            "{ticks} ticks before the onset, expected {expected_ticks}"
        ));
    }
    Ok(n)
}

fn safety_events(rec: &Recording) -> Vec<(u64, String, String)> {
    rec.messages
        .iter()
        .filter(|m| m.topic == "/safety")
        .filter_map(|m| {
            let j = m.json.as_ref()?;
            Some((
                j["t_ns"].as_u64()?,
                j["device"].as_str()?.to_string(),
                j["kind"].as_str()?.to_string(),
            ))
        })
        .collect()
}

/// The profile's `safety.release_bound_ms`, from the recording's metadata.
fn bound_ms(rec: &Recording) -> f64 {
    let toml: toml::Table = rec
        .profile_toml
        .as_deref()
        .expect("the recording keeps its profile")
        .parse()
        .unwrap();
    toml["safety"]["release_bound_ms"].as_float().unwrap()
}

/// One row of the printed matrix.
struct Row {
    fault: String,
    outcome: String,
    bound_ms: f64,
    recorded: String,
    intact: String,
}

/// The onset of `DEVICE:KIND@T_S`, ns.
fn onset_ns(fault: &str) -> u64 {
    let at: f64 = fault.rsplit('@').next().unwrap().parse().unwrap();
    (at * 1e9).round() as u64
}

/// `exohal replay --check` on the recording of `fault`: the controller,
/// told the same device failures at the same ticks, decides the same.
fn replays_bit_for_bit(fault: &str) {
    let name = fault.replace([':', '@', '.'], "_");
    let record = std::env::temp_dir()
        .join(format!("exohal-faults-{}", std::process::id()))
        .join(format!("{name}.mcap"));
    let out = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args(["replay", record.to_str().unwrap(), "--check"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{fault}: replay --check: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // A counterfactual re-run plays the recorded inputs, the fault's
    // effects included, and injects nothing of its own.
    let again = common::temp("faults", &format!("{name}-counterfactual.mcap"));
    let out = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args([
            "replay",
            record.to_str().unwrap(),
            "--classifier",
            "constant",
            "--set",
            "classifier.terrain=LG",
            "--out",
            again.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{fault}: counterfactual replay: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs the emulated profile with `fault` for `run_s`, recorded. A run
/// whose supervisor tripped before the fault's onset (real time on a
/// loaded two-core machine: an IMU sample later than 50 ms) measures
/// nothing about the fault; it is run again, at most twice, and each such
/// run is printed.
/// Runs `fault` until a run shows no sign of the host having stalled it:
/// a run on a loaded two-core machine can starve the real-time loop or the
/// pseudo-terminal emulators for longer than a link's timeout. Such a run
/// is run again (at most three runs, each retry printed); the last one is
/// judged whatever it shows.
fn run_with(fault: &str, name: &str, run_s: f64) -> (Recording, Value, std::process::Output) {
    let onset = onset_ns(fault);
    let vision_fault = is_vision_fault(fault);
    for attempt in 1..=3 {
        let (rec, summary, out) = run_once(fault, name, run_s);
        // Before the onset nothing may trip; after it, a fault on the
        // vision side must not time out an IMU or a motor link. Either is
        // what a stalled host looks like, not what the fault does.
        let stalled: Vec<_> = safety_events(&rec)
            .into_iter()
            .filter(|(t, _, kind)| {
                *t < onset || (vision_fault && (kind == "imu-timeout" || kind == "motor-timeout"))
            })
            .collect();
        if stalled.is_empty() || attempt == 3 {
            return (rec, summary, out);
        }
        println!("{fault}: run {attempt} shows a stalled host ({stalled:?}); running it again");
    }
    unreachable!()
}

/// Whether `fault` (`device:kind@s`) is on the vision side, which must
/// degrade to Vision Off gains, never stop assistance.
fn is_vision_fault(fault: &str) -> bool {
    fault.starts_with("camera:") || fault.starts_with("classifier:")
}

fn run_once(fault: &str, name: &str, run_s: f64) -> (Recording, Value, std::process::Output) {
    let record = common::temp("faults", &format!("{name}.mcap"));
    let json = common::temp("faults", &format!("{name}.json"));
    let out = common::exohal(&[
        "run",
        "--profile",
        "emulated",
        "--duration",
        &run_s.to_string(),
        "--fault",
        fault,
        "--record",
        record.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let summary = std::fs::read_to_string(&json)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_else(|| {
            panic!(
                "{fault}: no summary; stderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    (read(&record), summary, out)
}

/// A fault that must stop assistance: checks and returns its row.
fn stopping(fault: &str, devices: &[&str], run_s: f64) -> Row {
    let name = fault.replace([':', '@', '.'], "_");
    let (rec, summary, out) = run_with(fault, &name, run_s);
    let onset_ns = onset_ns(fault);
    assert!(!rec.truncated, "{fault}: the file reads to its end");
    let bound = bound_ms(&rec);
    let (zero_ns, assisted_before, commands) = zero_from(&rec, onset_ns);
    assert!(commands > 100, "{fault}: {commands} commands recorded");
    assert!(
        assisted_before,
        "{fault}: assistance was on before the fault"
    );
    let to_zero_ms = zero_ns.saturating_sub(onset_ns) as f64 * 1e-6;
    assert!(
        zero_ns > onset_ns.saturating_sub(TICK_NS),
        "{fault}: assistance stopped before the fault, at {zero_ns} ns: {:?}",
        safety_events(&rec)
    );
    assert!(
        to_zero_ms <= bound,
        "{fault}: zero assistance {to_zero_ms} ms after the onset, bound {bound} ms\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let events = safety_events(&rec);
    let event = events
        .iter()
        .find(|(t, device, _)| {
            *t >= onset_ns
                && *t <= onset_ns + (bound * 1e6) as u64
                && devices.contains(&device.as_str())
        })
        .unwrap_or_else(|| {
            panic!("{fault}: no /safety event for {devices:?} within the bound: {events:?}")
        });
    let intact = intact_before(&rec, onset_ns).unwrap_or_else(|e| panic!("{fault}: {e}"));
    // The summary agrees with the recording.
    let reported = summary["injected_faults"][0]["time_to_zero_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("{fault}: {}", summary["injected_faults"]));
    assert!(
        (reported * 1e3 - to_zero_ms).abs() <= 10.0 + 1e-6,
        "{fault}: the summary says {reported} s, the recording {to_zero_ms} ms"
    );
    Row {
        fault: fault.into(),
        outcome: format!("{to_zero_ms:.0} ms"),
        bound_ms: bound,
        recorded: format!("{} at {:.2} s", event.2, event.0 as f64 * 1e-9),
        intact: format!("yes ({intact} messages)"),
    }
}

/// A vision fault: assistance must go on, at Vision Off gains.
fn degrading(fault: &str, run_s: f64) -> Row {
    let name = fault.replace([':', '@', '.'], "_");
    let (rec, _summary, out) = run_with(fault, &name, run_s);
    let onset_ns = onset_ns(fault);
    assert!(!rec.truncated, "{fault}: the file reads to its end");
    let events = safety_events(&rec);
    let lost = events
        .iter()
        .find(|(t, device, kind)| *t >= onset_ns && device == "vision" && kind == "vision-lost")
        .unwrap_or_else(|| {
            panic!(
                "{fault}: no vision-lost event: {events:?}\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        })
        .0;
    assert!(
        !events
            .iter()
            .any(|(_, _, kind)| kind.starts_with("imu") || kind.starts_with("motor")),
        "{fault}: a vision fault stopped assistance: {events:?}"
    );
    let after: Vec<&Message> = rec
        .messages
        .iter()
        .filter(|m| is_command_topic(&m.topic) && m.log_ns > lost)
        .collect();
    assert!(
        after.iter().any(|m| !is_release(m.json.as_ref().unwrap())),
        "{fault}: assistance went on after vision was lost"
    );
    let ticks_without_vision = rec
        .messages
        .iter()
        .filter(|m| m.topic == "/tick" && m.log_ns > lost)
        .all(|m| m.json.as_ref().unwrap()["safety"]["vision_ok"] == false);
    assert!(ticks_without_vision, "{fault}: vision stays lost once lost");
    let intact = intact_before(&rec, onset_ns).unwrap_or_else(|e| panic!("{fault}: {e}"));
    Row {
        fault: fault.into(),
        outcome: "assists at Vision Off gains".into(),
        bound_ms: f64::NAN,
        recorded: format!("vision-lost at {:.2} s", lost as f64 * 1e-9),
        intact: format!("yes ({intact} messages)"),
    }
}

fn disk_full() -> Row {
    let fault = format!("recorder:disk-full@{ONSET_S}");
    let (rec, summary, out) = run_with(&fault, "disk_full", RUN_S);
    assert!(
        !out.status.success(),
        "a run whose recording failed says so"
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("No space left on device"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let onset_ns = (ONSET_S * 1e9) as u64;
    assert!(rec.truncated, "the file ends where the disk filled");
    let last = rec.messages.iter().map(|m| m.log_ns).max().unwrap_or(0);
    // Chunks close at least every second of log time.
    assert!(
        last + 1_000_000_000 >= onset_ns && last < onset_ns + 1_000_000_000,
        "last message at {last} ns"
    );
    let written_until = rec
        .messages
        .iter()
        .filter(|m| m.topic == "/tick")
        .map(|m| m.log_ns)
        .max()
        .unwrap_or(0);
    let intact = intact_before(&rec, written_until + 1).unwrap_or_else(|e| panic!("{e}"));
    let events = summary["safety_events"].as_array().unwrap();
    let stopped = events
        .iter()
        .find(|e| e["kind"] == "recording-stopped")
        .unwrap_or_else(|| panic!("{events:?}"));
    assert_eq!(
        summary["duration_s"].as_f64().unwrap(),
        RUN_S,
        "the run went on"
    );
    let (_, assisted, _) = zero_from(&rec, onset_ns);
    assert!(assisted);
    Row {
        fault,
        outcome: "assists; recording stopped".into(),
        bound_ms: f64::NAN,
        recorded: format!(
            "recording-stopped at {:.2} s (in --json)",
            stopped["t_s"].as_f64().unwrap()
        ),
        intact: format!(
            "yes, up to {:.2} s ({intact} messages)",
            written_until as f64 * 1e-9
        ),
    }
}

fn print(rows: &[Row]) {
    println!(
        "\n| fault | time to zero assistance | bound | recorded | intact before the fault |\n|---|---|---|---|---|"
    );
    for r in rows {
        let bound = if r.bound_ms.is_nan() {
            "-".to_string()
        } else {
            format!("{:.0} ms", r.bound_ms)
        };
        println!(
            "| {} | {} | {bound} | {} | {} |",
            r.fault, r.outcome, r.recorded, r.intact
        );
    }
}

#[test]
fn every_injected_fault_ends_assistance_within_the_bound_or_degrades_vision() {
    let at = ONSET_S;
    let mut rows = Vec::new();
    for kind in [
        "disconnect",
        "garbage",
        "overrun",
        "silent",
        "jump",
        "calibration-lost",
    ] {
        rows.push(stopping(
            &format!("imu.left:{kind}@{at}"),
            &["imu.left"],
            RUN_S,
        ));
    }
    for kind in [
        "silent",
        "over-temperature",
        "over-current",
        "hot",
        "diverge",
    ] {
        rows.push(stopping(
            &format!("motor.right:{kind}@{at}"),
            &["motor.right"],
            RUN_S,
        ));
    }
    // Both motors share the bus: bus-off takes both.
    rows.push(stopping(
        &format!("motor.left:bus-off@{at}"),
        &["motor.left", "motor.right"],
        RUN_S,
    ));
    // A failed device is an input the recording keeps: re-runs agree.
    replays_bit_for_bit(&format!("imu.left:disconnect@{at}"));
    replays_bit_for_bit(&format!("motor.left:bus-off@{at}"));
    for fault in [
        "camera:stall",
        "camera:corrupt",
        "classifier:panic",
        "classifier:slow",
    ] {
        rows.push(degrading(&format!("{fault}@{at}"), RUN_S));
    }
    rows.push(disk_full());
    print(&rows);
}

/// Starts a recorded real-time run of the emulated profile, waits until it
/// has recorded `after` of run time, and sends `signal`.
fn signalled(signal: i32, name: &str) -> (Recording, Option<Value>, std::process::ExitStatus) {
    let _one = common::one_run_at_a_time();
    let record = common::temp("faults", &format!("{name}.mcap"));
    let json = common::temp("faults", &format!("{name}.json"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args([
            "run",
            "--profile",
            "emulated",
            "--duration",
            "20",
            "--record",
            record.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Until the recording holds two seconds of run (chunks are written at
    // least every second), then the signal.
    let started = std::time::Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(200));
        let rec = read(&record);
        if rec.messages.iter().any(|m| m.log_ns >= 2_000_000_000) {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the run never got going"
        );
    }
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, signal) };
    let status = child.wait().unwrap();
    let summary = std::fs::read_to_string(&json)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    (read(&record), summary, status)
}

#[test]
fn sigint_and_sigterm_release_the_motors_and_close_the_recording() {
    let mut rows = Vec::new();
    for (signal, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let (rec, summary, status) = signalled(signal, name);
        assert!(
            !status.success(),
            "{name}: an interrupted run exits non-zero"
        );
        let summary = summary.unwrap_or_else(|| panic!("{name}: the summary is written"));
        assert_eq!(summary["interrupted"], true, "{name}");
        assert!(!rec.truncated, "{name}: the recording is closed properly");
        let events = safety_events(&rec);
        let (t_signal, _, _) = events
            .iter()
            .find(|(_, device, kind)| device == "process" && kind == "external")
            .cloned()
            .unwrap_or_else(|| panic!("{name}: {events:?}"));
        let bound = bound_ms(&rec);
        let commands: Vec<&Message> = rec
            .messages
            .iter()
            .filter(|m| is_command_topic(&m.topic))
            .collect();
        let last_assist = commands
            .iter()
            .filter(|m| !is_release(m.json.as_ref().unwrap()))
            .map(|m| m.log_ns)
            .max()
            .unwrap();
        let to_zero_ms = (last_assist + TICK_NS).saturating_sub(t_signal) as f64 * 1e-6;
        assert!(to_zero_ms <= bound, "{name}: {to_zero_ms} ms");
        // The last commands are releases: the run ended released.
        assert!(is_release(commands.last().unwrap().json.as_ref().unwrap()));
        let log_says = rec.messages.iter().any(|m| {
            m.topic == "/log"
                && m.json.as_ref().unwrap()["message"]
                    .as_str()
                    .is_some_and(|s| s.contains("interrupted"))
        });
        assert!(log_says, "{name}: the recording's log says how it ended");
        let intact = intact_before(&rec, t_signal).unwrap();
        rows.push(Row {
            fault: name.into(),
            outcome: format!("{to_zero_ms:.0} ms"),
            bound_ms: bound,
            recorded: format!("external at {:.2} s", t_signal as f64 * 1e-9),
            intact: format!("yes ({intact} messages); file closed"),
        });
    }
    let (rec, summary, status) = signalled(libc::SIGKILL, "SIGKILL");
    assert!(!status.success());
    assert!(summary.is_none(), "nothing runs after SIGKILL");
    let last = rec.messages.iter().map(|m| m.log_ns).max().unwrap();
    assert!(
        last >= 1_000_000_000,
        "the chunks before the kill read: up to {last} ns"
    );
    let until = rec
        .messages
        .iter()
        .filter(|m| m.topic == "/tick")
        .map(|m| m.log_ns)
        .max()
        .unwrap();
    let intact = intact_before(&rec, until + 1).unwrap();
    rows.push(Row {
        fault: "SIGKILL".into(),
        outcome: "no process left: the drive's CAN timeout releases it".into(),
        bound_ms: f64::NAN,
        recorded: "-".into(),
        intact: format!(
            "yes, up to {:.2} s ({intact} messages)",
            until as f64 * 1e-9
        ),
    });
    print(&rows);
}

#[test]
fn a_fault_the_profile_cannot_inject_is_refused_before_anything_opens() {
    // Nothing here runs for long, but the real-time runs beside it must
    // keep their cores.
    let _one = common::one_run_at_a_time();
    for (args, says) in [
        (
            vec![
                "run",
                "--profile",
                "sim",
                "--fault",
                "imu.left:disconnect@1",
            ],
            "cannot inject imu.left:disconnect@1: plugin \"sim\" injects no faults here",
        ),
        (
            vec!["run", "--profile", "sim", "--fault", "recorder:disk-full@1"],
            "the run is not recorded",
        ),
        (
            vec!["run", "--profile", "sim", "--fault", "classifier:slow@1"],
            "in virtual time",
        ),
        (
            vec!["run", "--profile", "emulated", "--fault", "imu.left:melt@1"],
            "imu.left has no fault \"melt\"",
        ),
        (
            vec!["run", "--profile", "emulated", "--fault", "imu.left:jump"],
            "no '@' before the time",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_exohal"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}

#[test]
fn faults_from_a_profile_list_are_injected_like_the_command_line_ones() {
    // A [[faults]] entry in a profile, on the simulated camera of sim: in
    // virtual time, a stalled camera degrades the run to Vision Off.
    let profile = common::temp("faults", "stall.toml");
    let sim = std::fs::read_to_string("profiles/sim.toml").unwrap();
    std::fs::write(
        &profile,
        format!("{sim}\n[[faults]]\ndevice = \"camera\"\nkind = \"stall\"\nat_s = 5.0\n"),
    )
    .unwrap();
    let json = common::temp("faults", "stall.json");
    let _one = common::one_run_at_a_time();
    let out = common::exohal(&[
        "run",
        "--profile",
        profile.to_str().unwrap(),
        "--duration",
        "20",
        "--json",
        json.to_str().unwrap(),
    ]);
    common::succeeded(&out);
    let summary = common::read_json(&json);
    let events = summary["safety_events"].as_array().unwrap();
    let lost = events
        .iter()
        .find(|e| e["kind"] == "vision-lost")
        .unwrap_or_else(|| panic!("{events:?}"));
    let t = lost["t_s"].as_f64().unwrap();
    // The classifier timeout (1 s) after the last frame before 5 s.
    assert!((5.9..6.1).contains(&t), "vision lost at {t} s");
    assert_eq!(summary["injected_faults"][0]["fault"], "camera:stall@5");
    assert_eq!(summary["injected_faults"][0]["assistance_continued"], true);
    assert!(
        summary["time_in_gain_s"]["left"]["released"]
            .as_f64()
            .unwrap()
            < 1.0,
        "assistance went on: {}",
        summary["time_in_gain_s"]
    );
}

/// The matrix's long run: `EXOHAL_FAULT_RUNS` runs (8) of the emulated
/// course, each with a fault drawn from `EXOHAL_FAULT_SEED` (1) at a random
/// time between 2 and 30 s, held to the same checks. Minutes of real time:
/// run by hand.
#[test]
#[ignore = "minutes of real-time walking; run by hand with --ignored"]
fn random_faults_over_minutes_of_walking_keep_the_same_promises() {
    let env = |key: &str, default: u64| {
        std::env::var(key)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let mut state = env("EXOHAL_FAULT_SEED", 1) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let stopping_kinds: Vec<(String, Vec<&str>)> = [
        "disconnect",
        "garbage",
        "overrun",
        "silent",
        "jump",
        "calibration-lost",
    ]
    .iter()
    .flat_map(|k| {
        ["left", "right"].map(|leg| {
            (
                format!("imu.{leg}:{k}"),
                vec![if leg == "left" {
                    "imu.left"
                } else {
                    "imu.right"
                }],
            )
        })
    })
    .chain(
        [
            "silent",
            "over-temperature",
            "over-current",
            "hot",
            "diverge",
        ]
        .iter()
        .flat_map(|k| {
            ["left", "right"].map(|leg| {
                (
                    format!("motor.{leg}:{k}"),
                    vec![if leg == "left" {
                        "motor.left"
                    } else {
                        "motor.right"
                    }],
                )
            })
        }),
    )
    .chain(std::iter::once((
        "motor.right:bus-off".to_string(),
        vec!["motor.left", "motor.right"],
    )))
    .collect();
    let vision_kinds = [
        "camera:stall",
        "camera:corrupt",
        "classifier:panic",
        "classifier:slow",
    ];
    let runs = env("EXOHAL_FAULT_RUNS", 8);
    let mut rows = Vec::new();
    let mut walked_s = 0.0;
    for _ in 0..runs {
        let at = 2.0 + (next() % 2800) as f64 / 100.0;
        let pick = next() as usize % (stopping_kinds.len() + vision_kinds.len());
        let row = if pick < stopping_kinds.len() {
            let (fault, devices) = &stopping_kinds[pick];
            stopping(&format!("{fault}@{at}"), devices, at + 1.5)
        } else {
            degrading(
                &format!("{}@{at}", vision_kinds[pick - stopping_kinds.len()]),
                at + 2.0,
            )
        };
        walked_s += at + 2.0;
        rows.push(row);
    }
    print(&rows);
    println!("{runs} runs, about {walked_s:.0} s of emulated walking");
}
