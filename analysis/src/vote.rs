//! The decision stage run offline on a classifier's per-frame outputs
//! (`exohal vote`): the controller's own [`TerrainDecider`], one per leg,
//! fed the frames in order and asked at each step start, scored against
//! the frames' truth.
//!
//! **Input**: a CSV of per-frame outputs, in one of two layouts, told apart
//! by the header (other columns are ignored, in any order):
//!
//! * exohal's: `t_s` (frame time, s, increasing), `IS`, `LG`, `DS` (the
//!   frame's probabilities or confidences, each in `[0, 1]`) and optionally
//!   `truth` (`IS`, `LG` or `DS`);
//! * Zhang et al. 2019's (the layout of `tests/data/terrain-scores-zhang2019/`,
//!   taken unchanged): `frame` (index), `p_LG, p_US, p_DS, p_UR, p_DR`
//!   (five classes) and `label`; the time is `frame / frame_rate_hz`, and the
//!   classes map to exohal's three as the data's README says: IS = up
//!   stairs, DS = down stairs, LG = level ground and both ramps, the
//!   probabilities adding the same way.
//!
//! A bad row or value is an error naming the file, line and column.
//!
//! **Step starts**: every `step_period_s` for the left leg from `t0 + S`,
//! the right leg half a period later, `t0` the first frame's time, up to the
//! last frame; or read from a CSV of `leg,t_s` rows. A decision at `t` sees
//! the frames with `t_s ≤ t`, in order, each arriving at its own time.
//!
//! **Scoring** (with truth): a decision's truth is the truth of the last
//! frame at or before it (the camera looks about one step ahead: that is
//! the terrain the step's swing lands on). A decision is a *transition*
//! when its truth differs from the truth at the same leg's previous
//! decision, *steady* otherwise; a leg's first decision is neither.
//! Per-class precision is Eq. (11)'s, `TP / (TP + FP)`, over every decision
//! with a truth.

use exohal_core::assist::{DecisionRule, StepDecision, TerrainDecider, VoteConfig};
use exohal_core::{Classification, Leg, Terrain};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Read;

/// The frame rate of Zhang et al.'s sequences, frames/s (their README).
pub const ZHANG2019_FRAME_RATE_HZ: f64 = 15.5;

/// The default step period, s.
pub const DEFAULT_STEP_PERIOD_S: f64 = 1.1;

/// Why a file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum VoteError {
    /// A row or value that is not what the layout needs.
    #[error("{file}: line {line}, column {column}: {message}")]
    Malformed {
        /// The file.
        file: String,
        /// 1-based line.
        line: u64,
        /// The column's name (or its number where the header has none).
        column: String,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A header that names neither layout.
    #[error("{file}: line 1: {message}")]
    Header {
        /// The file.
        file: String,
        /// What was missing.
        message: String,
    },
    /// A setting out of range or unknown.
    #[error("{0}")]
    Settings(String),
    /// Reading failed.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The error.
        source: std::io::Error,
    },
}

/// One frame's classifier output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoreFrame {
    /// Frame time, ns from the file's first frame.
    pub t_ns: u64,
    /// Probabilities (or confidences), [`Terrain::ALL`] order.
    pub probabilities: [f32; 3],
    /// The true terrain of the frame, where the file has it.
    pub truth: Option<Terrain>,
}

impl ScoreFrame {
    /// The classification the controller would have received: the class of
    /// largest probability (the first in IS, LG, DS order among equals)
    /// with it as the confidence.
    pub fn classification(&self) -> Classification {
        let mut best = 0;
        for k in 1..3 {
            if self.probabilities[k] > self.probabilities[best] {
                best = k;
            }
        }
        Classification {
            t_ns: self.t_ns,
            terrain: Terrain::ALL[best],
            confidence: self.probabilities[best],
            probabilities: self.probabilities,
        }
    }
}

