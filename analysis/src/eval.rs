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

use crate::error::AnalysisError;
use crate::sparc::sparc;
use exohal_core::confusion::precision;
use exohal_core::{LegTelemetry, MotorCommand, Terrain, TickOutput};
use exohal_hal::StepScorer;
use exohal_hal::record::TickMessage;
use exohal_hal::record::reader::{MessageSource, Recorded};
use exohal_hal::run::report::{StepReport, by_class, percent};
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
pub fn parse_metabolic_csv(
    text: &str,
    origin: &str,
) -> Result<Vec<(f64, f64, f64)>, AnalysisError> {
    let bad = |line: Option<usize>, why: String| AnalysisError::Metabolic {
        origin: origin.to_string(),
        line,
        why,
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = reader
        .headers()
        .map_err(|e| bad(Some(1), format!("header: {e}")))?
        .clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h.eq_ignore_ascii_case(name))
            .ok_or_else(|| {
                bad(
                    None,
                    format!("no column {name:?} in the header (need t_s, VO2, VCO2 in mL/min)"),
                )
            })
    };
    let (t, vo2, vco2) = (column("t_s")?, column("VO2")?, column("VCO2")?);
    let mut samples = Vec::new();
    for (i, row) in reader.records().enumerate() {
        let line = i + 2;
        let row = row.map_err(|e| bad(Some(line), e.to_string()))?;
        let value = |index: usize, name: &str| -> Result<f64, AnalysisError> {
            let field = row.get(index).unwrap_or("");
            field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    bad(
                        Some(line),
                        format!("column {name}: {field:?} is not a number"),
                    )
                })
        };
        samples.push((value(t, "t_s")?, value(vo2, "VO2")?, value(vco2, "VCO2")?));
    }
    if samples.is_empty() {
        return Err(bad(None, "no samples".into()));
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
    /// The rule the recording's steps were decided by, where it was not the
    /// paper's vote (`assist.decision`; absent: `paper`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decision: Option<String>,
    /// The same figures for the paper's vote on the same frames and step
    /// starts, where another rule was in force (recorded in each step's
    /// telemetry).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper_vote: Option<StepReport>,
    /// Per-class precision of the classifier's per-frame answers.
    pub frame_precision: BTreeMap<&'static str, Option<f64>>,
    /// `[truth][predicted]` frame counts.
    pub frame_confusion: [[u64; 3]; 3],
    /// Per segment class.
    pub segments: BTreeMap<&'static str, Segment>,
    /// Standing-rest metabolic power subtracted, W (with `--metabolic`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rest_metabolic_w: Option<f64>,
    /// The operator's marks (`/mark` from a live client), in time order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub marks: Vec<Mark>,
    /// Why the file ended early, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truncated: Option<String>,
}

/// A moment an operator marked during the run (a trial's start, an event).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mark {
    /// Run time, s.
    pub t_s: f64,
    /// The label.
    pub label: String,
    /// Who marked it (`client 3 from 127.0.0.1:51234`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client: Option<String>,
}

/// What the plots draw, bounded whatever the recording's length.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Time of the last tick, s.
    pub end_s: f64,
    /// The left leg's truth and gain class at the first tick and at every
    /// tick where either changed.
    pub timeline: Vec<Change>,
    /// Every tick of the 20 s around the first change of the true terrain
    /// under the left leg (the first 20 s when there is none).
    pub window: Vec<WindowTick>,
    /// SPARC of each stride, by class.
    pub stride_sparc: [Vec<f64>; 3],
}

/// One entry of [`Series::timeline`]: from `t_s` on, until the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Change {
    /// Tick time, s.
    pub t_s: f64,
    /// The truth under the left leg.
    pub truth: Option<Terrain>,
    /// The class whose gain is in force on the left leg.
    pub gain_class: Terrain,
}

/// One tick of [`Series::window`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WindowTick {
    /// Tick time, s.
    pub t_s: f64,
    /// φ per leg, rad.
    pub phase: [f64; 2],
    /// θref per leg, rad.
    pub theta_ref: [f64; 2],
}

