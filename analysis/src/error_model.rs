//! How a classifier errs in time, measured on its per-frame outputs with
//! their truth, and the stub's correlated model fitted to it
//! (`exohal vote --errors`, `exohal vote --fit-stub`; docs/classifier-errors.md).
//!
//! A *change* is where the true class of consecutive frames differs; it
//! happens halfway between them. A frame is *steady* more than
//! [`STEADY_S`] from every change. A *run* is a maximal stretch of
//! consecutive wrong frames; its length is its frame count times the
//! sequence's mean frame interval.

use crate::vote::{ScoreFrame, VoteError};
use exohal_core::{Terrain, TruthChange, TruthChanges};
use exohal_hal::record::reader::{Pixels, Recorded, RecordingReader};
use exohal_stub::{CorrelatedConfig, CorrelatedErrors, MeanSd};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// A frame farther than this from every change is steady, s.
pub const STEADY_S: f64 = 2.0;
/// A frame this close to a change is "at" the change, s.
pub const NEAR_S: f64 = 0.5;
/// A switch this long after its change is a slow one, s.
pub const SLOW_SWITCH_S: f64 = 0.35;
/// A switch is placed at the split nearest its change among those that
/// disagree with the frames at most this much time's worth of frames more
/// than the best, s.
pub const SWITCH_MARGIN_S: f64 = 0.1;
/// How far from a change its switch is looked for, s (at most half the
/// time to the changes beside it).
pub const SWITCH_REACH_S: f64 = 1.5;
/// The windows that tile [`STEADY_S`] on each side of a change, s.
pub const WINDOW_S: f64 = 0.5;

/// One frame's outcome: what was shown against the truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Time, s.
    pub t_s: f64,
    /// The true class.
    pub truth: Terrain,
    /// The class shown (largest probability).
    pub shown: Terrain,
    /// Its confidence.
    pub confidence: f64,
    /// The probabilities, IS, LG, DS.
    pub probabilities: [f64; 3],
}

impl Outcome {
    fn wrong(&self) -> bool {
        self.shown != self.truth
    }
}

/// A sequence of outcomes (one file, one recording) and its changes.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// Where it came from.
    pub name: String,
    /// The frames with a truth, in time order.
    pub frames: Vec<Outcome>,
    /// The changes: (time, terrain before, terrain after).
    pub changes: Vec<(f64, Terrain, Terrain)>,
}

impl Sequence {
    /// The frames of `scores` that carry a truth.
    pub fn from_scores(name: &str, scores: &[ScoreFrame]) -> Self {
        let frames = scores
            .iter()
            .filter_map(|f| {
                let truth = f.truth?;
                let c = f.classification();
                Some(Outcome {
                    t_s: f.t_ns as f64 * 1e-9,
                    truth,
                    shown: c.terrain,
                    confidence: f64::from(c.confidence),
                    probabilities: f.probabilities.map(f64::from),
                })
            })
            .collect();
        Self::new(name, frames)
    }

    /// `frames`, their changes found.
    pub fn new(name: &str, frames: Vec<Outcome>) -> Self {
        let changes = frames
            .windows(2)
            .filter(|w| w[0].truth != w[1].truth)
            .map(|w| ((w[0].t_s + w[1].t_s) / 2.0, w[0].truth, w[1].truth))
            .collect();
        Self {
            name: name.into(),
            frames,
            changes,
        }
    }

    /// Every `n`th frame of it (all for 0 or 1), changes found again.
    pub fn every_nth(self, n: usize) -> Self {
        if n <= 1 {
            return self;
        }
        let frames = self.frames.into_iter().step_by(n).collect();
        Self::new(&self.name, frames)
    }

    /// The mean frame interval, s.
    pub fn frame_interval_s(&self) -> f64 {
        match (self.frames.first(), self.frames.last()) {
            (Some(a), Some(b)) if self.frames.len() > 1 => {
                (b.t_s - a.t_s) / (self.frames.len() - 1) as f64
            }
            _ => 0.0,
        }
    }

    /// Signed time from the nearest change to `t_s` (negative before it),
    /// and its index.
    fn nearest_change(&self, t_s: f64) -> Option<(f64, usize)> {
        let at = self.changes.partition_point(|c| c.0 <= t_s);
        [at.checked_sub(1), (at < self.changes.len()).then_some(at)]
            .into_iter()
            .flatten()
            .map(|i| (t_s - self.changes[i].0, i))
            .min_by(|a, b| a.0.abs().total_cmp(&b.0.abs()))
    }