/// The longest time a file may span, s (as ns in a `u64` with room).
const MAX_SPAN_S: f64 = 1.8e10;

/// The most frames a score file may hold (four days at 30 frames/s): a
/// larger file is an error, not memory without end.
pub const MAX_FRAMES: usize = 10_000_000;

/// The most step starts a run may decide at (twelve days of walking at
/// 1 s a step per leg): a file whose frames span longer at the step period
/// asked for is an error, not a loop without end.
pub const MAX_STEPS: usize = 2_000_000;

enum Layout {
    Exohal {
        t: usize,
        p: [usize; 3],
        truth: Option<usize>,
    },
    Zhang {
        frame: usize,
        /// LG, US, DS, UR, DR.
        p: [usize; 5],
        label: usize,
    },
}

fn csv_error(file: &str, e: csv::Error) -> VoteError {
    let line = e.position().map_or(0, |p| p.line());
    let message = match e.into_kind() {
        csv::ErrorKind::Io(source) => {
            return VoteError::Io {
                file: file.to_string(),
                source,
            };
        }
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("the row has {len} fields, the header {expected_len}"),
        csv::ErrorKind::Utf8 { err, .. } => format!("not UTF-8 text: {err}"),
        other => format!("{other:?}"),
    };
    VoteError::Malformed {
        file: file.to_string(),
        line,
        column: "-".into(),
        message,
    }
}

/// A score CSV read.
#[derive(Clone, Debug, PartialEq)]
pub struct Scores {
    /// The first frame's time on the file's clock, s; frames count from it.
    pub origin_s: f64,
    /// The frames, in order.
    pub frames: Vec<ScoreFrame>,
}

