//! Recording runs to MCAP and reading them back: the round trip, the
//! refusal to overwrite, a SIGKILLed recorder, the deterministic re-run, and
//! Python's `mcap` reader on our files.

use exohal_hal::record::reader::{Recorded, Recording};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common;
use common::exohal;

fn temp(name: &str) -> PathBuf {
    common::temp("record", name)
}

/// Records `seconds` of the sim profile to a fresh file and returns it with
/// the run's JSON summary.
fn record(name: &str, seconds: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let path = temp(name);
    let json = temp(&format!("{name}.json"));
    let mut args = vec![
        "run",
        "--profile",
        "sim",
        "--duration",
        seconds,
        "--record",
        path.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = exohal(&args);
    common::succeeded(&out);
    let summary = common::read_json(&json);
    (path, summary)
}

fn count(recording: &Recording, topic: &str) -> u64 {
    recording
        .messages
        .iter()
        .filter(|m| m.topic == topic)
        .count() as u64
}

#[test]
fn a_recorded_run_reads_back_with_every_tick_frame_and_log_line() {
    let (path, summary) = record("round-trip.mcap", "4", &[]);
    let recording = Recording::read(&path).unwrap();
    assert_eq!(recording.truncated, None);
    let ticks = summary["counts"]["ticks"].as_u64().unwrap();
    let frames = summary["counts"]["frames"].as_u64().unwrap();
    assert_eq!(ticks, 401);
    assert!(frames >= 120, "{frames} frames in 4 s at 30 Hz");
    for topic in [
        "/tick",
        "/controller/left",
        "/controller/right",
        "/motor/left/command",
        "/motor/right/command",
        "/imu/left",
        "/imu/right",
        "/motor/left/state",
        "/motor/right/state",
    ] {
        assert_eq!(count(&recording, topic), ticks, "{topic}");
    }
    assert_eq!(count(&recording, "/camera"), frames);
    assert_eq!(count(&recording, "/camera/truth"), frames);
    // Every classification delivered to the controller; one still in
    // flight (its modelled latency not yet over) when the run ends is not.
    let classified = summary["counts"]["classified"].as_u64().unwrap();
    let delivered = count(&recording, "/classification");
    assert!(
        delivered <= classified && delivered + 1 >= classified,
        "{delivered} delivered of {classified}"
    );
    assert_eq!(summary["recording"]["dropped"], 0);
    assert_eq!(
        summary["recording"]["messages"].as_u64().unwrap(),
        recording.messages.len() as u64
    );
    // Frames are JPEG, of the profile's size.
    let Some(Recorded::Frame { jpeg, .. }) = recording
        .messages
        .iter()
        .find(|m| m.topic == "/camera")
        .map(|m| &m.recorded)
    else {
        panic!("no frame")
    };
    assert_eq!(&jpeg[..3], &[0xff, 0xd8, 0xff], "a JPEG starts with SOI");
    // Start and end are logged.
    let logs: Vec<&str> = recording
        .messages
        .iter()
        .filter_map(|m| match &m.recorded {
            Recorded::Log(_, text) => Some(text.as_str()),
            _ => None,
        })
        .collect();
    assert!(logs[0].starts_with("run started"), "{logs:?}");
    assert_eq!(logs.last(), Some(&"run ended"));
    // The profile is there, and it is the one that ran.
    let toml = recording.profile_toml().expect("profile metadata");
    assert!(toml.contains("duration_s = 4"), "{toml}");
    // Values read back as they were: the decided class of the last tick
    // matches the summary's time in gain being spent somewhere, and the
    // tick times are the 100 Hz grid.
    let times: Vec<u64> = recording
        .messages
        .iter()
        .filter_map(|m| match &m.recorded {
            Recorded::Tick(t) => Some(t.t_ns),
            _ => None,
        })
        .collect();
    assert!(
        times
            .iter()
            .enumerate()
            .all(|(i, &t)| t == i as u64 * 10_000_000)
    );
    // The recorded outputs score to the run's own summary.
    let mut scorer = exohal_hal::StepScorer::new();
    let mut tick = None;
    let mut legs = [exohal_core::LegTelemetry::default(); 2];
    let mut commands = [exohal_core::MotorCommand::Release; 2];
    let mut flush = |tick: &Option<exohal_hal::record::TickMessage>,
                     legs: &[exohal_core::LegTelemetry; 2],
                     commands: &[exohal_core::MotorCommand; 2]| {
        if let Some(t) = tick {
            let out = exohal_core::TickOutput {
                t_ns: t.t_ns,
                commands: *commands,
                legs: *legs,
                safety: t.safety,
                rejected_classifications: t.rejected_classifications,
            };
            scorer.observe(&out, t.truth);
        }
    };
    for m in &recording.messages {
        match &m.recorded {
            Recorded::Tick(t) => {
                flush(&tick, &legs, &commands);
                tick = Some(*t);
            }
            Recorded::Leg(leg, l) => legs[*leg] = l.telemetry,
            Recorded::Command(leg, c) => commands[*leg] = c.command,
            _ => {}
        }
    }
    flush(&tick, &legs, &commands);
    let score = scorer.score();
    assert_eq!(
        serde_json::json!({"left": score.steps[0], "right": score.steps[1]}),
        summary["steps"]
    );
    assert_eq!(serde_json::json!(score.confusion), summary["confusion"]);
}

#[test]
fn an_existing_file_is_never_overwritten() {
    let path = temp("existing.mcap");
    std::fs::write(&path, b"precious").unwrap();
    let out = exohal(&[
        "run",
        "--profile",
        "sim",
        "--duration",
        "1",
        "--record",
        path.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(path.to_str().unwrap()) && stderr.contains("never overwritten"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");
}

#[test]
fn the_re_run_reproduces_a_recording_bit_for_bit() {
    let (path, _) = record("check.mcap", "6", &[]);
    let out = exohal(&["replay", path.to_str().unwrap(), "--check"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("reproduced bit for bit: 601 ticks"),
        "{stdout}"
    );
}

/// Copies the recording at `from` to `to`, passing each message's JSON
/// through `edit` (topic, log time, JSON) and keeping everything else.
fn rewrite(from: &Path, to: &Path, edit: &mut dyn FnMut(&str, u64, &mut serde_json::Value)) {
    let bytes = std::fs::read(from).unwrap();
    let mut writer = mcap::Writer::new(std::fs::File::create(to).unwrap()).unwrap();
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = record.unwrap() {
            writer.write_metadata(&m).unwrap();
        }
    }
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let mut message = message.unwrap();
        let mut value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        edit(&message.channel.topic, message.log_time, &mut value);
        message.data = serde_json::to_vec(&value).unwrap().into();
        writer.write(&message).unwrap();
    }
    writer.finish().unwrap();
}

#[test]
fn check_reports_exactly_the_command_that_was_edited() {
    let (path, _) = record("edit-source.mcap", "6", &[]);
    let edited = temp("edited.mcap");
    // One command of the right motor, 3.5 s in, while assisting.
    let target_ns = 3_500_000_000u64;
    let mut original = None;
    rewrite(&path, &edited, &mut |topic, log_ns, value| {
        if topic == "/motor/right/command" && log_ns == target_ns {
            let v = value["command"]["velocity_rad_s"]
                .as_f64()
                .expect("a velocity command");
            original = Some(v);
            value["command"]["velocity_rad_s"] = serde_json::json!(v + 0.25);
        }
    });
    let original = original.expect("the command at 3.5 s was found");
    // The unedited copy still checks, so the rewrite itself is faithful.
    let copy = temp("copy.mcap");
    rewrite(&path, &copy, &mut |_, _, _| {});
    assert!(
        exohal(&["replay", copy.to_str().unwrap(), "--check"])
            .status
            .success()
    );

    let out = exohal(&["replay", edited.to_str().unwrap(), "--check"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let expected = format!(
        "first divergence at t = 3.500 s (3500000000 ns), channel /motor/right/command, field command.velocity_rad_s: recorded {}, re-run {}",
        serde_json::json!(original + 0.25),
        serde_json::json!(original)
    );
    assert!(stderr.contains(&expected), "{stderr}\nexpected: {expected}");
}

/// Starts recording the whole protocol (every frame rendered: minutes) to
/// `path` and returns once the file holds `bytes`.
fn recording_in_background(path: &Path, bytes: u64) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args([
            "run",
            "--profile",
            "sim",
            "--record",
            path.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while std::fs::metadata(path).map_or(0, |m| m.len()) < bytes {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the recording never grew"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

#[test]
fn a_sigkilled_recording_streams_up_to_its_last_complete_chunk() {
    // The whole protocol with every frame rendered takes minutes; it is
    // killed a few seconds in, mid-chunk.
    let path = temp("killed.mcap");
    let mut child = recording_in_background(&path, 3_000_000);
    std::thread::sleep(Duration::from_millis(300));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let recording = Recording::read(&path).unwrap();
    let ticks: Vec<u64> = recording
        .messages
        .iter()
        .filter_map(|m| match &m.recorded {
            Recorded::Tick(t) => Some(t.t_ns),
            _ => None,
        })
        .collect();
    assert!(ticks.len() > 300, "only {} ticks survived", ticks.len());
    assert!(
        ticks
            .iter()
            .enumerate()
            .all(|(i, &t)| t == i as u64 * 10_000_000),
        "ticks are contiguous from the start"
    );
    assert!(
        recording.truncated.is_some(),
        "a killed writer leaves no summary"
    );
    // What survived replays bit for bit.
    let out = exohal(&["replay", path.to_str().unwrap(), "--check"]);
    common::succeeded(&out);
    // Python's streaming reader gets the same messages, then the end.
    if python_mcap() {
        let script = r#"
import sys
from mcap.reader import NonSeekingReader
from mcap.exceptions import McapError
n = 0
with open(sys.argv[1], "rb") as f:
    try:
        for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
            n += 1
    except McapError:
        pass
print(n)
"#;
        let out = Command::new(common::python())
            .args(["-c", script, path.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let n: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
        assert_eq!(n, recording.messages.len());
    }
}

/// Whether python3 can import `mcap` (see `common::python_has`).
fn python_mcap() -> bool {
    common::python_has("mcap", "mcap")
}

/// Python's `mcap` package, as users read recordings.
#[test]
fn pythons_mcap_reader_opens_a_recording() {
    if !python_mcap() {
        return;
    }
    let (path, summary) = record("python.mcap", "2", &[]);
    let script = r#"
import base64, json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    counts = {}
    for schema, channel, message in reader.iter_messages():
        data = json.loads(message.data)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "/camera":
            assert schema.name == "foxglove.CompressedImage", schema.name
            assert base64.b64decode(data["data"])[:2] == b"\xff\xd8"
            assert data["format"] == "jpeg"
        if channel.topic == "/log":
            assert schema.name == "foxglove.Log"
    profile = [m for m in reader.iter_metadata() if m.name == "exohal.profile"]
    assert len(profile) == 1
    chunks = {c.compression for c in summary.chunk_indexes}
    print(json.dumps({"counts": counts, "compression": sorted(chunks)}))
"#;
    let out = Command::new(common::python())
        .args(["-c", script, path.to_str().unwrap()])
        .output()
        .unwrap();
    common::succeeded(&out);
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(seen["compression"], serde_json::json!(["zstd"]));
    assert_eq!(seen["counts"]["/tick"], summary["counts"]["ticks"]);
    assert_eq!(seen["counts"]["/camera"], summary["counts"]["frames"]);
}

#[test]
fn the_replay_profile_plays_a_recording_back_to_the_same_decisions() {
    let (path, original) = record("replayed.mcap", "8", &[]);
    let json = temp("replayed.json");
    let out = exohal(&[
        "run",
        "--profile",
        "replay",
        "--set",
        &format!("replay.file={}", path.display()),
        "--json",
        json.to_str().unwrap(),
    ]);
    common::succeeded(&out);
    let replayed = common::read_json(&json);
    for key in [
        "steps",
        "confusion",
        "step_precision",
        "transition_accuracy",
    ] {
        assert_eq!(replayed[key], original[key], "{key}");
    }
    assert_eq!(replayed["counts"]["ticks"], original["counts"]["ticks"]);

    let out = exohal(&["run", "--profile", "replay"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("replay.file is not set"), "{stderr}");
}

#[test]
fn a_replay_of_what_is_no_file_is_refused_at_once() {
    // A FIFO with no writer would block the open (and a run takes its
    // signals as a request to stop, which a blocked open never reads);
    // a device would be read without end.
    let fifo = common::temp("record", "no-writer.fifo");
    let c_path = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
    for file in [fifo.to_str().unwrap(), "/dev/zero"] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
            .args(["run", "--profile", "replay", "--set"])
            .arg(format!("replay.file={file}"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let started = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if started.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                panic!("replay.file={file} hangs");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let out = child.wait_with_output().unwrap();
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("not a regular file"), "{file}: {stderr}");
    }
    let _ = std::fs::remove_file(&fifo);
}

#[test]
fn a_counterfactual_replay_reports_the_steps_whose_gain_changed() {
    let (path, _) = record("counterfactual-source.mcap", "30", &[]);
    let original = Recording::read(&path).unwrap();
    // The steps the recorded run spent in a stair gain: a classifier that
    // always says level ground changes exactly those.
    let stair_steps = original
        .messages
        .iter()
        .filter(|m| {
            matches!(&m.recorded, Recorded::Leg(_, l)
                if l.telemetry.step_start && l.telemetry.gain_class != exohal_core::Terrain::LevelGround)
        })
        .count();
    assert!(stair_steps > 5, "the first 30 s reach the stairs");
    let out_path = temp("counterfactual.mcap");
    let out = exohal(&[
        "replay",
        path.to_str().unwrap(),
        "--classifier",
        "constant",
        "--set",
        "classifier.terrain=LG",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(&format!("{stair_steps} of ")),
        "expected {stair_steps} changed steps: {stdout}"
    );
    assert!(stdout.contains("IS -> LG"), "{stdout}");
    assert!(
        stdout.contains("per-step precision, re-run: IS -, LG "),
        "{stdout}"
    );
    // The re-run is a recording like any other: it checks bit for bit.
    assert!(
        exohal(&["replay", out_path.to_str().unwrap(), "--check"])
            .status
            .success()
    );
}

#[test]
fn a_real_time_recording_counts_its_drops_and_re_runs_bit_for_bit() {
    // The real-time runner: the control loop never waits for the recorder,
    // frames come from the vision thread. At 100 Hz nothing should drop.
    let (path, summary) = record("realtime.mcap", "2", &["--realtime"]);
    assert_eq!(summary["recording"]["dropped"], 0, "{summary}");
    // The vision thread renders as fast as the machine lets it: some frames.
    assert!(summary["recording"]["frames"].as_u64().unwrap() > 5);
    // What the OS granted or refused is in the log, refusals as warnings.
    let recording = Recording::read(&path).unwrap();
    let privileges: Vec<(u8, String)> = recording
        .messages
        .iter()
        .filter_map(|m| match &m.recorded {
            Recorded::Log(level, text) if text.starts_with("SCHED_FIFO") => {
                Some((*level, text.clone()))
            }
            _ => None,
        })
        .collect();
    assert_eq!(privileges.len(), 1, "{privileges:?}");
    let (level, text) = &privileges[0];
    assert_eq!(
        *level,
        if text.contains("refused") { 3 } else { 2 },
        "{text}"
    );
    let out = exohal(&["replay", path.to_str().unwrap(), "--check"]);
    common::succeeded(&out);
}

#[test]
fn a_sigterm_during_a_recorded_run_is_logged_closed_and_re_runs_bit_for_bit() {
    let path = temp("sigterm.mcap");
    let mut child = recording_in_background(&path, 1_000_000);
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert!(!status.success(), "an interrupted run exits non-zero");

    let recording = Recording::read(&path).unwrap();
    assert_eq!(recording.truncated, None, "the file was closed properly");
    let logs: Vec<(u8, &str)> = recording
        .messages
        .iter()
        .filter_map(|m| match &m.recorded {
            Recorded::Log(level, text) => Some((*level, text.as_str())),
            _ => None,
        })
        .collect();
    assert!(
        logs.iter()
            .any(|(level, text)| *level == 3 && text.contains("safety: external")),
        "the fault is a warning: {logs:?}"
    );
    assert!(
        logs.last()
            .is_some_and(|(_, text)| text.starts_with("run interrupted")),
        "{logs:?}"
    );
    // The external fault is replayed at its tick, so the ramp-down re-runs too.
    let out = exohal(&["replay", path.to_str().unwrap(), "--check"]);
    common::succeeded(&out);
}
