//! `exohal replay FILE --check`: the deterministic re-run.
//!
//! The controller is rebuilt from the profile recorded in the file and fed,
//! tick by tick, exactly what it was fed during the run (the recorded IMU
//! samples, motor feedback and classifications, the external fault and the
//! arming the runner reported). Every recorded output (`/tick`,
//! `/controller/*`, `/motor/*/command`) is compared with the re-run's, field
//! by field, floats bit for bit. The first difference is reported with its
//! time, channel, field and both values.

use crate::error::AnalysisError;
use exohal_core::{
    Classification, Controller, ImuSample, MotorState, Terrain, TickInput, TickOutput,
};
use exohal_hal::record::reader::{MessageSource, Pixels, Recorded, Recording, RecordingReader};
use exohal_hal::record::{CommandMessage, LegMessage, TickMessage};
use exohal_hal::{Profile, Registry};
use serde::Serialize;
use serde_json::Value;
use std::fmt;
use std::path::Path;

/// The first place a re-run differs from its recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// Log time of the message, ns.
    pub t_ns: u64,
    /// The channel.
    pub topic: String,
    /// The field, as a dotted path inside the message.
    pub field: String,
    /// The recorded value, as JSON.
    pub recorded: String,
    /// The re-run's value, as JSON.
    pub rerun: String,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "first divergence at t = {:.3} s ({} ns), channel {}, field {}: recorded {}, re-run {}",
            self.t_ns as f64 * 1e-9,
            self.t_ns,
            self.topic,
            self.field,
            self.recorded,
            self.rerun
        )
    }
}

/// What the check found.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    /// Ticks re-run.
    pub ticks: u64,
    /// Output messages compared.
    pub compared: u64,
    /// The first difference, if any.
    pub divergence: Option<Divergence>,
    /// Why the file ended early, if it did.
    pub truncated: Option<String>,
}

/// Why a check could not run at all.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The file cannot be read.
    #[error(transparent)]
    Read(#[from] exohal_hal::record::reader::ReadError),
    /// The recording cannot be re-run.
    #[error("{path}: {message}")]
    Recording {
        /// The file.
        path: String,
        /// What is missing or wrong.
        message: String,
    },
}

/// Re-runs the controller on the recording at `path`, reading it forward
/// once (memory does not grow with its length).
pub fn check(path: &Path, registry: &Registry) -> Result<CheckReport, CheckError> {
    let mut reader = RecordingReader::open(path, Pixels::Skip)?;
    check_source(&mut reader, &path.display().to_string(), registry)
}

/// [`check`] on a recording already read; `origin` names it in errors.
pub fn check_recording(
    recording: &Recording,
    origin: &str,
    registry: &Registry,
) -> Result<CheckReport, CheckError> {
    check_source(&mut recording.cursor(), origin, registry)
}