/// One scored step, with what eval computes for it: a row of
/// `steps.parquet`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepRow {
    /// `left` or `right`.
    pub leg: &'static str,
    /// Its index among the leg's scored steps, from 0.
    pub step: u64,
    /// Step start (maximum hip extension), s of run time.
    pub t_start_s: f64,
    /// The next step start of the leg, where this step ended, s.
    pub t_end_s: f64,
    /// The terrain its swing landed on.
    pub truth: Terrain,
    /// The class the vote decided for it.
    pub decided: Terrain,
    /// The gain applied during it, rad.
    pub gain_rad: f64,
    /// The vote's sums that decided it (the previous step's
    /// classifications), in IS, LG, DS order.
    pub vote_sums: [f64; 3],
    /// Whether its start came from the maximum-extension fallback.
    pub fallback_start: bool,
    /// The stride from this step's start to the leg's next scored step
    /// start, s; None for the leg's last scored step.
    pub stride_s: Option<f64>,
    /// 120 / stride time: steps per minute, both legs, as the segments'
    /// cadence.
    pub cadence_steps_per_min: Option<f64>,
    /// The largest hip angular velocity of the stride, rad/s.
    pub peak_swing_velocity_rad_s: Option<f64>,
    /// SPARC of |hip angular velocity| over the stride.
    pub sparc: Option<f64>,
}

fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// One leg's strides, by class of the step they start with.
#[derive(Debug, Default)]
struct Strides {
    time: [Vec<f64>; 3],
    peak: [Vec<f64>; 3],
    sparc: [Vec<f64>; 3],
}

/// A step start of one leg, remembered until the scorer scores its step.
#[derive(Clone, Copy, Debug)]
struct StepStart {
    t_ns: u64,
    gain_rad: f64,
    vote_sums: [f64; 3],
    fallback: bool,
}

/// Per leg: what the strides need, held from the leg's latest scored step
/// start (at most a stride or two of samples).
#[derive(Debug, Default)]
struct LegStrides {
    /// Hip angular velocity samples (t_ns, rad/s), oldest first.
    velocity: std::collections::VecDeque<(u64, f64)>,
    /// Step starts not scored yet, oldest first.
    starts: std::collections::VecDeque<StepStart>,
    /// The latest scored step: its row's index in `rows`, start and truth.
    previous: Option<(usize, u64, Terrain)>,
    /// Scored steps so far.
    scored: u64,
    /// The vote sums at the leg's previous tick.
    sums: [f64; 3],
}

/// The 20 s window of the phase plot, gathered as the ticks go by.
#[derive(Debug, Default)]
struct WindowBuilder {
    /// The last 10 s of ticks, until the first change is found; then the
    /// window itself.
    recent: std::collections::VecDeque<WindowTick>,
    /// The first 20 s, for a run without a change.
    first: Vec<WindowTick>,
    /// Where the window starts, s, once the first change is found.
    start_s: Option<f64>,
    previous_truth: Option<Option<Terrain>>,
}

impl WindowBuilder {
    fn push(&mut self, tick: WindowTick, truth: Option<Terrain>) {
        if tick.t_s < 20.0 {
            self.first.push(tick);
        }
        match self.start_s {
            None => {
                // The change between this tick and the one before is at the
                // one before (as the window is centred on it).
                if let (Some(Some(before)), Some(now)) = (self.previous_truth, truth)
                    && before != now
                {
                    let centre = self.recent.back().map_or(tick.t_s, |t| t.t_s);
                    let start = (centre - 10.0).max(0.0);
                    self.start_s = Some(start);
                    self.recent.retain(|t| t.t_s >= start);
                }
                if self.start_s.is_none() {
                    while self.recent.front().is_some_and(|t| t.t_s < tick.t_s - 10.5) {
                        self.recent.pop_front();
                    }
                }
                if self.start_s.is_none_or(|start| tick.t_s < start + 20.0) {
                    self.recent.push_back(tick);
                }
            }
            Some(start) => {
                if tick.t_s >= start && tick.t_s < start + 20.0 {
                    self.recent.push_back(tick);
                }
            }
        }
        self.previous_truth = Some(truth);
    }

    fn finish(self) -> Vec<WindowTick> {
        match self.start_s {
            Some(_) => self.recent.into(),
            None => self.first,
        }
    }
}

