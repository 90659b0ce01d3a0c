//! A real-time run watched and steered live with the clients users have:
//! Foxglove's JavaScript client `@foxglove/ws-protocol` in Node (and in a
//! page in headless Chromium). The client subscribes to every channel,
//! checks each message against its advertised schema and the rates, sets
//! gains within and outside the range and reads them back, marks a trial,
//! calls `/arm` and `/stop`; then the run's summary, its recording, the
//! replay check and `exohal eval` must all hold what it did.
//!
//! Needs Node.js and the packages of `tests/live/package.json` (`npm ci` in
//! `tests/live`); without them each test says it was skipped, and with
//! `EXOHAL_REQUIRE_NODE=1` (CI sets it) it fails instead.

mod common;

use common::{exohal, read_json, succeeded, temp};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn live_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/live")
}

/// Whether Node.js and the client's packages are here.
fn node_ready() -> bool {
    let node = Command::new("node").arg("--version").output();
    let packages = live_dir()
        .join("node_modules/@foxglove/ws-protocol")
        .is_dir();
    if node.is_ok_and(|o| o.status.success()) && packages {
        return true;
    }
    assert!(
        std::env::var_os("EXOHAL_REQUIRE_NODE").is_none(),
        "EXOHAL_REQUIRE_NODE is set but node or tests/live/node_modules is missing (npm ci in tests/live)"
    );
    eprintln!(
        "SKIPPED: node or tests/live/node_modules is missing (install Node.js, then npm ci in tests/live)"
    );
    false
}

