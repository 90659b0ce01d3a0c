//! `exohal eval FILE.mcap`: the paper's analysis, from a recording.
//!
//! * Per-step decisions: per-class precision TP / (TP + FP) over the gait
//!   cycles decided as that class, with the confusion matrix, and the
//!   accuracy on the step before and after each terrain change, scored
//!   exactly as `exohal run` scores them (the recorded ticks go through the
//!   same [`StepScorer`]).
//! * Per frame: the classifier's precision against the terrain each frame
//!   was tagged with (`/camera/truth`).
//! * Per segment (IS, LG, DS: the steps whose truth is that class): steps,
//!   cadence (steps per minute, both legs: 120 / mean stride time), the peak
//!   hip flexion velocity in swing (the largest hip angular velocity between
//!   one step start, at maximum extension, and the next, averaged over the
//!   strides), and SPARC ([`crate::sparc`]) of the norm of the hip angular
//!   velocity, as the paper computes it. The window is one stride (step
//!   start to step start of the same leg, both legs), averaged over the
//!   strides of the segment: SPARC depends on the window's length, and a
//!   stride is the unit the paper reports its kinematics in.
//! * With gas-analyser data (`--metabolic`), net metabolic power per segment
//!   by Péronnet and Massicotte (1991), `P = 16.89 VO2 + 4.84 VCO2` (W, with
//!   VO2 and VCO2 in mL/s) minus the mean over a standing-rest window, and
//!   the cost of transport `CoT = P_net / (m g v)` with `v` the segment's
//!   distance over its time. The distance is the recorded walk along the
//!   simulated path; a run that recorded none (real hardware) takes it from
//!   its profile's `[course]` (`path` or `segments`, as in `[world]`),
//!   assumed walked whole.

use crate::report::{StepReport, by_class, percent};
use crate::sparc::sparc;
use exohal_core::{LegTelemetry, MotorCommand, Terrain, TickOutput};
use exohal_hal::StepScorer;
use exohal_hal::record::TickMessage;
use exohal_hal::recording::{Recorded, Recording};
use serde::Serialize;
use std::collections::BTreeMap;

/// Standard gravity, m/s².
const G: f64 = 9.80665;

/// Gas-analyser data and what it needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Metabolic {
    /// Breath-by-breath samples: time (s, run time), VO2 and VCO2 (mL/min).
    pub samples: Vec<(f64, f64, f64)>,
    /// The wearer's mass, kg.
    pub mass_kg: f64,
    /// The standing-rest window, s (run time), whose mean is subtracted.
    pub rest_s: (f64, f64),
}

/// Parses a breath-by-breath CSV: a header with columns `t_s`, `VO2` and
/// `VCO2` (any order, case-insensitive, other columns ignored; VO2 and VCO2
/// in mL/min). Errors name the line and the column.
pub fn parse_metabolic_csv(text: &str, origin: &str) -> Result<Vec<(f64, f64, f64)>, String> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = reader
        .headers()
        .map_err(|e| format!("{origin}: header: {e}"))?
        .clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h.eq_ignore_ascii_case(name))
            .ok_or_else(|| {
                format!(
                    "{origin}: no column {name:?} in the header (need t_s, VO2, VCO2 in mL/min)"
                )
            })
    };
    let (t, vo2, vco2) = (column("t_s")?, column("VO2")?, column("VCO2")?);
    let mut samples = Vec::new();
    for (i, row) in reader.records().enumerate() {
        let line = i + 2;
        let row = row.map_err(|e| format!("{origin}:{line}: {e}"))?;
        let value = |index: usize, name: &str| -> Result<f64, String> {
            let field = row.get(index).unwrap_or("");
            field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{origin}:{line}: column {name}: {field:?} is not a number"))
        };
        samples.push((value(t, "t_s")?, value(vo2, "VO2")?, value(vco2, "VCO2")?));
    }
    if samples.is_empty() {
        return Err(format!("{origin}: no samples"));
    }
    Ok(samples)
}