/// [`check`] on the messages `source` reads; `origin` names it in errors.
pub fn check_source(
    source: &mut dyn MessageSource,
    origin: &str,
    registry: &Registry,
) -> Result<CheckReport, CheckError> {
    let problem = |message: String| CheckError::Recording {
        path: origin.to_string(),
        message,
    };
    let toml = source
        .profile_toml()
        .ok_or_else(|| problem("no exohal.profile metadata: not recorded by exohal run".into()))?
        .to_string();
    let profile = registry
        .parse_profile(&format!("{origin} (recorded profile)"), &toml, &[])
        .map_err(|e| problem(e.to_string()))?;
    let mut controller = Controller::new(profile.controller).map_err(|e| problem(e.to_string()))?;

    let mut imu: [Option<ImuSample>; 2] = [None; 2];
    let mut motor: [Option<MotorState>; 2] = [None; 2];
    let mut classifications: Vec<Classification> = Vec::new();
    let mut output: Option<TickOutput> = None;
    let mut report = CheckReport {
        ticks: 0,
        compared: 0,
        divergence: None,
        truncated: None,
    };
    while let Some(message) = source.next_message()? {
        let rerun: Option<Value> = match &message.recorded {
            Recorded::Imu(leg, sample) => {
                imu[*leg] = Some(*sample);
                None
            }
            Recorded::MotorState(leg, state) => {
                motor[*leg] = Some(*state);
                None
            }
            Recorded::Classification(c) => {
                classifications.push(*c);
                None
            }
            Recorded::Tick(tick) => {
                if tick.events.external_fault {
                    controller.report_external_fault();
                }
                // An operator's change of mode and gains, made at this tick.
                if let Some(settings) = tick.events.assist {
                    let _ = controller.set_assist(settings);
                }
                for leg in exohal_core::Leg::BOTH {
                    let bits = exohal_hal::run::devices::device_error_bit::IMU[leg.index()];
                    if tick.events.device_errors & bits != 0 {
                        controller.report_device_error(leg, true);
                    }
                    let bits = exohal_hal::run::devices::device_error_bit::MOTOR[leg.index()];
                    if tick.events.device_errors & bits != 0 {
                        controller.report_device_error(leg, false);
                    }
                }
                let out = controller.tick(&TickInput {
                    t_ns: tick.t_ns,
                    imu,
                    motor,
                    classifications: &classifications,
                });
                if tick.events.arm {
                    let _ = controller.arm();
                }
                imu = [None; 2];
                motor = [None; 2];
                classifications.clear();
                report.ticks += 1;
                output = Some(out);
                Some(to_value(&TickMessage {
                    t_ns: out.t_ns,
                    events: tick.events,
                    truth: tick.truth,
                    distance_m: tick.distance_m,
                    safety: out.safety,
                    rejected_classifications: out.rejected_classifications,
                }))
            }
            Recorded::Leg(leg, _) => output.map(|out| {
                to_value(&LegMessage {
                    t_ns: out.t_ns,
                    telemetry: out.legs[*leg],
                })
            }),
            // What went on the wire is the driver's, which an open-loop
            // re-run does not have: the controller's command is compared.
            Recorded::Command(leg, recorded) => output.map(|out| {
                to_value(&CommandMessage {
                    t_ns: out.t_ns,
                    command: out.commands[*leg],
                    sent: recorded.sent,
                })
            }),
            _ => None,
        };
        let Some(rerun) = rerun else { continue };
        let mut recorded: Value = serde_json::from_slice(&message.json)
            .map_err(|e| problem(format!("{} at {} ns: {e}", message.topic, message.log_ns)))?;
        // What went on the wire is the recording's on both sides, its mode
        // as read: a recording older than the device-neutral mode names
        // says `servo-current` where the re-run says `current`.
        if let (Recorded::Command(..), Some(mode)) = (&message.recorded, rerun.get("mode"))
            && let Some(slot) = recorded.get_mut("mode")
        {
            *slot = mode.clone();
        }
        report.compared += 1;
        if let Some((field, a, b)) = first_difference(&recorded, &rerun, String::new()) {
            report.divergence = Some(Divergence {
                t_ns: message.log_ns,
                topic: message.topic.clone(),
                field,
                recorded: a,
                rerun: b,
            });
            break;
        }
    }
    report.truncated = source.truncated().map(str::to_string);
    if report.ticks == 0 && report.divergence.is_none() {
        return Err(problem("no /tick messages: nothing to re-run".into()));
    }
    Ok(report)
}

fn to_value<T: Serialize>(value: &T) -> Value {
    serde_json::to_value(value).unwrap_or(Value::Null)
}