    fn is_steady(&self, t_s: f64) -> bool {
        self.nearest_change(t_s)
            .is_none_or(|(d, _)| d.abs() > STEADY_S)
    }

    /// The runs of wrong frames: (first index, count).
    fn runs(&self) -> Vec<(usize, usize)> {
        let mut runs = Vec::new();
        let mut start = None;
        for (i, f) in self.frames.iter().enumerate() {
            match (f.wrong(), start) {
                (true, None) => start = Some(i),
                (false, Some(s)) => {
                    runs.push((s, i - s));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            runs.push((s, self.frames.len() - s));
        }
        runs
    }
}

/// Reads a recording's per-frame outputs against its truth: each
/// `/classification` with the `/camera/truth` of its frame.
pub fn read_recording(path: &Path) -> Result<Sequence, VoteError> {
    let name = path.display().to_string();
    let settings = |e: exohal_hal::record::reader::ReadError| VoteError::Settings(e.to_string());
    let mut reader = RecordingReader::open(path, Pixels::Skip).map_err(settings)?;
    let mut truth = BTreeMap::new();
    let mut frames = Vec::new();
    while let Some(message) = reader.next_message().map_err(settings)? {
        match message.recorded {
            Recorded::FrameTruth(f) => {
                truth.insert(f.t_ns, f.terrain);
            }
            Recorded::Classification(c) => {
                if let Some(&t) = truth.get(&c.t_ns) {
                    frames.push(Outcome {
                        t_s: c.t_ns as f64 * 1e-9,
                        truth: t,
                        shown: c.terrain,
                        confidence: f64::from(c.confidence),
                        probabilities: c.probabilities.map(f64::from),
                    });
                }
                // Frames are classified in order; older ones never will be.
                truth = truth.split_off(&c.t_ns);
            }
            _ => {}
        }
    }
    frames.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Ok(Sequence::new(&name, frames))
}

/// The table: how a classifier errs in time, pooled over sequences.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorTable {
    /// Frames with a truth.
    pub frames: usize,
    /// Changes of terrain.
    pub changes: usize,
    /// Frames wrong more than [`STEADY_S`] from a change.
    pub steady_wrong: f64,
    /// Steady frames wrong, by true class (IS, LG, DS).
    pub steady_wrong_by_class: [f64; 3],
    /// The share of steady frames of each true class: the course's mix,
    /// which weighs `steady_wrong`.
    pub steady_share_by_class: [f64; 3],
    /// Frames wrong within [`NEAR_S`] of a change.
    pub near_wrong: f64,
    /// Mean length of a run of wrong frames all steady, s.
    pub steady_run_s: f64,
    /// Mean length of a run of wrong frames all within [`STEADY_S`] of a
    /// change, s.
    pub near_run_s: f64,
    /// [`WINDOW_S`] windows tiling [`STEADY_S`] either side of a change
    /// whose frames are mostly wrong.
    pub majority_wrong_windows: f64,
    /// Mean confidence of a right answer.
    pub confidence_right: f64,
    /// Mean confidence of a wrong answer.
    pub confidence_wrong: f64,
    /// The chance that a frame is wrong after a wrong frame.
    pub wrong_after_wrong: f64,
    /// The chance that a frame is wrong.
    pub wrong: f64,
}

#[derive(Default)]
struct Ratio(f64, f64);

impl Ratio {
    fn add(&mut self, hit: bool) {
        self.0 += f64::from(u8::from(hit));
        self.1 += 1.0;
    }
    fn add_value(&mut self, v: f64) {
        self.0 += v;
        self.1 += 1.0;
    }
    fn get(&self) -> f64 {
        if self.1 > 0.0 { self.0 / self.1 } else { 0.0 }
    }
}

impl ErrorTable {
    /// Measures `sequences`, pooled.
    pub fn measure(sequences: &[Sequence]) -> Self {
        let mut steady = Ratio::default();
        let mut steady_by_class: [Ratio; 3] = Default::default();
        let mut near = Ratio::default();
        let mut steady_runs = Ratio::default();
        let mut near_runs = Ratio::default();
        let mut windows = Ratio::default();
        let mut right = Ratio::default();
        let mut wrong_confidence = Ratio::default();
        let mut after_wrong = Ratio::default();
        let mut wrong = Ratio::default();
        let (mut frames, mut changes) = (0, 0);
        for s in sequences {
            frames += s.frames.len();
            changes += s.changes.len();
            let interval = s.frame_interval_s();
            for (i, f) in s.frames.iter().enumerate() {
                let distance = s.nearest_change(f.t_s).map(|(d, _)| d.abs());
                if distance.is_none_or(|d| d > STEADY_S) {
                    steady.add(f.wrong());
                    steady_by_class[f.truth.index()].add(f.wrong());
                }
                if distance.is_some_and(|d| d <= NEAR_S) {
                    near.add(f.wrong());
                }
                if f.wrong() {
                    wrong_confidence.add_value(f.confidence);
                } else {
                    right.add_value(f.confidence);
                }
                wrong.add(f.wrong());
                if i > 0 && s.frames[i - 1].wrong() {
                    after_wrong.add(f.wrong());
                }
            }
            for (first, count) in s.runs() {
                let run = &s.frames[first..first + count];
                let length = count as f64 * interval;
                if run.iter().all(|f| s.is_steady(f.t_s)) {
                    steady_runs.add_value(length);
                } else if run.iter().all(|f| {
                    s.nearest_change(f.t_s)
                        .is_some_and(|(d, _)| d.abs() <= STEADY_S)
                }) {
                    near_runs.add_value(length);
                }
            }
            for &(at, _, _) in &s.changes {
                let tiles = (2.0 * STEADY_S / WINDOW_S).round() as usize;
                for k in 0..tiles {
                    let from = at - STEADY_S + k as f64 * WINDOW_S;
                    let lo = s.frames.partition_point(|f| f.t_s < from);
                    let hi = s.frames.partition_point(|f| f.t_s < from + WINDOW_S);
                    let inside = &s.frames[lo..hi];
                    if !inside.is_empty() {
                        let w = inside.iter().filter(|f| f.wrong()).count();
                        windows.add(2 * w > inside.len());
                    }
                }
            }
        }
        Self {
            frames,
            changes,
            steady_wrong: steady.get(),
            steady_wrong_by_class: std::array::from_fn(|k| steady_by_class[k].get()),
            steady_share_by_class: std::array::from_fn(|k| {
                if steady.1 > 0.0 {
                    steady_by_class[k].1 / steady.1
                } else {
                    0.0
                }
            }),
            near_wrong: near.get(),
            steady_run_s: steady_runs.get(),
            near_run_s: near_runs.get(),
            majority_wrong_windows: windows.get(),
            confidence_right: right.get(),
            confidence_wrong: wrong_confidence.get(),
            wrong_after_wrong: after_wrong.get(),
            wrong: wrong.get(),
        }
    }