/// Analyses the recording `source` reads, in one forward pass holding a
/// bounded window (per leg a stride or two of IMU samples, the frames not
/// yet classified, the plots' 20 s window): memory does not grow with the
/// recording's length, but for one row per scored step. `progress` is told
/// the share done now and then.
pub fn evaluate(
    source: &mut dyn MessageSource,
    metabolic: Option<&Metabolic>,
    progress: &mut dyn FnMut(f64),
) -> Result<(Evaluation, Series, Vec<StepRow>), AnalysisError> {
    let mut scorer = StepScorer::new();
    let mut series = Series::default();
    let mut window = WindowBuilder::default();
    let mut rows: Vec<StepRow> = Vec::new();
    let mut strides: [LegStrides; 2] = Default::default();
    // Frames not yet classified: their truth by acquisition time.
    let mut frame_truth: BTreeMap<u64, Terrain> = BTreeMap::new();
    let mut frame_confusion = [[0u64; 3]; 3];
    let mut tick: Option<TickMessage> = None;
    let mut legs = [LegTelemetry::default(); 2];
    let mut commands = [MotorCommand::Release; 2];
    let mut ticks = 0u64;
    let mut last_ns = 0u64;
    // Per class: time and distance walked (truth under the left leg), and
    // the run cut into spans of one class.
    let mut class_time_ns = [0u64; 3];
    let mut class_distance = [0.0f64; 3];
    let mut distance_known = false;
    let mut previous: Option<(u64, Option<f64>)> = None;
    let mut class_intervals: Vec<(f64, f64, usize)> = Vec::new();
    // Per leg, per class: each stride's time, peak velocity and SPARC
    // (pooled left leg first, as the means have always summed them).
    let mut per_leg: [Strides; 2] = Default::default();
    let mut marks: Vec<Mark> = Vec::new();

    let mut read_count = 0u64;
    while let Some(message) = source.next_message()? {
        read_count += 1;
        if read_count.is_multiple_of(100_000) {
            progress(source.progress());
        }
        match &message.recorded {
            Recorded::Tick(t) => {
                if let Some(done) = &tick {
                    let closed = close_tick(
                        done,
                        &legs,
                        &commands,
                        &mut scorer,
                        &mut series,
                        &mut window,
                        &mut strides,
                    );
                    score_new_steps(
                        &scorer,
                        closed,
                        done.t_ns,
                        &mut strides,
                        &mut rows,
                        &mut per_leg,
                    );
                    settle(&mut strides, &legs, done.t_ns);
                }
                if let (Some((t_prev, d_prev)), Some(class)) = (previous, t.truth[0]) {
                    let k = class.index();
                    class_time_ns[k] += t.t_ns.saturating_sub(t_prev);
                    let (a, b) = (t_prev as f64 * 1e-9, t.t_ns as f64 * 1e-9);
                    match class_intervals.last_mut() {
                        Some(last) if last.2 == k && last.1 == a => last.1 = b,
                        _ => class_intervals.push((a, b, k)),
                    }
                    if let (Some(a), Some(b)) = (d_prev, t.distance_m) {
                        class_distance[k] += (b - a).max(0.0);
                        distance_known = true;
                    }
                }
                previous = Some((t.t_ns, t.distance_m));
                tick = Some(*t);
                ticks += 1;
                last_ns = t.t_ns;
                // Frames older than this that were never classified (the
                // newest frame won) will not be.
                let stale = t.t_ns.saturating_sub(10_000_000_000);
                while frame_truth
                    .first_key_value()
                    .is_some_and(|(&frame, _)| frame < stale)
                {
                    frame_truth.pop_first();
                }
            }
            Recorded::Leg(leg, l) => legs[*leg] = l.telemetry,
            Recorded::Command(leg, c) => commands[*leg] = c.command,
            Recorded::Imu(leg, sample) => {
                strides[*leg]
                    .velocity
                    .push_back((sample.t_ns, sample.hip_velocity_rad_s));
            }
            Recorded::FrameTruth(f) => {
                frame_truth.insert(f.t_ns, f.terrain);
            }
            Recorded::Classification(c) => {
                if let Some(truth) = frame_truth.get(&c.t_ns) {
                    frame_confusion[truth.index()][c.terrain.index()] += 1;
                }
                // Frames are classified in order: older ones are done with.
                while frame_truth
                    .first_key_value()
                    .is_some_and(|(&frame, _)| frame < c.t_ns)
                {
                    frame_truth.pop_first();
                }
            }
            Recorded::Safety(e) if e.device == "operator" && e.kind == "mark" => marks.push(Mark {
                t_s: e.t_ns as f64 * 1e-9,
                label: e.action.clone(),
                client: e.client.clone(),
            }),
            _ => {}
        }
    }
    if let Some(done) = &tick {
        let closed = close_tick(
            done,
            &legs,
            &commands,
            &mut scorer,
            &mut series,
            &mut window,
            &mut strides,
        );
        score_new_steps(
            &scorer,
            closed,
            done.t_ns,
            &mut strides,
            &mut rows,
            &mut per_leg,
        );
    }
    if ticks == 0 {
        return Err(AnalysisError::NoTicks);
    }
    let score = scorer.score();
    let paper_score = scorer.paper_score();
    series.end_s = last_ns as f64 * 1e-9;
    series.window = window.finish();
    let mut stride_time: [Vec<f64>; 3] = Default::default();
    let mut peak: [Vec<f64>; 3] = Default::default();
    for leg in &per_leg {
        for k in 0..3 {
            stride_time[k].extend_from_slice(&leg.time[k]);
            peak[k].extend_from_slice(&leg.peak[k]);
            series.stride_sparc[k].extend_from_slice(&leg.sparc[k]);
        }
    }

    let mut steps_per_class = [0u64; 3];
    for step in &score.scored_steps {
        steps_per_class[step.truth.index()] += 1;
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
        let rest = mean(&rest).ok_or(AnalysisError::NoRest {
            from: m.rest_s.0,
            to: m.rest_s.1,
        })?;
        rest_w = Some(rest);
        let mut per_class: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for s in &m.samples {
            let i = class_intervals.partition_point(|iv| iv.1 <= s.0);
            if let Some(&(a, b, k)) = class_intervals.get(i)
                && s.0 >= a
                && s.0 < b
            {
                per_class[k].push(power(s.1, s.2) - rest);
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
        course_distances(source.profile_toml())?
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
        decision: paper_score
            .as_ref()
            .map(|_| recorded_rule(source.profile_toml())),
        paper_vote: paper_score.as_ref().map(StepReport::from_score),
        frame_precision: by_class(precision(&frame_confusion)),
        frame_confusion,
        segments: by_class(segments),
        rest_metabolic_w: rest_w,
        marks,
        truncated: source.truncated().map(str::to_string),
    };
    Ok((evaluation, series, rows))
}

/// The decision rule the recorded profile names (`assist.decision`).
fn recorded_rule(profile_toml: Option<&str>) -> String {
    profile_toml
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| {
            let rule = t.get("assist")?.get("decision")?.as_str()?.to_string();
            Some(rule)
        })
        .unwrap_or_else(|| "an unnamed rule".into())
}

/// Per class, the length of the recorded profile's `[course]` (or, failing
/// that, `[world]` path), m; None when the profile describes neither.
fn course_distances(profile_toml: Option<&str>) -> Result<Option<[f64; 3]>, AnalysisError> {
    let Some(text) = profile_toml else {
        return Ok(None);
    };
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| AnalysisError::RecordedProfile(e.to_string()))?;
    let Some(course) = ["course", "world"]
        .iter()
        .find_map(|key| table.get(*key).and_then(toml::Value::as_table))
    else {
        return Ok(None);
    };
    let (_, path) = exohal_sim::WorldConfig::parse(course)
        .map_err(|e| AnalysisError::RecordedProfile(e.under("course").to_string()))?;
    let mut lengths = [0.0; 3];
    for segment in path.segments() {
        lengths[segment.terrain().index()] += segment.length_m();
    }
    Ok(Some(lengths))
}