/// The first field where `a` and `b` differ, floats compared bit for bit:
/// (dotted path, a, b).
fn first_difference(a: &Value, b: &Value, path: String) -> Option<(String, String, String)> {
    let here = |p: &str| {
        if p.is_empty() {
            "(whole message)".to_string()
        } else {
            p.to_string()
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (key, va) in x {
                let sub = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
                match y.get(key) {
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, sub) {
                            return Some(d);
                        }
                    }
                    None => return Some((sub, va.to_string(), "(absent)".into())),
                }
            }
            y.keys().find(|k| !x.contains_key(*k)).map(|k| {
                let sub = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                (sub, "(absent)".into(), y[k].to_string())
            })
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Some((here(&path), a.to_string(), b.to_string()));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (va, vb))| first_difference(va, vb, format!("{path}[{i}]")))
        }
        (Value::Number(x), Value::Number(y)) => {
            let same = match (x.as_u64(), y.as_u64(), x.as_i64(), y.as_i64()) {
                (Some(p), Some(q), _, _) => p == q,
                (_, _, Some(p), Some(q)) => p == q,
                _ => match (x.as_f64(), y.as_f64()) {
                    (Some(p), Some(q)) => p.to_bits() == q.to_bits(),
                    _ => false,
                },
            };
            (!same).then(|| (here(&path), a.to_string(), b.to_string()))
        }
        _ => (a != b).then(|| (here(&path), a.to_string(), b.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn differences_are_found_to_the_field_and_bit() {
        let a = json!({"t_ns": 1, "telemetry": {"gain": 0.1, "v": [1.0, 2.0]}});
        assert_eq!(first_difference(&a, &a.clone(), String::new()), None);
        let b = json!({"t_ns": 1, "telemetry": {"gain": 0.1, "v": [1.0, 2.000000000000001]}});
        let (field, x, y) = first_difference(&a, &b, String::new()).unwrap();
        assert_eq!(field, "telemetry.v[1]");
        assert_eq!((x.as_str(), y.as_str()), ("2.0", "2.000000000000001"));
        let c = json!({"t_ns": 1, "telemetry": {"gain": -0.0, "v": [1.0, 2.0]}});
        let d = json!({"t_ns": 1, "telemetry": {"gain": 0.0, "v": [1.0, 2.0]}});
        assert_eq!(
            first_difference(&c, &d, String::new()).map(|d| d.0),
            Some("telemetry.gain".into()),
            "-0.0 and 0.0 differ in their bits"
        );
    }
}

/// One step whose gain a counterfactual replay changed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChangedStep {
    /// `left` or `right`.
    pub leg: &'static str,
    /// Step start, s.
    pub t_s: f64,
    /// The class whose gain the recorded run applied.
    pub recorded: Terrain,
    /// The class whose gain the re-run applied.
    pub rerun: Terrain,
}

/// What a counterfactual replay found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Counterfactual {
    /// Step starts compared (both legs).
    pub steps: u64,
    /// The steps whose gain changed, in time order.
    pub changed: Vec<ChangedStep>,
    /// Per-class step precision of the recorded run against the truth.
    pub recorded_precision: [Option<f64>; 3],
    /// The same for the re-run.
    pub rerun_precision: [Option<f64>; 3],
    /// The re-run's summary.
    #[serde(skip)]
    pub summary: Option<exohal_hal::RunReport>,
}

/// Step starts of the recording at `path`: (leg, time, class of the gain
/// applied), read forward once.
fn step_gains(path: &Path) -> Result<Vec<(usize, u64, Terrain)>, AnalysisError> {
    let mut reader = RecordingReader::open(path, Pixels::Skip)?;
    let mut steps = Vec::new();
    while let Some(m) = reader.next_message()? {
        if let Recorded::Leg(leg, l) = &m.recorded
            && l.telemetry.step_start
        {
            steps.push((*leg, l.t_ns, l.telemetry.gain_class));
        }
    }
    Ok(steps)
}