    /// The rows as (label, value as printed).
    pub fn rows(&self) -> Vec<(&'static str, String)> {
        let pct = |v: f64| format!("{:.1} %", 100.0 * v);
        vec![
            (
                "frames wrong more than 2 s from a change of terrain",
                pct(self.steady_wrong),
            ),
            (
                "  of them, by true class IS / LG / DS (share of steady frames)",
                format!(
                    "{} / {} / {} ({:.0} / {:.0} / {:.0} %)",
                    pct(self.steady_wrong_by_class[0]),
                    pct(self.steady_wrong_by_class[1]),
                    pct(self.steady_wrong_by_class[2]),
                    100.0 * self.steady_share_by_class[0],
                    100.0 * self.steady_share_by_class[1],
                    100.0 * self.steady_share_by_class[2],
                ),
            ),
            (
                "frames wrong within 0.5 s of a change",
                pct(self.near_wrong),
            ),
            (
                "mean length of a run of wrong frames, steady / within 2 s of a change",
                format!("{:.3} / {:.3} s", self.steady_run_s, self.near_run_s),
            ),
            (
                "0.5 s windows within 2 s of a change whose majority is wrong",
                pct(self.majority_wrong_windows),
            ),
            (
                "mean confidence when right / when wrong",
                format!(
                    "{:.2} / {:.2}",
                    self.confidence_right, self.confidence_wrong
                ),
            ),
            (
                "P(wrong after wrong) / P(wrong)",
                format!("{:.3} / {:.3}", self.wrong_after_wrong, self.wrong),
            ),
        ]
    }

    /// The table as text.
    pub fn render(&self) -> String {
        let mut out = format!(
            "{} frames, {} changes of terrain\n",
            self.frames, self.changes
        );
        for (label, value) in self.rows() {
            out += &format!("  {label:<72} {value}\n");
        }
        out
    }
}

impl ErrorTable {
    /// The parameters these data say nothing of, so that [`fit`] leaves
    /// them at the defaults (or at no rate): those of the changes of
    /// terrain without a change, those of wrong answers without a wrong
    /// frame, a right answer's confidence without a right one.
    pub fn unfitted(&self) -> Vec<&'static str> {
        let mut out = Vec::new();
        if self.changes == 0 {
            out.extend([
                "switch_delay_mean_s",
                "switch_delay_sd_s",
                "slow_switch_*",
                "early_*",
                "late_*",
            ]);
        }
        if self.wrong == 0.0 {
            out.extend([
                "wrong_class",
                "run_mean_s",
                "confidence_wrong",
                "truth_share_when_wrong",
            ]);
        }
        if self.frames > 0 && self.wrong == 1.0 {
            out.push("confidence_right");
        }
        out
    }
}