/// Scores one recorded tick and adds it to the series; returns how many
/// steps the scorer had scored before it.
fn close_tick(
    tick: &TickMessage,
    legs: &[LegTelemetry; 2],
    commands: &[MotorCommand; 2],
    scorer: &mut StepScorer,
    series: &mut Series,
    window: &mut WindowBuilder,
    strides: &mut [LegStrides; 2],
) -> usize {
    let out = TickOutput {
        t_ns: tick.t_ns,
        commands: *commands,
        legs: *legs,
        safety: tick.safety,
        rejected_classifications: tick.rejected_classifications,
    };
    let before = scorer.scored_steps().len();
    scorer.observe(&out, tick.truth);
    let t_s = tick.t_ns as f64 * 1e-9;
    let now = Change {
        t_s,
        truth: tick.truth[0],
        gain_class: legs[0].gain_class,
    };
    if series
        .timeline
        .last()
        .is_none_or(|last| (last.truth, last.gain_class) != (now.truth, now.gain_class))
    {
        series.timeline.push(now);
    }
    window.push(
        WindowTick {
            t_s,
            phase: [legs[0].phase_rad, legs[1].phase_rad],
            theta_ref: [legs[0].theta_ref_rad, legs[1].theta_ref_rad],
        },
        tick.truth[0],
    );
    for (leg, s) in strides.iter_mut().enumerate() {
        let telemetry = &legs[leg];
        if telemetry.step_start {
            s.starts.push_back(StepStart {
                t_ns: tick.t_ns,
                gain_rad: telemetry.gain_rad,
                vote_sums: s.sums,
                fallback: telemetry.fallback_step,
            });
        }
        s.sums = telemetry.vote_sums;
    }
    before
}