/// Kinematics and energetics of one segment class.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Segment {
    /// Scored steps (both legs) whose truth is this class.
    pub steps: u64,
    /// Steps per minute, both legs (120 / mean stride time); None without
    /// a complete stride.
    pub cadence_steps_per_min: Option<f64>,
    /// Mean over strides of the peak hip flexion velocity in swing, rad/s.
    pub peak_swing_velocity_rad_s: Option<f64>,
    /// Mean over strides of SPARC of |hip angular velocity|.
    pub sparc: Option<f64>,
    /// Time walked on this class (truth under the left leg), s.
    pub time_s: f64,
    /// Distance walked on it, m, when the recording knows the distance.
    pub distance_m: Option<f64>,
    /// Net metabolic power, W (with `--metabolic`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub net_metabolic_w: Option<f64>,
    /// Cost of transport, dimensionless (with `--metabolic`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost_of_transport: Option<f64>,
}

/// The analysis of one recording; `--json` writes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Evaluation {
    /// Run time covered, s.
    pub duration_s: f64,
    /// Control ticks.
    pub ticks: u64,
    /// Steps, per-step precision, confusion, transition accuracy, scored
    /// as `exohal run` scores them.
    #[serde(flatten)]
    pub decisions: StepReport,
    /// Per-class precision of the classifier's per-frame answers.
    pub frame_precision: BTreeMap<&'static str, Option<f64>>,
    /// `[truth][predicted]` frame counts.
    pub frame_confusion: [[u64; 3]; 3],
    /// Per segment class.
    pub segments: BTreeMap<&'static str, Segment>,
    /// Standing-rest metabolic power subtracted, W (with `--metabolic`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rest_metabolic_w: Option<f64>,
    /// Why the file ended early, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truncated: Option<String>,
}

/// Time series the plots draw.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Tick times, s.
    pub t_s: Vec<f64>,
    /// Class of the gain in force, per leg.
    pub gain_class: [Vec<Terrain>; 2],
    /// Truth under each leg.
    pub truth: [Vec<Option<Terrain>>; 2],
    /// φ per leg, rad.
    pub phase: [Vec<f64>; 2],
    /// θref per leg, rad.
    pub theta_ref: [Vec<f64>; 2],
    /// SPARC of each stride, by class.
    pub stride_sparc: [Vec<f64>; 3],
}

fn precision(confusion: &[[u64; 3]; 3]) -> [Option<f64>; 3] {
    std::array::from_fn(|k| {
        let decided: u64 = (0..3).map(|t| confusion[t][k]).sum();
        (decided > 0).then(|| confusion[k][k] as f64 / decided as f64)
    })
}

fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// Analyses `recording`; `progress` is told the share done now and then.
pub fn evaluate(
    recording: &Recording,
    metabolic: Option<&Metabolic>,
    progress: &mut dyn FnMut(f64),
) -> Result<(Evaluation, Series), String> {
    let mut scorer = StepScorer::new();
    let mut series = Series::default();
    let mut frame_truth: BTreeMap<u64, Terrain> = BTreeMap::new();
    let mut classifications = Vec::new();
    let mut velocity: [Vec<(u64, f64)>; 2] = [Vec::new(), Vec::new()];
    let mut tick: Option<TickMessage> = None;
    let mut legs = [LegTelemetry::default(); 2];
    let mut commands = [MotorCommand::Release; 2];
    let mut ticks = 0u64;
    let mut last_ns = 0u64;
    // Per class: time and distance walked (truth under the left leg).
    let mut class_time_ns = [0u64; 3];
    let mut class_distance = [0.0f64; 3];
    let mut distance_known = false;
    let mut previous: Option<(u64, Option<f64>)> = None;
    let mut class_intervals: Vec<(f64, f64, usize)> = Vec::new();

    let total = recording.messages.len().max(1);
    for (i, message) in recording.messages.iter().enumerate() {
        if i % 100_000 == 0 {
            progress(i as f64 / total as f64);
        }
        match &message.recorded {
            Recorded::Tick(t) => {
                if let Some(done) = &tick {
                    close_tick(done, &legs, &commands, &mut scorer, &mut series);
                }
                if let (Some((t_prev, d_prev)), Some(class)) = (previous, t.truth[0]) {
                    let k = class.index();
                    class_time_ns[k] += t.t_ns.saturating_sub(t_prev);
                    class_intervals.push((t_prev as f64 * 1e-9, t.t_ns as f64 * 1e-9, k));
                    if let (Some(a), Some(b)) = (d_prev, t.distance_m) {
                        class_distance[k] += (b - a).max(0.0);
                        distance_known = true;
                    }
                }
                previous = Some((t.t_ns, t.distance_m));
                tick = Some(*t);
                ticks += 1;
                last_ns = t.t_ns;
            }
            Recorded::Leg(leg, l) => legs[*leg] = l.telemetry,
            Recorded::Command(leg, c) => commands[*leg] = c.command,
            Recorded::Imu(leg, sample) => {
                velocity[*leg].push((sample.t_ns, sample.hip_velocity_rad_s));
            }
            Recorded::FrameTruth(f) => {
                frame_truth.insert(f.t_ns, f.terrain);
            }
            Recorded::Classification(c) => classifications.push(*c),
            _ => {}
        }
    }
    if let Some(done) = &tick {
        close_tick(done, &legs, &commands, &mut scorer, &mut series);
    }
    if ticks == 0 {
        return Err("no /tick messages: not a recording of exohal run".into());
    }
    let score = scorer.score();

    let mut frame_confusion = [[0u64; 3]; 3];
    for c in &classifications {
        if let Some(truth) = frame_truth.get(&c.t_ns) {
            frame_confusion[truth.index()][c.terrain.index()] += 1;
        }
    }

    // Strides per leg: consecutive scored step starts.
    let mut stride_time = [Vec::new(), Vec::new(), Vec::new()];
    let mut peak = [Vec::new(), Vec::new(), Vec::new()];
    let mut steps_per_class = [0u64; 3];
    for step in &score.scored_steps {
        steps_per_class[step.truth.index()] += 1;
    }
    for leg in 0..2 {
        let starts: Vec<_> = score
            .scored_steps
            .iter()
            .filter(|s| s.leg.index() == leg)
            .collect();
        let samples = &velocity[leg];
        for pair in starts.windows(2) {
            let (a, b) = (pair[0].start_ns, pair[1].start_ns);
            let k = pair[0].truth.index();
            let from = samples.partition_point(|s| s.0 < a);
            let to = samples.partition_point(|s| s.0 < b);
            let window = &samples[from..to];
            if window.len() < 4 {
                continue;
            }
            stride_time[k].push((b - a) as f64 * 1e-9);
            peak[k].push(window.iter().map(|s| s.1).fold(f64::NEG_INFINITY, f64::max));
            let span_s = (window[window.len() - 1].0 - window[0].0) as f64 * 1e-9;
            let rate = (window.len() - 1) as f64 / span_s.max(1e-9);
            let norm: Vec<f64> = window.iter().map(|s| s.1.abs()).collect();
            if let Some(v) = sparc(&norm, rate) {
                series.stride_sparc[k].push(v);
            }
        }
    }

    // Energetics.
    let mut rest_w = None;
    let mut net_w = [None; 3];
    if let Some(m) = metabolic {
        let power = |vo2: f64, vco2: f64| 16.89 * vo2 / 60.0 + 4.84 * vco2 / 60.0;
        let rest: Vec<f64> = m
            .samples
            .iter()
            .filter(|s| s.0 >= m.rest_s.0 && s.0 <= m.rest_s.1)
            .map(|s| power(s.1, s.2))
            .collect();
        let rest = mean(&rest).ok_or_else(|| {
            format!(
                "--rest {}:{}: no gas-analyser sample in the standing-rest window",
                m.rest_s.0, m.rest_s.1
            )
        })?;
        rest_w = Some(rest);
        let mut per_class: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for s in &m.samples {
            let i = class_intervals.partition_point(|iv| iv.1 <= s.0);
            if let Some(&(a, b, k)) = class_intervals.get(i) {
                if s.0 >= a && s.0 < b {
                    per_class[k].push(power(s.1, s.2) - rest);
                }
            }
        }
        for k in 0..3 {
            net_w[k] = mean(&per_class[k]);
        }
    }

    // Without a recorded distance (real runs), the course the profile
    // describes, walked whole.
    let course = if distance_known {
        None
    } else {
        course_distances(recording)?
    };
    let segments = std::array::from_fn(|k| {
        let time_s = class_time_ns[k] as f64 * 1e-9;
        let distance_m = match course {
            Some(lengths) => Some(lengths[k]),
            None => distance_known.then_some(class_distance[k]),
        };
        let cost_of_transport = match (net_w[k], distance_m, metabolic) {
            (Some(p), Some(d), Some(m)) if d > 0.0 && time_s > 0.0 => {
                Some(p / (m.mass_kg * G * (d / time_s)))
            }
            _ => None,
        };
        Segment {
            steps: steps_per_class[k],
            cadence_steps_per_min: mean(&stride_time[k]).map(|t| 120.0 / t),
            peak_swing_velocity_rad_s: mean(&peak[k]),
            sparc: mean(&series.stride_sparc[k]),
            time_s,
            distance_m,
            net_metabolic_w: net_w[k],
            cost_of_transport,
        }
    });
    progress(1.0);
    let evaluation = Evaluation {
        duration_s: last_ns as f64 * 1e-9,
        ticks,
        decisions: StepReport::from_score(&score),
        frame_precision: by_class(precision(&frame_confusion)),
        frame_confusion,
        segments: by_class(segments),
        rest_metabolic_w: rest_w,
        truncated: recording.truncated.clone(),
    };
    Ok((evaluation, series))
}