/// Rounds to 3 significant digits (what the fit prints and the defaults
/// hold).
fn round3(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        // A negative zero prints as `-0.0`: zero is zero.
        return v + 0.0;
    }
    let digits = 2 - v.abs().log10().floor() as i32;
    let scale = 10f64.powi(digits);
    (v * scale).round() / scale
}

/// The chance that an exponential run of mean `mean_s` shows on at least
/// one frame `interval_s` apart (it starts at a random phase).
fn chance_seen(mean_s: f64, interval_s: f64) -> f64 {
    if interval_s <= 0.0 {
        return 1.0;
    }
    (mean_s / interval_s) * (1.0 - (-interval_s / mean_s).exp())
}

/// Rounds of [`fit`]'s calibration; the answer is the mean of the later
/// half.
pub const CALIBRATION_ROUNDS: usize = 12;
/// How far each round moves toward what the model's measure missed.
const CALIBRATION_STEP: f64 = 0.7;
/// An onset rate below this is none, per second.
const NEGLIGIBLE_ONSET_PER_S: f64 = 0.05;
/// How many times each round replays the model over the sequences.
pub const CALIBRATION_REPLICATES: u64 = 6;

/// Fits the correlated model to `sequences` (see the module doc of
/// `exohal_stub::correlated` for the parameters), rounded to 3 significant
/// digits; `None` when the sequences hold no frames.
///
/// The measures of [`direct`] are biased for some parameters (a run of
/// errors just after a change reads as a late switch; runs that follow one
/// another read as one), so the fit calibrates: it runs the model over the
/// sequences' own frames and changes, measures its answers the same way,
/// and moves each parameter by what the model's measure misses of the
/// data's, [`CALIBRATION_ROUNDS`] times (indirect inference). Confidences,
/// the wrong classes and the level's spread are measured directly.
pub fn fit(sequences: &[Sequence]) -> Option<CorrelatedConfig> {
    let target = direct(sequences)?;
    let goal = calibrated(&target);
    let mut theta = target.clone();
    let mut settled = Vec::new();
    for round in 0..CALIBRATION_ROUNDS {
        let model = CorrelatedConfig {
            level_log_sd: 0.0,
            ..theta.clone()
        };
        let simulated: Vec<Sequence> = (0..CALIBRATION_REPLICATES)
            .flat_map(|r| {
                let model = &model;
                sequences.iter().enumerate().map(move |(i, s)| {
                    // The same draws every round (common random numbers):
                    // rounds differ by the parameters alone.
                    let seed = r << 20 | i as u64;
                    replay_model(s, model, seed)
                })
            })
            .collect();
        let Some(got) = direct(&simulated) else {
            break;
        };
        let (now, seen) = (calibrated(&theta), calibrated(&got));
        let next: Vec<f64> = (0..now.len())
            .map(|k| now[k] + CALIBRATION_STEP * (goal[k] - seen[k]))
            .collect();
        theta = with_calibrated(&theta, &next);
        if round >= CALIBRATION_ROUNDS / 2 {
            settled.push(calibrated(&theta));
        }
    }
    // The mean of the later rounds, which wander about the answer.
    if !settled.is_empty() {
        let n = settled.len() as f64;
        let mean: Vec<f64> = (0..goal.len())
            .map(|k| settled.iter().map(|v| v[k]).sum::<f64>() / n)
            .collect();
        theta = with_calibrated(&theta, &mean);
    }
    // A fade without runs to fade says nothing: the measured one stays.
    if theta.early_onset_per_s < NEGLIGIBLE_ONSET_PER_S {
        theta.early_fade_s = target.early_fade_s;
    }
    if theta.late_onset_per_s < NEGLIGIBLE_ONSET_PER_S {
        theta.late_fade_s = target.late_fade_s;
    }
    Some(rounded(&CorrelatedConfig {
        confidence_right: target.confidence_right,
        confidence_wrong: target.confidence_wrong,
        wrong_class: target.wrong_class,
        truth_share_when_wrong: target.truth_share_when_wrong,
        level_log_sd: target.level_log_sd,
        ..theta
    }))
}