/// After the tick at `t_ns` was scored: per leg with a step start then, its
/// earlier steps are settled (scored, or left unscored for want of a
/// truth), so their starts go, and without a scored step to measure a
/// stride from, the samples before the oldest step that may still be.
fn settle(strides: &mut [LegStrides; 2], legs: &[LegTelemetry; 2], t_ns: u64) {
    for (s, telemetry) in strides.iter_mut().zip(legs) {
        if telemetry.step_start {
            while s.starts.front().is_some_and(|st| st.t_ns < t_ns) {
                s.starts.pop_front();
            }
        }
        if s.previous.is_none() {
            let keep_from = s.starts.front().map_or(t_ns, |st| st.t_ns);
            while s.velocity.front().is_some_and(|v| v.0 < keep_from) {
                s.velocity.pop_front();
            }
        }
    }
}

/// The steps the scorer scored at the tick at `t_ns` (those from index
/// `from` on): their rows, and the stride each closes.
fn score_new_steps(
    scorer: &StepScorer,
    from: usize,
    t_ns: u64,
    strides: &mut [LegStrides; 2],
    rows: &mut Vec<StepRow>,
    per_leg: &mut [Strides; 2],
) {
    for step in &scorer.scored_steps()[from..] {
        let leg = step.leg.index();
        let s = &mut strides[leg];
        while s.starts.front().is_some_and(|st| st.t_ns < step.start_ns) {
            s.starts.pop_front();
        }
        let start = s.starts.pop_front().filter(|st| st.t_ns == step.start_ns);
        // The stride from the previous scored step's start to this one's.
        if let Some((row, a, truth)) = s.previous {
            let b = step.start_ns;
            let from = s.velocity.partition_point(|v| v.0 < a);
            let to = s.velocity.partition_point(|v| v.0 < b);
            let samples: Vec<(u64, f64)> = s.velocity.range(from..to).copied().collect();
            if samples.len() >= 4 {
                let k = truth.index();
                let stride_s = (b - a) as f64 * 1e-9;
                let top = samples
                    .iter()
                    .map(|v| v.1)
                    .fold(f64::NEG_INFINITY, f64::max);
                per_leg[leg].time[k].push(stride_s);
                per_leg[leg].peak[k].push(top);
                let span_s = (samples[samples.len() - 1].0 - samples[0].0) as f64 * 1e-9;
                let rate = (samples.len() - 1) as f64 / span_s.max(1e-9);
                let norm: Vec<f64> = samples.iter().map(|v| v.1.abs()).collect();
                let value = sparc(&norm, rate);
                if let Some(v) = value {
                    per_leg[leg].sparc[k].push(v);
                }
                let r = &mut rows[row];
                r.stride_s = Some(stride_s);
                r.cadence_steps_per_min = Some(120.0 / stride_s);
                r.peak_swing_velocity_rad_s = Some(top);
                r.sparc = value;
            }
        }
        while s.velocity.front().is_some_and(|v| v.0 < step.start_ns) {
            s.velocity.pop_front();
        }
        rows.push(StepRow {
            leg: ["left", "right"][leg],
            step: s.scored,
            t_start_s: step.start_ns as f64 * 1e-9,
            t_end_s: t_ns as f64 * 1e-9,
            truth: step.truth,
            decided: step.decided,
            gain_rad: start.map_or(f64::NAN, |st| st.gain_rad),
            vote_sums: start.map_or([f64::NAN; 3], |st| st.vote_sums),
            fallback_start: start.is_some_and(|st| st.fallback),
            stride_s: None,
            cadence_steps_per_min: None,
            peak_swing_velocity_rad_s: None,
            sparc: None,
        });
        s.previous = Some((rows.len() - 1, step.start_ns, step.truth));
        s.scored += 1;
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
        if let (Some(paper), Some(rule)) = (&self.paper_vote, &self.decision) {
            paper.render_as_peer(rule, &mut s);
        }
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
        for m in &self.marks {
            let _ = writeln!(s, "mark at {:.2} s: {}", m.t_s, m.label);
        }
        if let Some(why) = &self.truncated {
            let _ = writeln!(s, "note: the file ends early ({why})");
        }
        s
    }
}