/// Reads a score CSV (either layout of the module doc) from `input`;
/// `file` names it in errors.
pub fn read_scores(input: impl Read, file: &str, frame_rate_hz: f64) -> Result<Scores, VoteError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(input);
    let headers = reader.headers().map_err(|e| csv_error(file, e))?.clone();
    let names: Vec<String> = headers
        .iter()
        .map(|h| h.trim().trim_start_matches('\u{feff}').to_string())
        .collect();
    let find = |name: &str| names.iter().position(|h| h == name);
    let layout = if let Some(t) = find("t_s") {
        let column = |name: &str| {
            find(name).ok_or_else(|| VoteError::Header {
                file: file.to_string(),
                message: format!("the header has t_s but no column {name:?} (it has {names:?}); expected t_s,IS,LG,DS[,truth]"),
            })
        };
        Layout::Exohal {
            t,
            p: [column("IS")?, column("LG")?, column("DS")?],
            truth: find("truth"),
        }
    } else if let Some(frame) = find("frame") {
        let column = |name: &str| {
            find(name).ok_or_else(|| VoteError::Header {
                file: file.to_string(),
                message: format!("the header has frame but no column {name:?} (it has {names:?}); expected Zhang et al.'s frame,p_LG,p_US,p_DS,p_UR,p_DR,label"),
            })
        };
        Layout::Zhang {
            frame,
            p: [
                column("p_LG")?,
                column("p_US")?,
                column("p_DS")?,
                column("p_UR")?,
                column("p_DR")?,
            ],
            label: column("label")?,
        }
    } else {
        return Err(VoteError::Header {
            file: file.to_string(),
            message: format!(
                "the header names neither t_s,IS,LG,DS[,truth] nor Zhang et al.'s frame,p_LG,p_US,p_DS,p_UR,p_DR,label (it has {names:?})"
            ),
        });
    };
    if matches!(layout, Layout::Zhang { .. }) && !(frame_rate_hz.is_finite() && frame_rate_hz > 0.0)
    {
        return Err(VoteError::Settings(format!(
            "--frame-rate {frame_rate_hz}: expected a positive number of frames/s"
        )));
    }
    let mut frames = Vec::new();
    let mut record = csv::StringRecord::new();
    let mut origin_s: Option<f64> = None;
    let mut last_s = f64::NEG_INFINITY;
    while reader
        .read_record(&mut record)
        .map_err(|e| csv_error(file, e))?
    {
        let line = record.position().map_or(0, |p| p.line());
        if frames.len() == MAX_FRAMES {
            return Err(VoteError::Malformed {
                file: file.to_string(),
                line,
                column: "-".into(),
                message: format!("more than {MAX_FRAMES} frames: split the file"),
            });
        }
        let bad = |column: usize, message: String| VoteError::Malformed {
            file: file.to_string(),
            line,
            column: names.get(column).cloned().unwrap_or(column.to_string()),
            message,
        };
        let text = |column: usize| record.get(column).unwrap_or_default().trim();
        let number = |column: usize, what: &str| -> Result<f64, VoteError> {
            text(column)
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(column, format!("expected {what}, got {:?}", text(column))))
        };
        let probability = |column: usize| -> Result<f64, VoteError> {
            let p = number(column, "a probability in [0, 1]")?;
            if (0.0..=1.0).contains(&p) {
                Ok(p)
            } else {
                Err(bad(
                    column,
                    format!("expected a probability in [0, 1], got {p}"),
                ))
            }
        };
        let terrain = |column: usize, names: &[(&str, Terrain)]| -> Result<Terrain, VoteError> {
            let t = text(column);
            names
                .iter()
                .find(|(n, _)| *n == t)
                .map(|(_, terrain)| *terrain)
                .ok_or_else(|| {
                    let expected: Vec<&str> = names.iter().map(|(n, _)| *n).collect();
                    bad(
                        column,
                        format!("expected one of {}, got {t:?}", expected.join(", ")),
                    )
                })
        };
        let (t_s, t_column, probabilities, truth) = match &layout {
            Layout::Exohal { t, p, truth } => {
                let probabilities = [probability(p[0])?, probability(p[1])?, probability(p[2])?];
                let truth = match truth {
                    Some(c) if !text(*c).is_empty() => Some(terrain(
                        *c,
                        &[
                            ("IS", Terrain::InclineStairs),
                            ("LG", Terrain::LevelGround),
                            ("DS", Terrain::DeclineStairs),
                        ],
                    )?),
                    _ => None,
                };
                (
                    number(*t, "a finite number of seconds")?,
                    *t,
                    probabilities,
                    truth,
                )
            }
            Layout::Zhang { frame, p, label } => {
                let index = number(*frame, "a frame index")?;
                let five: Vec<f64> = p
                    .iter()
                    .map(|&c| probability(c))
                    .collect::<Result<_, _>>()?;
                let truth = terrain(
                    *label,
                    &[
                        ("US", Terrain::InclineStairs),
                        ("LG", Terrain::LevelGround),
                        ("UR", Terrain::LevelGround),
                        ("DR", Terrain::LevelGround),
                        ("DS", Terrain::DeclineStairs),
                    ],
                )?;
                let level = (five[0] + five[3] + five[4]).min(1.0);
                (
                    index / frame_rate_hz,
                    *frame,
                    [five[1], level, five[2]],
                    Some(truth),
                )
            }
        };
        if t_s <= last_s {
            return Err(bad(
                t_column,
                format!("the time {t_s} s is not after the previous row's {last_s} s"),
            ));
        }
        last_s = t_s;
        let origin = *origin_s.get_or_insert(t_s);
        if t_s - origin > MAX_SPAN_S {
            return Err(bad(
                t_column,
                format!(
                    "{} s after the first row, beyond {MAX_SPAN_S:e} s",
                    t_s - origin
                ),
            ));
        }
        frames.push(ScoreFrame {
            t_ns: ((t_s - origin) * 1e9).round() as u64,
            probabilities: probabilities.map(|p| p as f32),
            truth,
        });
    }
    Ok(Scores {
        origin_s: origin_s.unwrap_or(0.0),
        frames,
    })
}