/// The calibrated parameters, where an additive step is sensible (logs of
/// the positive ones).
fn calibrated(c: &CorrelatedConfig) -> Vec<f64> {
    let log = |v: f64, floor: f64| (v.max(0.0) + floor).ln();
    vec![
        log(c.onset_per_s[0], 0.01),
        log(c.onset_per_s[1], 0.01),
        log(c.onset_per_s[2], 0.01),
        log(c.run_mean_s, 0.0),
        c.switch_delay_mean_s,
        log(c.switch_delay_sd_s, 0.005),
        log(c.slow_switch_share, 0.005),
        log(c.slow_switch_max_s - c.slow_switch_min_s, 0.01),
        log(c.early_onset_per_s, 0.01),
        log(c.early_fade_s, 0.0),
        log(c.late_onset_per_s, 0.01),
        log(c.late_fade_s, 0.0),
    ]
}

/// `c` with the calibrated parameters `v`, kept in their ranges.
fn with_calibrated(c: &CorrelatedConfig, v: &[f64]) -> CorrelatedConfig {
    let exp = |x: f64, floor: f64, lo: f64, hi: f64| (x.exp() - floor).clamp(lo, hi);
    let rate = |x: f64| exp(x, 0.01, 0.0, 100.0);
    CorrelatedConfig {
        onset_per_s: [rate(v[0]), rate(v[1]), rate(v[2])],
        run_mean_s: exp(v[3], 0.0, 1e-3, 10.0),
        switch_delay_mean_s: v[4].clamp(-10.0, 10.0),
        switch_delay_sd_s: exp(v[5], 0.005, 0.0, 10.0),
        slow_switch_share: exp(v[6], 0.005, 0.0, 1.0),
        slow_switch_max_s: c.slow_switch_min_s + exp(v[7], 0.01, 0.0, 10.0 - c.slow_switch_min_s),
        early_onset_per_s: rate(v[8]),
        early_fade_s: exp(v[9], 0.0, 0.01, 2.0 * STEADY_S),
        late_onset_per_s: rate(v[10]),
        late_fade_s: exp(v[11], 0.0, 0.01, 2.0 * STEADY_S),
        ..c.clone()
    }
}

/// `c` to 3 significant digits.
fn rounded(c: &CorrelatedConfig) -> CorrelatedConfig {
    let mean_sd = |m: MeanSd| MeanSd {
        mean: round3(m.mean.clamp(0.34, 0.999)),
        sd: round3(m.sd),
    };
    CorrelatedConfig {
        onset_per_s: c.onset_per_s.map(round3),
        wrong_class: c.wrong_class.map(|row| row.map(round3)),
        run_mean_s: round3(c.run_mean_s),
        switch_delay_mean_s: round3(c.switch_delay_mean_s),
        switch_delay_sd_s: round3(c.switch_delay_sd_s),
        slow_switch_share: round3(c.slow_switch_share),
        slow_switch_min_s: round3(c.slow_switch_min_s),
        slow_switch_max_s: round3(c.slow_switch_max_s),
        early_onset_per_s: round3(c.early_onset_per_s),
        early_fade_s: round3(c.early_fade_s),
        late_onset_per_s: round3(c.late_onset_per_s),
        late_fade_s: round3(c.late_fade_s),
        confidence_right: mean_sd(c.confidence_right),
        confidence_wrong: mean_sd(c.confidence_wrong),
        truth_share_when_wrong: round3(c.truth_share_when_wrong),
        level_log_sd: round3(c.level_log_sd),
    }
}

/// The model's answers on `sequence`'s frames, its changes annotated as
/// the simulated camera annotates frames.
pub fn replay_model(sequence: &Sequence, config: &CorrelatedConfig, seed: u64) -> Sequence {
    let Ok(mut model) = CorrelatedErrors::new(config.clone(), seed) else {
        return Sequence::new(&sequence.name, Vec::new());
    };
    let ns = |t_s: f64| (t_s.max(0.0) * 1e9) as u64;
    let change = |i: usize| {
        let (at, from, to) = sequence.changes[i];
        TruthChange {
            index: i as u32,
            t_ns: ns(at),
            from,
            to,
        }
    };
    let frames = sequence
        .frames
        .iter()
        .map(|f| {
            let after = sequence.changes.partition_point(|c| c.0 <= f.t_s);
            let changes = TruthChanges {
                previous: after.checked_sub(1).map(change),
                next: (after < sequence.changes.len()).then(|| change(after)),
            };
            let t_ns = ns(f.t_s);
            let answer = model.answer(t_ns, f.truth, Some(&changes));
            let c = model.classification(t_ns, f.truth, answer);
            Outcome {
                t_s: f.t_s,
                truth: f.truth,
                shown: c.terrain,
                confidence: f64::from(c.confidence),
                probabilities: c.probabilities.map(f64::from),
            }
        })
        .collect();
    Sequence::new(&sequence.name, frames)
}