/// The profile of a counterfactual replay of `file`: the recorded profile
/// with every device but the classifier replaced by the recording, the
/// classifier by `classifier`, recording to `out`, then `overrides`.
pub fn counterfactual_profile(
    profile_toml: Option<&str>,
    file: &Path,
    classifier: &str,
    overrides: &[String],
    out: &Path,
    registry: &Registry,
) -> Result<Profile, AnalysisError> {
    let origin = file.display().to_string();
    let toml_text = profile_toml.ok_or_else(|| AnalysisError::NoProfile.in_file(file))?;
    let mut table: toml::Table = toml_text.parse().map_err(|e: toml::de::Error| {
        AnalysisError::RecordedProfile(e.to_string()).in_file(file)
    })?;
    let device = |plugin: &str| {
        let mut t = toml::Table::new();
        t.insert("plugin".into(), toml::Value::String(plugin.into()));
        toml::Value::Table(t)
    };
    table.remove("world");
    // The faults injected into the recorded run are in its inputs already;
    // the re-run injects none of its own.
    table.remove("faults");
    let mut replay = toml::Table::new();
    replay.insert(
        "file".into(),
        toml::Value::String(
            file.to_str()
                .ok_or_else(|| AnalysisError::Path(file.to_path_buf()))?
                .into(),
        ),
    );
    table.insert("replay".into(), toml::Value::Table(replay));
    table.insert("camera".into(), device("replay"));
    table.insert("classifier".into(), device(classifier));
    for kind in ["imu", "motor"] {
        let mut legs = toml::Table::new();
        legs.insert("left".into(), device("replay"));
        legs.insert("right".into(), device("replay"));
        table.insert(kind.into(), toml::Value::Table(legs));
    }
    if let Some(toml::Value::Table(run)) = table.get_mut("run") {
        run.insert(
            "record".into(),
            toml::Value::String(
                out.to_str()
                    .ok_or_else(|| AnalysisError::Path(out.to_path_buf()))?
                    .into(),
            ),
        );
    }
    // A table parsed from TOML, with strings and tables added: it writes.
    let text = toml::to_string(&table)
        .map_err(|e| AnalysisError::RecordedProfile(e.to_string()).in_file(file))?;
    Ok(registry.parse_profile(
        &format!("{origin} (recorded profile, classifier {classifier})"),
        &text,
        overrides,
    )?)
}

/// Re-classifies the recorded frames of `file` with `classifier`, re-runs
/// the controller on the recorded IMU samples and motor feedback, records
/// the re-run to `out`, and compares the gain of every step.
pub fn counterfactual(
    file: &Path,
    classifier: &str,
    overrides: &[String],
    out: &Path,
    registry: &Registry,
    operator: &exohal_hal::Operator,
    progress: &mut dyn FnMut(f64),
) -> Result<Counterfactual, AnalysisError> {
    let mut original = RecordingReader::open(file, Pixels::Skip)?;
    let profile = counterfactual_profile(
        original.profile_toml(),
        file,
        classifier,
        overrides,
        out,
        registry,
    )?;
    let summary = exohal_hal::run_session(
        &profile,
        registry,
        exohal_hal::Pacing::Virtual,
        operator,
        progress,
    )?;
    let before = step_gains(file)?;
    let after: std::collections::BTreeMap<(usize, u64), Terrain> = step_gains(out)?
        .into_iter()
        .map(|(leg, t, c)| ((leg, t), c))
        .collect();
    let mut changed = Vec::new();
    let mut steps = 0;
    for (leg, t, recorded) in before {
        let Some(&rerun) = after.get(&(leg, t)) else {
            continue;
        };
        steps += 1;
        if rerun != recorded {
            changed.push(ChangedStep {
                leg: ["left", "right"][leg],
                t_s: t as f64 * 1e-9,
                recorded,
                rerun,
            });
        }
    }
    let (recorded_eval, _, _) = crate::eval::evaluate(&mut original, None, &mut |_| {})?;
    Ok(Counterfactual {
        steps,
        changed,
        recorded_precision: recorded_eval.decisions.precision(),
        rerun_precision: summary.decisions.precision(),
        summary: Some(summary),
    })
}

impl Counterfactual {
    /// The human-readable report.
    pub fn render(&self) -> String {
        use std::fmt::Write;
        let pct = exohal_hal::run::report::percent;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} of {} steps changed gain",
            self.changed.len(),
            self.steps
        );
        for c in &self.changed {
            let _ = writeln!(
                s,
                "  {:>8.2} s  {:<5}  {} -> {}",
                c.t_s,
                c.leg,
                c.recorded.abbreviation(),
                c.rerun.abbreviation()
            );
        }
        for (name, p) in [
            ("recorded", &self.recorded_precision),
            ("re-run", &self.rerun_precision),
        ] {
            let _ = writeln!(
                s,
                "per-step precision, {name}: IS {}, LG {}, DS {}",
                pct(p[0]),
                pct(p[1]),
                pct(p[2])
            );
        }
        s
    }
}