/// One leg's step start.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepStart {
    /// The leg.
    pub leg: Leg,
    /// Time, ns from the first frame.
    pub t_ns: u64,
}

/// Step starts every `period_s`: the left leg's at `t0 + k·S`, the right
/// leg's at `t0 + (k + 1/2)·S`, k = 1, 2, … up to the last frame.
pub fn periodic_steps(frames: &[ScoreFrame], period_s: f64) -> Result<Vec<StepStart>, VoteError> {
    if !(period_s.is_finite() && period_s >= 0.05) {
        return Err(VoteError::Settings(format!(
            "--step-period {period_s}: expected at least 0.05 s"
        )));
    }
    let last_ns = frames.last().map_or(0, |f| f.t_ns);
    let count = last_ns as f64 * 1e-9 / period_s * 2.0;
    if count > MAX_STEPS as f64 {
        return Err(VoteError::Settings(format!(
            "the frames span {:.0} s: more than {MAX_STEPS} step starts every {period_s} s",
            last_ns as f64 * 1e-9
        )));
    }
    let mut steps = Vec::new();
    for (leg, offset) in [(Leg::Left, 0.0), (Leg::Right, 0.5)] {
        for k in 1.. {
            let t_ns = ((k as f64 + offset) * period_s * 1e9).round() as u64;
            if t_ns > last_ns {
                break;
            }
            steps.push(StepStart { leg, t_ns });
        }
    }
    steps.sort_by_key(|s| (s.t_ns, s.leg.index()));
    Ok(steps)
}

/// Step starts from a CSV of `leg,t_s` rows (`left` or `right`, seconds on
/// the score file's clock; a header row is skipped). `origin_s` is the
/// score file's first frame time, which its frames count from.
pub fn read_steps(
    input: impl Read,
    file: &str,
    origin_s: f64,
) -> Result<Vec<StepStart>, VoteError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(input);
    let mut steps = Vec::new();
    let mut record = csv::StringRecord::new();
    let mut first = true;
    while reader
        .read_record(&mut record)
        .map_err(|e| csv_error(file, e))?
    {
        let line = record.position().map_or(0, |p| p.line());
        if steps.len() == MAX_STEPS {
            return Err(VoteError::Malformed {
                file: file.to_string(),
                line,
                column: "-".into(),
                message: format!("more than {MAX_STEPS} step starts: split the file"),
            });
        }
        let leg_text = record.get(0).unwrap_or_default().trim();
        let t_text = record.get(1).unwrap_or_default().trim();
        if std::mem::take(&mut first) && leg_text == "leg" {
            continue;
        }
        let bad = |column: &str, message: String| VoteError::Malformed {
            file: file.to_string(),
            line,
            column: column.to_string(),
            message,
        };
        let leg = match leg_text {
            "left" => Leg::Left,
            "right" => Leg::Right,
            _ => {
                return Err(bad(
                    "leg",
                    format!("expected left or right, got {leg_text:?}"),
                ));
            }
        };
        let t_s = t_text
            .parse::<f64>()
            .ok()
            .filter(|t| t.is_finite() && (0.0..=MAX_SPAN_S).contains(&(t - origin_s)))
            .ok_or_else(|| {
                bad(
                    "t_s",
                    format!("expected a time in seconds at or after the first frame's ({origin_s} s), got {t_text:?}"),
                )
            })?;
        steps.push(StepStart {
            leg,
            t_ns: ((t_s - origin_s) * 1e9).round() as u64,
        });
    }
    steps.sort_by_key(|s| (s.t_ns, s.leg.index()));
    Ok(steps)
}

/// The settings `exohal vote` takes with `--set`: `assist.decision` and
/// `[vote]` (its `staleness_ms`, `initial`, `filter.*`), as profiles spell
/// them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VoteSettings {
    assist: AssistPart,
    /// The vote's and the filter's settings.
    pub vote: VoteConfig,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct AssistPart {
    decision: DecisionRule,
}