/// Per class, the length of the recorded profile's `[course]` (or, failing
/// that, `[world]` path), m; None when the profile describes neither.
fn course_distances(recording: &Recording) -> Result<Option<[f64; 3]>, String> {
    let Some(text) = recording.profile_toml() else {
        return Ok(None);
    };
    let table: toml::Table = text
        .parse()
        .map_err(|e| format!("the recorded profile: {e}"))?;
    let Some(course) = ["course", "world"]
        .iter()
        .find_map(|key| table.get(*key).and_then(toml::Value::as_table))
    else {
        return Ok(None);
    };
    let (_, path) = exohal_sim::WorldConfig::parse(course)
        .map_err(|e| format!("the recorded profile's course: {e}"))?;
    let mut lengths = [0.0; 3];
    for segment in path.segments() {
        lengths[segment.terrain().index()] += segment.length_m();
    }
    Ok(Some(lengths))
}

/// Scores one recorded tick and adds it to the series.
fn close_tick(
    tick: &TickMessage,
    legs: &[LegTelemetry; 2],
    commands: &[MotorCommand; 2],
    scorer: &mut StepScorer,
    series: &mut Series,
) {
    let out = TickOutput {
        t_ns: tick.t_ns,
        commands: *commands,
        legs: *legs,
        safety: tick.safety,
        rejected_classifications: tick.rejected_classifications,
    };
    scorer.observe(&out, tick.truth);
    series.t_s.push(tick.t_ns as f64 * 1e-9);
    for leg in 0..2 {
        series.gain_class[leg].push(legs[leg].gain_class);
        series.truth[leg].push(tick.truth[leg]);
        series.phase[leg].push(legs[leg].phase_rad);
        series.theta_ref[leg].push(legs[leg].theta_ref_rad);
    }
}

impl Evaluation {
    /// The human-readable report.
    pub fn render(&self) -> String {
        use std::fmt::Write;
        let pct = percent;
        let opt =
            |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:.1} s, {} ticks; steps: left {}, right {}",
            self.duration_s,
            self.ticks,
            self.decisions.steps["left"],
            self.decisions.steps["right"]
        );
        self.decisions.render_into(&mut s);
        let _ = writeln!(
            s,
            "per-frame precision: IS {}, LG {}, DS {}",
            pct(self.frame_precision["IS"]),
            pct(self.frame_precision["LG"]),
            pct(self.frame_precision["DS"])
        );
        let _ = writeln!(
            s,
            "segment  steps  cadence/min  peak swing rad/s   SPARC   time s  distance m  net W    CoT"
        );
        for t in Terrain::ALL {
            let g = &self.segments[t.abbreviation()];
            let _ = writeln!(
                s,
                "  {}   {:>6}  {:>11}  {:>16}  {:>6}  {:>7.1}  {:>10}  {:>5}  {:>5}",
                t.abbreviation(),
                g.steps,
                opt(g.cadence_steps_per_min, 1),
                opt(g.peak_swing_velocity_rad_s, 2),
                opt(g.sparc, 2),
                g.time_s,
                opt(g.distance_m, 1),
                opt(g.net_metabolic_w, 0),
                opt(g.cost_of_transport, 2)
            );
        }
        if let Some(r) = self.rest_metabolic_w {
            let _ = writeln!(s, "standing rest subtracted: {r:.1} W");
        }
        if let Some(why) = &self.truncated {
            let _ = writeln!(s, "note: the file ends early ({why})");
        }
        s
    }
}