/// The parameters as measured straight from the frames, before
/// calibration ([`fit`]); `None` when the sequences hold no frames.
pub fn direct(sequences: &[Sequence]) -> Option<CorrelatedConfig> {
    let frames: usize = sequences.iter().map(|s| s.frames.len()).sum();
    if frames == 0 {
        return None;
    }
    let defaults = CorrelatedConfig::default();
    // 1. Steady runs: their lengths, classes and onsets. On each frame not
    // in a run a new one shows with chance h; a run goes on to the next
    // frame with chance q = exp(-interval/μ), and when it ends the next
    // frame may start another (which the frames show as one longer run).
    // So a run starts on a frame after a right one with chance h, and runs
    // seen last 1 / ((1 - q)(1 - h)) frames.
    let mut steady_frames = [0.0f64; 3];
    let mut steady_wrong = [0.0f64; 3];
    let mut runs_by_class = [0.0f64; 3];
    let mut shown = [[0.0f64; 3]; 3];
    let (mut run_frames, mut runs, mut interval_sum) = (0.0, 0.0, 0.0);
    let mut per_sequence = Vec::new();
    for s in sequences {
        let interval = s.frame_interval_s();
        let mut frames = [0.0f64; 3];
        for f in &s.frames {
            if s.is_steady(f.t_s) {
                frames[f.truth.index()] += 1.0;
                steady_wrong[f.truth.index()] += f64::from(u8::from(f.wrong()));
            }
        }
        let mut count = 0.0;
        for (first, n) in s.runs() {
            let run = &s.frames[first..first + n];
            if run.iter().all(|f| s.is_steady(f.t_s)) {
                let truth = run[0].truth.index();
                runs_by_class[truth] += 1.0;
                shown[truth][run[0].shown.index()] += 1.0;
                run_frames += n as f64;
                runs += 1.0;
                interval_sum += interval;
                count += 1.0;
            }
        }
        for k in 0..3 {
            steady_frames[k] += frames[k];
        }
        per_sequence.push((count, frames, interval));
    }
    let interval = if runs > 0.0 {
        interval_sum / runs
    } else {
        sequences
            .iter()
            .map(Sequence::frame_interval_s)
            .fold(0.0, f64::max)
    };
    let start_chance: [f64; 3] = std::array::from_fn(|k| {
        let right = steady_frames[k] - steady_wrong[k];
        if right > 0.0 {
            (runs_by_class[k] / right).min(0.99)
        } else {
            0.0
        }
    });
    let mean_start_chance = if runs > 0.0 {
        (0..3)
            .map(|k| runs_by_class[k] * start_chance[k])
            .sum::<f64>()
            / runs
    } else {
        0.0
    };
    let mean_frames = if runs > 0.0 { run_frames / runs } else { 1.0 };
    let ends = (1.0 / mean_frames / (1.0 - mean_start_chance)).min(1.0);
    let run_mean_s = if ends < 1.0 && interval > 0.0 {
        -interval / (1.0 - ends).ln()
    } else {
        interval.max(2e-3) / 2.0
    }
    .clamp(1e-3, 10.0);
    let seen = |interval: f64| chance_seen(run_mean_s, interval);
    // h = 1 - exp(-Λ·μ·(1 - exp(-interval/μ))), for Λ.
    let covering = run_mean_s * (1.0 - (-interval / run_mean_s).exp());
    let onset_per_s: [f64; 3] = std::array::from_fn(|k| {
        if covering > 0.0 {
            (-(1.0 - start_chance[k]).ln() / covering).min(100.0)
        } else {
            0.0
        }
    });
    let wrong_class: [[f64; 3]; 3] = std::array::from_fn(|t| {
        let total: f64 = shown[t].iter().sum();
        std::array::from_fn(|k| match (k == t, total > 0.0) {
            (true, _) => 0.0,
            (false, true) => shown[t][k] / total,
            (false, false) => 0.5,
        })
    });
    // 2. The error level from sequence to sequence: the spread of the
    // log ratio of runs seen to runs expected, less its Poisson part.
    let ratios: Vec<(f64, f64)> = per_sequence
        .iter()
        .map(|&(count, frames, interval)| {
            let expected: f64 = (0..3)
                .map(|k| onset_per_s[k] * frames[k] * interval * seen(interval))
                .sum();
            (
                ((count + 0.5) / (expected + 0.5)).ln(),
                1.0 / (expected + 0.5),
            )
        })
        .collect();
    let level_log_sd = if ratios.len() > 1 {
        let n = ratios.len() as f64;
        let mean = ratios.iter().map(|r| r.0).sum::<f64>() / n;
        let variance = ratios.iter().map(|r| (r.0 - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let poisson = ratios.iter().map(|r| r.1).sum::<f64>() / n;
        (variance - poisson).max(0.0).sqrt().min(2.0)
    } else {
        0.0
    };
    // 3. Each change's switch: the split of its window that disagrees with
    // the fewest frames (the nearest the change among equals).
    let mut delays = Vec::new();
    // A frame near a switch: the time from it, whether it shows the other
    // side's terrain, its interval, how often a steady frame of its truth
    // shows that terrain, and the change's direction.
    struct Sample {
        u: f64,
        other: bool,
        interval: f64,
        base: f64,
        direction: usize,
    }
    let steady_share = |truth: Terrain, other: Terrain| {
        let k = truth.index();
        if steady_frames[k] > 0.0 {
            steady_wrong[k] / steady_frames[k] * wrong_class[k][other.index()]
        } else {
            0.0
        }
    };
    let (mut early, mut late) = (Vec::new(), Vec::new());
    for s in sequences {
        let interval = s.frame_interval_s();
        for (i, &(at, from, to)) in s.changes.iter().enumerate() {
            let before = i
                .checked_sub(1)
                .map_or(f64::INFINITY, |j| at - s.changes[j].0);
            let after = s.changes.get(i + 1).map_or(f64::INFINITY, |c| c.0 - at);
            let reach = (before.min(after) / 2.0).min(SWITCH_REACH_S);
            let lo = s.frames.partition_point(|f| f.t_s < at - reach);
            let hi = s.frames.partition_point(|f| f.t_s < at + reach);
            let window = &s.frames[lo..hi];
            if window.is_empty() {
                continue;
            }
            // Disagreements of "from before split k, to from it on"; of the
            // splits within SWITCH_MARGIN_S worth of frames of the fewest,
            // the nearest the change (a short run of errors beside a change
            // is not a late switch).
            let mut cost: usize = window.iter().filter(|f| f.shown != to).count();
            let mut splits = Vec::with_capacity(window.len() + 1);
            for k in 0..=window.len() {
                let split = match k {
                    0 => window[0].t_s - interval / 2.0,
                    k if k == window.len() => window[k - 1].t_s + interval / 2.0,
                    k => (window[k - 1].t_s + window[k].t_s) / 2.0,
                };
                splits.push((cost, split - at, split));
                if let Some(f) = window.get(k) {
                    cost = cost + usize::from(f.shown != from) - usize::from(f.shown != to);
                }
            }
            let fewest = splits.iter().map(|x| x.0).min().unwrap_or(0);
            let margin = if interval > 0.0 {
                (SWITCH_MARGIN_S / interval).round() as usize
            } else {
                0
            };
            let best = splits
                .iter()
                .filter(|x| x.0 <= fewest + margin)
                .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .copied()
                .unwrap_or((0, 0.0, at));
            let (_, delay, switch) = best;
            delays.push(delay);
            // The other side's terrain around the switch, beyond the
            // steady level, as an area and a first moment in time.
            let reach_out = |gap: f64| gap.min(STEADY_S);
            let early_lo = s
                .frames
                .partition_point(|f| f.t_s < switch - reach_out(before));
            let early_hi = s.frames.partition_point(|f| f.t_s < switch.min(at));
            for f in &s.frames[early_lo..early_hi] {
                early.push(Sample {
                    u: switch - f.t_s,
                    other: f.shown == to,
                    interval,
                    base: steady_share(from, to),
                    direction: from.index() * 3 + to.index(),
                });
            }
            let late_lo = s.frames.partition_point(|f| f.t_s < switch.max(at));
            let late_hi = s
                .frames
                .partition_point(|f| f.t_s < switch + reach_out(after));
            for f in &s.frames[late_lo..late_hi] {
                late.push(Sample {
                    u: f.t_s - switch,
                    other: f.shown == from,
                    interval,
                    base: steady_share(to, from),
                    direction: from.index() * 3 + to.index(),
                });
            }
        }
    }
    let n_changes = delays.len().max(1) as f64;
    // Most switches fall near the change; a few come much later (a slow
    // switch): the core's mean and spread, and the slow ones' share and
    // mean delay.
    let (core, slow): (Vec<f64>, Vec<f64>) = delays.iter().partition(|&&d| d <= SLOW_SWITCH_S);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let (switch_delay_mean_s, switch_delay_sd_s) = if core.len() > 1 {
        let m = mean(&core);
        let var = core.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (core.len() - 1) as f64;
        (m, var.sqrt())
    } else {
        (defaults.switch_delay_mean_s, defaults.switch_delay_sd_s)
    };
    // Slow ones, uniform from SLOW_SWITCH_S on: the mean gives the end.
    let (slow_switch_share, slow_switch_max_s) = if slow.is_empty() {
        (0.0, defaults.slow_switch_max_s)
    } else {
        let end = 2.0 * mean(&slow) - SLOW_SWITCH_S;
        (
            slow.len() as f64 / n_changes,
            end.clamp(SLOW_SWITCH_S, 10.0),
        )
    };
    // The other side's terrain around the switch beyond what a steady
    // frame of the same truth shows, as an area and a first moment in time
    // per change. An exponential fade a·exp(-u/τ) has area a·τ and first
    // moment a·τ²; a share a of frames covered means runs start at
    // -ln(1 - a)/μ. A direction of change whose frames show less than
    // steady ones (the model has no rate below the steady one) adds
    // nothing.
    let fade = |samples: &[Sample], default_fade: f64| {
        let (mut area, mut moment) = ([0.0f64; 9], [0.0f64; 9]);
        for x in samples {
            let excess = f64::from(u8::from(x.other)) - x.base;
            area[x.direction] += excess * x.interval / n_changes;
            moment[x.direction] += excess * x.u * x.interval / n_changes;
        }
        let kept = (0..9).filter(|&d| area[d] > 0.0 && moment[d] > 0.0);
        let (area, moment) = kept.fold((0.0, 0.0), |(a, m), d| (a + area[d], m + moment[d]));
        if area <= 0.0 {
            return (0.0, default_fade);
        }
        let tau = (moment / area).clamp(0.01, 10.0);
        let share = (area / tau).min(0.95);
        ((-(1.0 - share).ln() / run_mean_s).min(100.0), tau)
    };
    let (early_onset_per_s, early_fade_s) = fade(&early, defaults.early_fade_s);
    let (late_onset_per_s, late_fade_s) = fade(&late, defaults.late_fade_s);
    // 4. Confidences and what a wrong answer leaves the truth.
    let moments = |right: bool, default: MeanSd| {
        let values: Vec<f64> = sequences
            .iter()
            .flat_map(|s| &s.frames)
            .filter(|f| f.wrong() != right)
            .map(|f| f.confidence)
            .collect();
        if values.is_empty() {
            return default;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        MeanSd { mean, sd }
    };
    let shares: Vec<f64> = sequences
        .iter()
        .flat_map(|s| &s.frames)
        .filter(|f| f.wrong() && f.confidence < 1.0)
        .map(|f| (f.probabilities[f.truth.index()] / (1.0 - f.confidence)).clamp(0.0, 1.0))
        .collect();
    let truth_share_when_wrong = if shares.is_empty() {
        defaults.truth_share_when_wrong
    } else {
        shares.iter().sum::<f64>() / shares.len() as f64
    };
    Some(CorrelatedConfig {
        onset_per_s,
        wrong_class,
        run_mean_s,
        switch_delay_mean_s,
        switch_delay_sd_s,
        slow_switch_share,
        slow_switch_min_s: SLOW_SWITCH_S,
        slow_switch_max_s,
        early_onset_per_s,
        early_fade_s,
        late_onset_per_s,
        late_fade_s,
        confidence_right: moments(true, defaults.confidence_right),
        confidence_wrong: moments(false, defaults.confidence_wrong),
        truth_share_when_wrong,
        level_log_sd,
    })
}

/// The profile section of a fitted model, as `exohal vote --fit-stub`
/// prints it.
pub fn profile_section(config: &CorrelatedConfig) -> String {
    let mut table = toml::Table::new();
    if let Ok(toml::Value::Table(fitted)) = toml::Value::try_from(config) {
        table = fitted;
    }
    let mut out = String::from(
        "[classifier]\nplugin = \"stub\"\nmodel = \"correlated\"\n\n[classifier.correlated]\n",
    );
    // Tables are written inline (`{ mean = .., sd = .. }`).
    for (key, value) in table {
        out += &format!("{key} = {value}\n");
    }
    out
}