impl VoteSettings {
    /// The defaults with `overrides` (`key=value`) applied and checked.
    pub fn with_overrides(overrides: &[String]) -> Result<Self, VoteError> {
        let mut table = toml::Table::new();
        exohal_hal::profile::apply_overrides(&mut table, overrides)
            .map_err(|e| VoteError::Settings(e.to_string()))?;
        let settings: VoteSettings = table.try_into().map_err(|e: toml::de::Error| {
            VoteError::Settings(format!(
                "--set: {} (exohal vote takes assist.decision and vote.*)",
                e.message()
            ))
        })?;
        settings
            .vote
            .validate("vote")
            .map_err(|e| VoteError::Settings(e.to_string()))?;
        Ok(settings)
    }

    /// A rule's settings.
    pub fn with_rule(rule: DecisionRule) -> Self {
        Self {
            assist: AssistPart { decision: rule },
            ..Self::default()
        }
    }

    /// The rule in force.
    pub fn rule(&self) -> DecisionRule {
        self.assist.decision
    }
}

/// One decision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoteDecision {
    /// The leg.
    pub leg: Leg,
    /// The step start, s from the first frame (on the file's clock: plus
    /// its first frame's time).
    pub t_s: f64,
    /// What the rule in force decided.
    pub decided: Terrain,
    /// What the paper's vote decided on the same frames.
    #[serde(skip)]
    pub paper: Terrain,
    /// The truth of the last frame at or before it.
    #[serde(skip)]
    pub truth: Option<Terrain>,
}

/// Runs the decision stage: one decider per leg, every frame handed to
/// both in order, each asked at its leg's step starts.
pub fn decide(
    frames: &[ScoreFrame],
    steps: &[StepStart],
    settings: &VoteSettings,
    origin_s: f64,
) -> Result<Vec<VoteDecision>, VoteError> {
    let new = || {
        TerrainDecider::new(settings.rule(), settings.vote)
            .map_err(|e| VoteError::Settings(e.to_string()))
    };
    let mut legs = [new()?, new()?];
    let mut next = 0;
    let mut truth = None;
    let mut decisions = Vec::with_capacity(steps.len());
    for step in steps {
        while let Some(frame) = frames.get(next).filter(|f| f.t_ns <= step.t_ns) {
            let c = frame.classification();
            for leg in &mut legs {
                // A rejected frame (a stale or out-of-range one) changes
                // nothing, as in the controller.
                let _ = leg.push(&c, frame.t_ns);
            }
            truth = frame.truth;
            next += 1;
        }
        let StepDecision { terrain, paper, .. } = legs[step.leg.index()].decide();
        decisions.push(VoteDecision {
            leg: step.leg,
            t_s: origin_s + step.t_ns as f64 * 1e-9,
            decided: terrain,
            paper: paper.terrain,
            truth,
        });
    }
    Ok(decisions)
}

/// Decisions scored against the truth (the module doc).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VoteScore {
    /// Decisions with a truth (scored).
    pub scored: u64,
    /// Per-class precision, Eq. (11); None for a class never decided.
    pub precision: BTreeMap<&'static str, Option<f64>>,
    /// Share of steady decisions that were right.
    pub steady_accuracy: Option<f64>,
    /// Steady decisions.
    pub steady: u64,
    /// Share of transition decisions that were right.
    pub transition_accuracy: Option<f64>,
    /// Transition decisions.
    pub transitions: u64,
    /// `confusion[truth][decided]`, classes in IS, LG, DS order.
    pub confusion: [[u64; 3]; 3],
}