/// Whether Debian's Chromium is here (`EXOHAL_CHROMIUM` names another).
fn chromium_ready() -> bool {
    let chromium = std::env::var("EXOHAL_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    let probe = Command::new(&chromium).arg("--version").output();
    if probe.is_ok_and(|o| o.status.success()) {
        return true;
    }
    assert!(
        std::env::var_os("EXOHAL_REQUIRE_CHROMIUM").is_none(),
        "EXOHAL_REQUIRE_CHROMIUM is set but {chromium} does not run"
    );
    eprintln!("SKIPPED: {chromium} does not run (apt-get install chromium)");
    false
}

/// A real-time `exohal run` serving live on a free loopback port, and the
/// URL its startup line gives.
fn start_live_run(args: &[&str]) -> (Child, String, std::thread::JoinHandle<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args(["run", "--realtime", "--live", "127.0.0.1:0"])
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start exohal run");
    let stderr = child.stderr.take().unwrap();
    let (url_tx, url_rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(rest) = line.strip_prefix("live: Foxglove WebSocket server on ") {
                let url = rest
                    .split_whitespace()
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let _ = url_tx.send(url);
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let url = url_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the startup line names the server's address");
    (child, url, reader)
}

fn wait(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            panic!("exohal run did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Runs `node SCRIPT URL ARGS...` in tests/live against a live run, then
/// waits for the run (ending it with SIGTERM once the script is done, where
/// `end`): the script's output, the run's status and stderr.
fn drive(
    script: &str,
    args: &[&str],
    run: (Child, String, std::thread::JoinHandle<String>),
    limit: Duration,
    end: bool,
) -> (std::process::Output, std::process::ExitStatus, String) {
    let (mut child, url, stderr) = run;
    let client = Command::new("node")
        .arg(script)
        .arg(&url)
        .args(args)
        .current_dir(live_dir())
        .output()
        .expect("run node");
    if end {
        // /stop latches and the run goes on: it ends as an operator ends
        // it, with a signal.
        let _ = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status();
    }
    let status = wait(&mut child, limit);
    let stderr = stderr.join().unwrap();
    assert!(
        client.status.success(),
        "{script}: {}\n{}\nexohal: {stderr}",
        String::from_utf8_lossy(&client.stderr),
        String::from_utf8_lossy(&client.stdout)
    );
    (client, status, stderr)
}

#[test]
fn a_real_time_run_is_watched_and_steered_by_foxglove_s_client() {
    if !node_ready() {
        return;
    }
    let _one = common::one_run_at_a_time();
    let recording = temp("live", "steered.mcap");
    let json = temp("live", "steered.json");
    let run = start_live_run(&[
        "--profile",
        "sim",
        "--duration",
        "60",
        "--record",
        recording.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(run.1.starts_with("ws://127.0.0.1:"), "{}", run.1);
    let (client, status, stderr) = drive("node.mjs", &["100"], run, Duration::from_secs(60), true);
    // The SIGTERM after the client ends the run as Ctrl-C does: zero
    // assistance, summary written.
    assert!(!status.success(), "an ended run says it was interrupted");
    assert!(stderr.contains("interrupted"), "{stderr}");

    // Every channel of the recording, advertised as the recording declares
    // it: topic, schema name, JSON Schema.
    let seen: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    let advertised = seen["channels"].as_object().unwrap();
    assert_eq!(advertised.len(), exohal_hal::record::Channel::ALL.len());
    for channel in exohal_hal::record::Channel::ALL {
        let live = &advertised[channel.topic()];
        assert_eq!(
            live["schemaName"],
            channel.schema_name(),
            "{}",
            channel.topic()
        );
        assert_eq!(live["schemaEncoding"], "jsonschema");
        assert_eq!(live["encoding"], "json");
        assert_eq!(
            live["schema"].as_str().unwrap().as_bytes(),
            channel.schema(),
            "{}",
            channel.topic()
        );
    }

    let summary = read_json(&json);
    let live = &summary["live"];
    assert!(live["clients"].as_u64() >= Some(1), "{live}");
    assert!(live["messages"].as_u64() > Some(1000), "{live}");
    assert_eq!(live["control"], true);
    // A client that keeps up misses nothing.
    assert_eq!(live["dropped"], 0, "{live}");
    assert_eq!(live["behind"], serde_json::json!([]), "{live}");
    let operator: Vec<&serde_json::Value> = summary["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["device"] == "operator")
        .collect();
    for kind in ["parameter-set", "parameter-refused", "mark", "arm", "stop"] {
        let event = operator.iter().find(|e| e["kind"] == kind);
        let event = event.unwrap_or_else(|| panic!("no operator event {kind}: {operator:?}"));
        // Named by its id and the address it connected from.
        let client = event["client"].as_str().unwrap_or_default();
        let (id, from) = client
            .strip_prefix("client ")
            .and_then(|rest| rest.split_once(" from "))
            .unwrap_or_else(|| panic!("{event}"));
        assert!(id.parse::<u32>().is_ok(), "{event}");
        let from: std::net::SocketAddr = from.parse().unwrap_or_else(|e| panic!("{e}: {event}"));
        assert!(from.ip().is_loopback() && from.port() != 0, "{event}");
    }
    // /stop latched zero assistance and the run went on; /arm re-armed it.
    let at = |kind: &str| {
        summary["safety_events"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["kind"] == kind)
            .and_then(|e| e["t_s"].as_f64())
    };
    let (stopped, rearmed) = (at("stop").unwrap(), at("re-armed"));
    assert!(
        rearmed.is_some_and(|r| r > stopped),
        "re-armed after the stop at {stopped} s: {:?}",
        summary["safety_events"]
    );
    assert_eq!(
        operator
            .iter()
            .filter(|e| e["kind"] == "parameter-refused")
            .count(),
        3,
        "out of range, a bad mode and an unknown name: {operator:?}"
    );

    // The recording holds every change at its tick: the re-run reproduces
    // the steered run bit for bit.
    let check = succeeded(&exohal(&["replay", recording.to_str().unwrap(), "--check"]));
    assert!(check.contains("reproduced bit for bit"), "{check}");
    let eval_json = temp("live", "eval.json");
    let text = succeeded(&exohal(&[
        "eval",
        recording.to_str().unwrap(),
        "--json",
        eval_json.to_str().unwrap(),
    ]));
    assert!(text.contains("mark at "), "{text}");
    let eval = read_json(&eval_json);
    assert_eq!(eval["marks"][0]["label"], "trial 1", "{}", eval["marks"]);

    // A change is made between ticks and applied at each leg's next step
    // start, never mid-step.
    let read = exohal_hal::record::reader::Recording::read(&recording).unwrap();
    let mut changes = Vec::new();
    let mut gain = [None::<f64>; 2];
    let mut steered_at = None;
    let mut applied = false;
    for m in &read.messages {
        match &m.recorded {
            exohal_hal::record::reader::Recorded::Tick(t) => {
                if let Some(settings) = t.events.assist {
                    changes.push(settings);
                    steered_at.get_or_insert(t.t_ns);
                }
            }
            exohal_hal::record::reader::Recorded::Leg(leg, l) => {
                let g = l.telemetry.gain_rad;
                if let Some(before) = gain[*leg] {
                    assert!(
                        before == g || l.telemetry.step_start,
                        "the gain changed mid-step at {} ns: {before} -> {g}",
                        l.t_ns
                    );
                }
                gain[*leg] = Some(g);
                applied |= g == 2.0 && l.telemetry.step_start;
            }
            _ => {}
        }
    }
    assert_eq!(changes.len(), 2, "1.5 on IS, then 2 on LG: {changes:?}");
    assert_eq!(changes[0].gains.incline_stairs, 1.5);
    assert_eq!(changes[1].gains.level_ground, 2.0);
    assert!(steered_at.is_some());
    assert!(
        applied,
        "the level-ground gain of 2 rad took effect at a step start"
    );
}

#[test]
fn the_same_client_runs_in_a_page_in_headless_chromium() {
    if !node_ready() || !chromium_ready() {
        return;
    }
    let _one = common::one_run_at_a_time();
    let json = temp("live", "browser.json");
    // The page's own origin is allowed; the same page served as
    // http://localhost:PORT (another origin) is not, and its frame cannot
    // connect.
    let page_port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
        .to_string();
    let allowed = format!("live.allowed_origins=[\"http://127.0.0.1:{page_port}\"]");
    let run = start_live_run(&[
        "--profile",
        "sim",
        "--duration",
        "90",
        "--set",
        &allowed,
        "--json",
        json.to_str().unwrap(),
    ]);
    let (client, status, stderr) = drive(
        "browser.mjs",
        &[&page_port],
        run,
        Duration::from_secs(90),
        true,
    );
    let seen: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    assert_eq!(
        seen["probe"]["opened"], false,
        "a page of another origin connected: {}",
        seen["probe"]
    );
    assert!(
        !status.success() && stderr.contains("interrupted"),
        "{stderr}"
    );
    let summary = read_json(&json);
    assert!(
        summary["live"]["clients"].as_u64() >= Some(1),
        "{}",
        summary["live"]
    );
    let stops = summary["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["device"] == "operator" && e["kind"] == "stop")
        .count();
    assert_eq!(stops, 1, "the page's /stop is the run's operator event");
    let live = &summary["live"];
    assert!(live["refused"].as_u64() >= Some(1), "{live}");
    let refusals = live["refusals"].to_string();
    assert!(
        refusals.contains(&format!(
            "origin \\\"http://localhost:{page_port}\\\" may not connect"
        )),
        "{refusals}"
    );
}

#[test]
fn garbage_floods_and_a_client_gone_mid_call_change_nothing_in_the_run() {
    if !node_ready() {
        return;
    }
    let _one = common::one_run_at_a_time();
    let json = temp("live", "abused.json");
    let run = start_live_run(&[
        "--profile",
        "sim",
        "--duration",
        "12",
        "--json",
        json.to_str().unwrap(),
    ]);
    let (client, status, stderr) = drive("abuse.mjs", &[], run, Duration::from_secs(60), false);
    // The run went on to its end, assisting, steered by nobody.
    assert!(status.success(), "{stderr}");
    let summary = read_json(&json);
    // The flooding client stayed connected (answering each refusal would
    // have filled its queue and cut it off), told of at most 10 refusals a
    // second, and once of the rest.
    let report: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    assert_eq!(report["closed_by_server"], false, "{report}");
    let told = report["told"].as_u64().unwrap();
    assert!((10..100).contains(&told), "told of {told} refusals");
    assert!(
        summary["live"]["behind"]
            .as_array()
            .unwrap()
            .iter()
            .all(|b| b["disconnected"] == false),
        "{}",
        summary["live"]
    );
    assert_eq!(summary["interrupted"], false);
    assert!(
        summary["duration_s"].as_f64() > Some(11.9),
        "{}",
        summary["duration_s"]
    );
    let events = summary["safety_events"].as_array().unwrap();
    assert!(
        events.iter().all(|e| e["device"] == "operator"
            || e["kind"] == "vision-lost"
            || e["kind"] == "vision-restored"),
        "no fault: {events:?}"
    );
    assert!(
        !events.iter().any(|e| e["kind"] == "parameter-set"),
        "nothing was set: {events:?}"
    );
    // 4000 refusals in about a second: the first 10 a second recorded,
    // the rest counted.
    let refused = events
        .iter()
        .filter(|e| e["kind"] == "parameter-refused")
        .count();
    assert!((10..100).contains(&refused), "{refused} refusals recorded");
    assert!(
        events
            .iter()
            .any(|e| e["action"].as_str().is_some_and(|a| a.contains(
                "20 parameters in one request: the first 16 are taken, the other 4 ignored"
            ))),
        "{events:?}"
    );
    let not_recorded = summary["live"]["refusals_not_recorded"].as_u64().unwrap();
    assert!(
        not_recorded + refused as u64 >= 3900,
        "{not_recorded} not recorded, {refused} recorded"
    );
}

#[test]
fn what_a_client_that_falls_behind_misses_is_counted_and_a_stalled_one_holds_nothing_up() {
    if !node_ready() {
        return;
    }
    let _one = common::one_run_at_a_time();
    let json = temp("live", "behind.json");
    const BACKLOG: u64 = 256;
    let (mut run, url, stderr) = start_live_run(&[
        "--profile",
        "sim",
        "--duration",
        "20",
        "--set",
        &format!("live.client_backlog={BACKLOG}"),
        // Every frame: more bytes a second, so that the socket's buffers
        // fill within the pause.
        "--set",
        "live.camera_fps=30",
        "--json",
        json.to_str().unwrap(),
    ]);
    let started = Instant::now();
    // The first client stops reading from 1 s to 13 s; the second from 1 s
    // on, still stalled when the run ends.
    let mut clients = Command::new("node")
        .args(["slow.mjs", &url, "13"])
        .current_dir(live_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run node");
    let status = wait(&mut run, Duration::from_secs(60));
    let took = started.elapsed();
    let stalled_throughout = clients.try_wait().unwrap().is_none();
    let _ = clients.kill();
    let clients = clients.wait_with_output().unwrap();
    let stderr = stderr.join().unwrap();
    assert!(status.success(), "{stderr}");
    assert!(
        stalled_throughout,
        "the stalled client was there until the run ended: {}",
        String::from_utf8_lossy(&clients.stderr)
    );
    // The run ended on time: the server's stop gives a client that reads
    // nothing 1 s for its last message, not forever.
    assert!(took < Duration::from_secs(20 + 10), "the run took {took:?}");

    let report: serde_json::Value = serde_json::from_slice(
        clients
            .stdout
            .split(|&b| b == b'\n')
            .next()
            .expect("the first client's report"),
    )
    .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&clients.stdout)));
    let summary = read_json(&json);
    let live = &summary["live"];
    assert_eq!(live["clients"], 2, "{live}");
    assert_eq!(live["queue_dropped"], 0, "{live}");
    let behind = live["behind"].as_array().unwrap();
    assert_eq!(behind.len(), 2, "both fell behind: {live}");
    let lost: Vec<u64> = behind
        .iter()
        .map(|b| b["dropped"].as_u64().unwrap())
        .collect();
    assert_eq!(live["dropped"].as_u64(), Some(lost[0] + lost[1]), "{live}");
    // The first client connected first: the lower id. What it can prove it
    // missed (the gaps in three channels' tick times) is at most what the
    // server says it lost, and what it received and lost together is
    // everything handed to the server while it was subscribed, but for
    // what its outbox still held at the stop.
    let first = &behind[0];
    let missed: u64 = report["missed"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    let received = report["total"].as_u64().unwrap();
    let messages = live["messages"].as_u64().unwrap();
    assert!(missed > 0, "the first client missed nothing: {report}");
    assert!(lost[0] >= missed, "{first} but the client missed {missed}");
    assert!(
        received + lost[0] <= messages && received + lost[0] + BACKLOG >= messages,
        "received {received} + lost {} against {messages} handed to the server",
        lost[0]
    );
    assert_eq!(first["disconnected"], false, "{first}");
    assert!(
        report["statuses"].as_array().unwrap().is_empty(),
        "{report}"
    );
    // The summary says who fell behind, and by how much.
    let mut printed = String::new();
    std::io::Read::read_to_string(&mut run.stdout.take().unwrap(), &mut printed).unwrap();
    assert!(
        printed.contains(&format!(
            "client {} fell behind: {} messages dropped from its outbox ([live] client_backlog)",
            first["client"], lost[0]
        )),
        "{printed}"
    );
}

/// The value at `path` (`telemetry.gain_rad`, `truth[0]`) in `json`.
fn field<'a>(json: &'a serde_json::Value, path: &str) -> Option<&'a serde_json::Value> {
    let mut at = json;
    for part in path.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((name, rest)) => (name, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        at = at.get(name)?;
        if let Some(i) = index {
            at = at.get(i)?;
        }
    }
    Some(at)
}

#[test]
fn the_foxglove_layout_names_what_a_recording_has() {
    // The layout of docs/foxglove/ opens a recording as it opens a live
    // run: every topic, field and service it names is one exohal has.
    let layout_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/foxglove/exohal.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&layout_path).unwrap()).unwrap();
    let recording = temp("live", "layout.mcap");
    succeeded(&exohal(&[
        "run",
        "--profile",
        "sim",
        "--duration",
        "3",
        "--record",
        recording.to_str().unwrap(),
    ]));
    let read = exohal_hal::record::reader::Recording::read(&recording).unwrap();
    let first = |topic: &str| -> Option<serde_json::Value> {
        read.messages
            .iter()
            .find(|m| m.topic == topic && !m.json.is_empty())
            .map(|m| serde_json::from_slice(&m.json).unwrap())
    };
    let topics: std::collections::BTreeSet<&str> =
        read.messages.iter().map(|m| m.topic.as_str()).collect();
    let mut checked = 0;
    for (id, config) in layout["configById"].as_object().unwrap() {
        let kind = id.split('!').next().unwrap();
        let mut paths: Vec<&str> = Vec::new();
        for key in ["paths"] {
            if let Some(list) = config[key].as_array() {
                paths.extend(list.iter().filter_map(|p| p["value"].as_str()));
            }
        }
        match kind {
            "Plot" | "StateTransitions" => {}
            "Image" => {
                let topic = config["imageMode"]["imageTopic"].as_str().unwrap();
                assert!(topics.contains(topic), "{id}: no topic {topic}");
                checked += 1;
            }
            "RawMessages" => {
                let topic = config["topicPath"].as_str().unwrap();
                assert!(
                    exohal_hal::record::Channel::ALL
                        .iter()
                        .any(|c| c.topic() == topic),
                    "{id}: {topic}"
                );
                checked += 1;
            }
            "RosOut" => {
                assert_eq!(config["topicToRender"], "/log", "{id}");
                assert!(topics.contains("/log"));
                checked += 1;
            }
            "CallService" => {
                let service = config["serviceName"].as_str().unwrap();
                assert!(
                    ["/arm", "/stop", "/mark"].contains(&service),
                    "{id}: {service}"
                );
                checked += 1;
            }
            "Parameters" => checked += 1,
            other => panic!("{id}: a panel the test does not know ({other})"),
        }
        for path in paths {
            let (topic, fields) = path.split_once('.').unwrap();
            let message = first(topic).unwrap_or_else(|| panic!("{id}: no message on {topic}"));
            assert!(
                field(&message, fields).is_some(),
                "{id}: {path} is not in {message}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 15, "{checked} checks");
}