/// Scores `decided` (a choice of each decision's class: the rule's, the
/// paper's) over `decisions`; None when no decision has a truth.
pub fn score(
    decisions: &[VoteDecision],
    decided: impl Fn(&VoteDecision) -> Terrain,
) -> Option<VoteScore> {
    let mut confusion = [[0u64; 3]; 3];
    let (mut steady, mut steady_right, mut transitions, mut transitions_right) = (0, 0, 0, 0);
    let mut previous: [Option<Terrain>; 2] = [None; 2];
    for d in decisions {
        let Some(truth) = d.truth else { continue };
        let right = decided(d) == truth;
        confusion[truth.index()][decided(d).index()] += 1;
        match previous[d.leg.index()].replace(truth) {
            Some(before) if before != truth => {
                transitions += 1;
                transitions_right += u64::from(right);
            }
            Some(_) => {
                steady += 1;
                steady_right += u64::from(right);
            }
            None => {}
        }
    }
    let total: u64 = confusion.iter().flatten().sum();
    if total == 0 {
        return None;
    }
    let share = |right: u64, of: u64| (of > 0).then(|| right as f64 / of as f64);
    let precision =
        exohal_hal::run::report::by_class(exohal_core::confusion::precision(&confusion));
    Some(VoteScore {
        scored: total,
        precision,
        steady_accuracy: share(steady_right, steady),
        steady,
        transition_accuracy: share(transitions_right, transitions),
        transitions,
        confusion,
    })
}

/// What `exohal vote --json` writes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VoteReport {
    /// The rule in force.
    pub rule: &'static str,
    /// Its decisions, in time order.
    pub decisions: Vec<VoteDecision>,
    /// Its score, where the frames have truth.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub score: Option<VoteScore>,
    /// The paper's vote's score on the same frames and step starts, where
    /// another rule was in force.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper_vote: Option<VoteScore>,
}

impl VoteReport {
    /// The report of `decisions` under `rule`.
    pub fn new(rule: DecisionRule, decisions: Vec<VoteDecision>) -> Self {
        let score = score(&decisions, |d| d.decided);
        let paper_vote = (rule != DecisionRule::Paper)
            .then(|| self::score(&decisions, |d| d.paper))
            .flatten();
        Self {
            rule: rule.name(),
            decisions,
            score,
            paper_vote,
        }
    }

    /// What `exohal vote` prints.
    pub fn render(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let per_leg = |leg: Leg| self.decisions.iter().filter(|d| d.leg == leg).count();
        let _ = writeln!(
            s,
            "exohal vote: {} decisions (left {}, right {}), decided by {}",
            self.decisions.len(),
            per_leg(Leg::Left),
            per_leg(Leg::Right),
            self.rule
        );
        match &self.score {
            None => {
                let _ = writeln!(s, "no truth in the file: decisions not scored");
            }
            Some(score) => {
                render_score(&mut s, self.rule, score);
                if let Some(paper) = &self.paper_vote {
                    render_score(&mut s, "paper (Eq. 10), same frames", paper);
                }
            }
        }
        s
    }
}

fn render_score(s: &mut String, name: &str, score: &VoteScore) {
    use exohal_hal::run::report::percent;
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "{name}: steady {} of {}, transitions {} of {}; per-class precision IS {}, LG {}, DS {}",
        percent(score.steady_accuracy),
        score.steady,
        percent(score.transition_accuracy),
        score.transitions,
        percent(score.precision["IS"]),
        percent(score.precision["LG"]),
        percent(score.precision["DS"]),
    );
    exohal_core::confusion::render(s, &score.confusion, "decided", "    ");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Vec<ScoreFrame>, VoteError> {
        read_scores(text.as_bytes(), "scores.csv", ZHANG2019_FRAME_RATE_HZ).map(|s| s.frames)
    }

    #[test]
    fn both_layouts_read_and_bad_values_name_line_and_column() {
        let frames =
            read("t_s,IS,LG,DS,truth,extra\n10.0,0.1,0.8,0.1,LG,x\n10.5,0.7,0.2,0.1,IS,y\n")
                .unwrap();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].t_ns, 500_000_000);
        assert_eq!(frames[1].truth, Some(Terrain::InclineStairs));
        assert_eq!(frames[1].classification().terrain, Terrain::InclineStairs);

        let frames = read("frame,p_LG,p_US,p_DS,p_UR,p_DR,label\n0,0.1,0.6,0.1,0.1,0.1,US\n31,0.2,0.1,0.1,0.3,0.3,DR\n").unwrap();
        assert_eq!(frames[1].t_ns, 2_000_000_000);
        assert!((frames[1].probabilities[1] - 0.8).abs() < 1e-6);
        assert_eq!(frames[0].truth, Some(Terrain::InclineStairs));
        assert_eq!(frames[1].truth, Some(Terrain::LevelGround));

        for (text, expected) in [
            (
                "t_s,IS,LG,DS\n0,0.1,0.8,x\n",
                "scores.csv: line 2, column DS: expected a probability",
            ),
            (
                "t_s,IS,LG,DS\n0,0.1,1.8,0.1\n",
                "line 2, column LG: expected a probability in [0, 1], got 1.8",
            ),
            (
                "t_s,IS,LG,DS\n1,0.1,0.8,0.1\n1,0.1,0.8,0.1\n",
                "line 3, column t_s: the time 1 s is not after",
            ),
            (
                "t_s,IS,LG,DS,truth\n1,0.1,0.8,0.1,XX\n",
                "line 2, column truth: expected one of IS, LG, DS",
            ),
            (
                "t_s,IS,LG,DS\n1,0.1\n",
                "line 2, column -: the row has 2 fields",
            ),
            (
                "t_s,IS,LG\n",
                "line 1: the header has t_s but no column \"DS\"",
            ),
            ("a,b\n", "the header names neither"),
        ] {
            let e = read(text).unwrap_err().to_string();
            assert!(e.contains(expected), "{text:?}: {e}");
        }
    }

    #[test]
    fn periodic_steps_alternate_legs_half_a_period_apart() {
        let frames: Vec<ScoreFrame> = (0..=40)
            .map(|i| ScoreFrame {
                t_ns: i * 100_000_000,
                probabilities: [0.0, 1.0, 0.0],
                truth: None,
            })
            .collect();
        let steps = periodic_steps(&frames, 1.0).unwrap();
        let t: Vec<(Leg, u64)> = steps
            .iter()
            .map(|s| (s.leg, s.t_ns / 100_000_000))
            .collect();
        assert_eq!(
            t,
            [
                (Leg::Left, 10),
                (Leg::Right, 15),
                (Leg::Left, 20),
                (Leg::Right, 25),
                (Leg::Left, 30),
                (Leg::Right, 35),
                (Leg::Left, 40)
            ]
        );
        assert!(periodic_steps(&frames, 0.0).is_err());
        let far = [ScoreFrame {
            t_ns: 1_000_000_000_000_000,
            probabilities: [0.0, 1.0, 0.0],
            truth: None,
        }];
        let e = periodic_steps(&far, 1.0).unwrap_err().to_string();
        assert!(e.contains("more than 2000000 step starts"), "{e}");
    }

    #[test]
    fn settings_take_the_rule_and_refuse_unknown_keys() {
        let s = VoteSettings::with_overrides(&["assist.decision=\"paper\"".into()]).unwrap();
        assert_eq!(s.rule(), DecisionRule::Paper);
        assert_eq!(
            VoteSettings::with_overrides(&[]).unwrap().rule(),
            DecisionRule::Filter
        );
        let e =
            VoteSettings::with_overrides(&["vote.filter.likelihood_floor=2".into()]).unwrap_err();
        assert!(
            e.to_string().contains("vote.filter.likelihood_floor"),
            "{e}"
        );
        let e = VoteSettings::with_overrides(&["assist.gains.IS=1".into()]).unwrap_err();
        assert!(e.to_string().contains("gains"), "{e}");
    }
}
