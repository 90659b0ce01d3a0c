//! The correlated error model: a simulated classifier that errs in time as
//! a real network does, not frame by frame.
//!
//! A network's errors come in runs and gather where the terrain changes;
//! a vote over a step outvotes independent per-frame errors but not those.
//! This model has four parts, each with parameters fitted from real
//! per-frame outputs (`exohal vote --fit-stub`, docs/classifier-errors.md):
//!
//! 1. **Error runs.** While the terrain is steady, runs of one wrong class
//!    start at `onset_per_s[truth]` per second and last an exponential
//!    time of mean `run_mean_s`. The model is in continuous time: a run
//!    shows on the frames that fall inside it, so the same parameters hold
//!    at any frame rate (a run shorter than a frame interval may fall
//!    between two frames and not show at all, as a real network's do). The
//!    wrong class of a steady run is drawn from `wrong_class[truth]`.
//! 2. **Changes of terrain.** Each change switches the network's answer
//!    `switch_delay_mean_s` late on average, with a spread of
//!    `switch_delay_sd_s` from change to change, except at a share
//!    `slow_switch_share` of changes, where it is uniform from
//!    `slow_switch_min_s` to `slow_switch_max_s`: until then the outgoing terrain lingers
//!    (or, for a negative delay, the incoming one shows early). Around that switch runs of the other side's terrain start at
//!    an extra `early_onset_per_s` before it and `late_onset_per_s` after
//!    it, fading exponentially with the time from it (`early_fade_s`,
//!    `late_fade_s`).
//! 3. **Confidences.** A right answer's confidence is drawn from one beta
//!    distribution on [1/3, 1], a wrong answer's from another, each given
//!    by its mean and standard deviation. Of what the top class leaves, a
//!    wrong answer gives the true class `truth_share_when_wrong`.
//! 4. **An error level per run.** All onset rates are multiplied by a
//!    level drawn once per seed, log-normal with mean 1 and log standard
//!    deviation `level_log_sd`, as error levels differ between subjects.
//!
//! The model reads when the frame's truth changed and will change
//! ([`exohal_core::Frame::truth_changes`]), which only the simulated camera
//! knows; a frame without it is classified by the steady runs alone.

use exohal_core::{Classification, DeviceError, ErrorKind, Terrain, TimeNs, TruthChanges};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Beta, Distribution, Exp1, StandardNormal};
use serde::{Deserialize, Serialize};

/// A distribution's mean and standard deviation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeanSd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub sd: f64,
}

/// Parameters of the correlated model (`[classifier.correlated]`), see the
/// module doc. The defaults are `exohal vote --fit-stub` on the development
/// data (`tests/data/terrain-scores-zhang2019`, 30 sequences, 23,117
/// frames), rounded to 3 significant digits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorrelatedConfig {
    /// Runs of a wrong class starting per second of steady terrain, by true
    /// class (IS, LG, DS).
    pub onset_per_s: [f64; 3],
    /// `wrong_class[truth][shown]`: which class a steady run shows; rows IS,
    /// LG, DS, each summing to 1 off the diagonal, 0 on it.
    pub wrong_class: [[f64; 3]; 3],
    /// Mean duration of a run, s (exponential).
    pub run_mean_s: f64,
    /// Mean delay of the network's switch after a change of terrain, s
    /// (negative: it switches early).
    pub switch_delay_mean_s: f64,
    /// Standard deviation of that delay from change to change, s.
    pub switch_delay_sd_s: f64,
    /// The share of changes at which the network switches slowly: their
    /// delay is uniform from `slow_switch_min_s` to `slow_switch_max_s`
    /// instead.
    pub slow_switch_share: f64,
    /// The shortest delay of a slow switch, s.
    pub slow_switch_min_s: f64,
    /// The longest delay of a slow switch, s (at least `slow_switch_min_s`).
    pub slow_switch_max_s: f64,
    /// Runs of the incoming terrain starting per second just before the
    /// switch.
    pub early_onset_per_s: f64,
    /// Time over which that rate fades, going back from the switch, s.
    pub early_fade_s: f64,
    /// Runs of the outgoing terrain starting per second just after the
    /// switch.
    pub late_onset_per_s: f64,
    /// Time over which that rate fades after the switch, s.
    pub late_fade_s: f64,
    /// Confidence of a right answer, on [1/3, 1].
    pub confidence_right: MeanSd,
    /// Confidence of a wrong answer, on [1/3, 1].
    pub confidence_wrong: MeanSd,
    /// The true class's share of what a wrong answer's top class leaves.
    pub truth_share_when_wrong: f64,
    /// Log standard deviation of the error level from run to run (seed).
    pub level_log_sd: f64,
}

impl Default for CorrelatedConfig {
    fn default() -> Self {
        Self {
            onset_per_s: [2.12, 0.342, 1.99],
            wrong_class: [
                [0.0, 0.927, 0.0732],
                [0.375, 0.0, 0.625],
                [0.0292, 0.971, 0.0],
            ],
            run_mean_s: 0.0487,
            switch_delay_mean_s: -0.0214,
            switch_delay_sd_s: 0.0138,
            slow_switch_share: 0.0789,
            slow_switch_min_s: 0.35,
            slow_switch_max_s: 1.26,
            early_onset_per_s: 1.57,
            early_fade_s: 0.409,
            late_onset_per_s: 0.0101,
            late_fade_s: 0.826,
            confidence_right: MeanSd {
                mean: 0.949,
                sd: 0.0898,
            },
            confidence_wrong: MeanSd {
                mean: 0.763,
                sd: 0.172,
            },
            truth_share_when_wrong: 0.784,
            level_log_sd: 0.561,
        }
    }
}

/// Why a [`CorrelatedConfig`] was refused: the key (under
/// `[classifier.correlated]`), what it takes and what it held.
#[derive(Clone, Debug, PartialEq)]
pub struct BadParameter {
    /// The dotted key, `onset_per_s.1`.
    pub key: String,
    /// What it takes.
    pub expected: String,
    /// What it held.
    pub found: String,
}

/// How far a row of `wrong_class` may sum from 1 (3 significant digits
/// each, as the fit prints them).
pub const ROW_SUM_TOLERANCE: f64 = 2e-3;

/// Largest onset rate accepted, per second: a run every frame at 100 fps.
pub const MAX_ONSET_PER_S: f64 = 100.0;
/// Longest run, switch delay or fade accepted, s.
pub const MAX_DURATION_S: f64 = 10.0;

impl CorrelatedConfig {
    /// Checks every parameter; the first bad one is named.
    pub fn validate(&self) -> Result<(), BadParameter> {
        let bad = |key: String, expected: &str, found: String| BadParameter {
            key,
            expected: expected.into(),
            found,
        };
        let in_range = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(bad(
                    key.into(),
                    &format!("a number in [{lo}, {hi}]"),
                    // Debug: 1e308 as such, not its 309 digits.
                    format!("{v:?}"),
                ))
            }
        };
        for (i, &rate) in self.onset_per_s.iter().enumerate() {
            in_range(&format!("onset_per_s.{i}"), rate, 0.0, MAX_ONSET_PER_S)?;
        }
        for (i, row) in self.wrong_class.iter().enumerate() {
            let sum: f64 = row.iter().sum();
            let valid = row.iter().all(|p| p.is_finite() && (0.0..=1.0).contains(p))
                && row[i] == 0.0
                && (sum - 1.0).abs() <= ROW_SUM_TOLERANCE;
            if !valid {
                return Err(bad(
                    format!("wrong_class.{i}"),
                    &format!(
                        "probabilities in [0, 1] summing to 1, 0 for {} itself",
                        Terrain::ALL[i]
                    ),
                    format!("{row:?}"),
                ));
            }
        }
        in_range("run_mean_s", self.run_mean_s, 1e-3, MAX_DURATION_S)?;
        in_range(
            "switch_delay_mean_s",
            self.switch_delay_mean_s,
            -MAX_DURATION_S,
            MAX_DURATION_S,
        )?;
        in_range(
            "switch_delay_sd_s",
            self.switch_delay_sd_s,
            0.0,
            MAX_DURATION_S,
        )?;
        in_range("slow_switch_share", self.slow_switch_share, 0.0, 1.0)?;
        in_range(
            "slow_switch_min_s",
            self.slow_switch_min_s,
            0.0,
            MAX_DURATION_S,
        )?;
        in_range(
            "slow_switch_max_s",
            self.slow_switch_max_s,
            self.slow_switch_min_s,
            MAX_DURATION_S,
        )?;
        in_range(
            "early_onset_per_s",
            self.early_onset_per_s,
            0.0,
            MAX_ONSET_PER_S,
        )?;
        in_range("early_fade_s", self.early_fade_s, 1e-3, MAX_DURATION_S)?;
        in_range(
            "late_onset_per_s",
            self.late_onset_per_s,
            0.0,
            MAX_ONSET_PER_S,
        )?;
        in_range("late_fade_s", self.late_fade_s, 1e-3, MAX_DURATION_S)?;
        for (key, c) in [
            ("confidence_right", self.confidence_right),
            ("confidence_wrong", self.confidence_wrong),
        ] {
            in_range(&format!("{key}.mean"), c.mean, 0.34, 0.999)?;
            // A beta distribution's variance is below mean·(1 - mean) on
            // [0, 1]; on [1/3, 1] that bounds the standard deviation.
            let x = (c.mean - 1.0 / 3.0) * 1.5;
            let largest = (x * (1.0 - x)).sqrt() / 1.5;
            if !(c.sd.is_finite() && c.sd > 0.0 && c.sd < largest) {
                return Err(bad(
                    format!("{key}.sd"),
                    &format!(
                        "a number in (0, {largest:.4}) (a beta distribution on [1/3, 1] of mean {})",
                        c.mean
                    ),
                    format!("{:?}", c.sd),
                ));
            }
        }
        in_range(
            "truth_share_when_wrong",
            self.truth_share_when_wrong,
            0.0,
            1.0,
        )?;
        in_range("level_log_sd", self.level_log_sd, 0.0, 2.0)?;
        Ok(())
    }
}

/// A beta distribution on [1/3, 1] of a given mean and standard deviation.
#[derive(Clone, Copy, Debug)]
struct ConfidenceDraw(Beta<f64>);

impl ConfidenceDraw {
    fn new(c: MeanSd) -> Option<Self> {
        let (mean, sd) = ((c.mean - 1.0 / 3.0) * 1.5, c.sd * 1.5);
        let n = mean * (1.0 - mean) / (sd * sd) - 1.0;
        Beta::new(mean * n, (1.0 - mean) * n).ok().map(Self)
    }

    fn sample(&self, rng: &mut StdRng) -> f64 {
        1.0 / 3.0 + self.0.sample(rng) * 2.0 / 3.0
    }
}

/// The chance that a run starts on a frame `interval_s` after the last
/// one, while runs of mean `run_mean_s` start at `rate_per_s`: a run that
/// starts in the interval shows on the frame only if it lasts until it,
/// so the chance is 1 - exp(-rate · run_mean · (1 - exp(-interval /
/// run_mean))). In [0, 1] for any rate, mean and interval (non-finite or
/// negative ones give 0).
pub fn show_chance(rate_per_s: f64, run_mean_s: f64, interval_s: f64) -> f64 {
    if !(rate_per_s > 0.0 && run_mean_s > 0.0 && interval_s > 0.0) {
        return 0.0;
    }
    let covering = rate_per_s * run_mean_s * (1.0 - (-interval_s / run_mean_s).exp());
    let p = 1.0 - (-covering).exp();
    if p.is_finite() {
        p.clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// A run of one wrong class in progress.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Run {
    shown: Terrain,
    until_s: f64,
}

/// How many changes' switch delays are remembered (a frame needs the last
/// change's and the next one's).
const DELAYS_KEPT: usize = 4;

/// The correlated model's state over a run: see the module doc.
#[derive(Clone, Debug)]
pub struct CorrelatedErrors {
    config: CorrelatedConfig,
    rng: StdRng,
    confidence_right: ConfidenceDraw,
    confidence_wrong: ConfidenceDraw,
    /// The run's error level (multiplies every onset rate).
    level: f64,
    run: Option<Run>,
    last_s: Option<f64>,
    /// (change index, its switch delay, s), newest last.
    delays: [Option<(u32, f64)>; DELAYS_KEPT],
}

/// An answer: the class shown and its confidence, before the probabilities
/// are spread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Answer {
    /// The class shown.
    pub shown: Terrain,
    /// Its confidence.
    pub confidence: f64,
}

impl CorrelatedErrors {
    /// The model with `config`, validated, answering from `seed`.
    pub fn new(config: CorrelatedConfig, seed: u64) -> Result<Self, DeviceError> {
        config.validate().map_err(|e| {
            DeviceError::new(
                ErrorKind::Config,
                format!(
                    "classifier.correlated.{}: expected {}, got {}",
                    e.key, e.expected, e.found
                ),
            )
        })?;
        let draw = |key, c| {
            ConfidenceDraw::new(c).ok_or_else(|| {
                DeviceError::new(
                    ErrorKind::Config,
                    format!("classifier.correlated.{key}: no beta distribution has {c:?}"),
                )
            })
        };
        let confidence_right = draw("confidence_right", config.confidence_right)?;
        let confidence_wrong = draw("confidence_wrong", config.confidence_wrong)?;
        let mut rng = StdRng::seed_from_u64(seed);
        let z: f64 = StandardNormal.sample(&mut rng);
        let sd = config.level_log_sd;
        let level = (sd * z - sd * sd / 2.0).exp();
        Ok(Self {
            config,
            rng,
            confidence_right,
            confidence_wrong,
            level,
            run: None,
            last_s: None,
            delays: [None; DELAYS_KEPT],
        })
    }

    /// The error level this seed drew.
    pub fn level(&self) -> f64 {
        self.level
    }

    /// The switch delay of change `index`, s, drawn the first time it is
    /// asked for.
    fn delay_s(&mut self, index: u32) -> f64 {
        if let Some((_, d)) = self.delays.iter().flatten().find(|(i, _)| *i == index) {
            return *d;
        }
        let c = &self.config;
        let d = if self.rng.random::<f64>() < c.slow_switch_share {
            let width = c.slow_switch_max_s - c.slow_switch_min_s;
            c.slow_switch_min_s + width * self.rng.random::<f64>()
        } else {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            c.switch_delay_mean_s + c.switch_delay_sd_s * z
        }
        .clamp(-MAX_DURATION_S, MAX_DURATION_S);
        self.delays.rotate_left(1);
        self.delays[DELAYS_KEPT - 1] = Some((index, d));
        d
    }

    /// The answer for a frame at `t_ns` of true class `truth`, with the
    /// changes of truth around it when the source knows them.
    pub fn answer(
        &mut self,
        t_ns: TimeNs,
        truth: Terrain,
        changes: Option<&TruthChanges>,
    ) -> Answer {
        let t_s = t_ns as f64 * 1e-9;
        let since_last_s = self.last_s.map(|last| (t_s - last).max(0.0));
        self.last_s = Some(t_s);
        // The switches of the last change and the next: when the network
        // turns from the outgoing terrain to the incoming one.
        let previous = changes
            .and_then(|c| c.previous)
            .map(|p| (p, p.t_ns as f64 * 1e-9));
        let next = changes
            .and_then(|c| c.next)
            .map(|n| (n, n.t_ns as f64 * 1e-9));
        let previous = previous.map(|(p, at)| (p, at + self.delay_s(p.index)));
        let next = next.map(|(n, at)| (n, at + self.delay_s(n.index)));
        let c = &self.config;
        let lingering = previous.filter(|&(_, switch)| t_s < switch);
        let early = next.filter(|&(_, switch)| t_s >= switch);
        let forced = match (lingering, early) {
            (Some((p, _)), _) => Some(p.from),
            (None, Some((n, _))) => Some(n.to),
            _ => None,
        };
        let shown = match forced {
            Some(shown) => {
                self.run = None;
                shown
            }
            None => {
                if self
                    .run
                    .is_some_and(|r| r.until_s <= t_s || r.shown == truth)
                {
                    self.run = None;
                }
                match self.run {
                    Some(run) => run.shown,
                    None => {
                        // Rates of the three kinds of run now.
                        let steady = c.onset_per_s[truth.index()];
                        let late = previous.map_or(0.0, |(_, switch)| {
                            c.late_onset_per_s * (-(t_s - switch) / c.late_fade_s).exp()
                        });
                        let early = next.map_or(0.0, |(_, switch)| {
                            c.early_onset_per_s * (-(switch - t_s) / c.early_fade_s).exp()
                        });
                        let total = self.level * (steady + late + early);
                        if self.starts_run(total, since_last_s) {
                            let pick = self.rng.random::<f64>() * (steady + late + early);
                            let shown = match (previous, next) {
                                (Some((p, _)), _) if pick < late && p.from != truth => p.from,
                                (_, Some((n, _)))
                                    if pick >= late && pick < late + early && n.to != truth =>
                                {
                                    n.to
                                }
                                _ => self.steady_wrong_class(truth),
                            };
                            let d = self.config.run_mean_s * self.rng.sample::<f64, _>(Exp1);
                            self.run = Some(Run {
                                shown,
                                until_s: t_s + d,
                            });
                            shown
                        } else {
                            truth
                        }
                    }
                }
            }
        };
        let confidence = if shown == truth {
            self.confidence_right.sample(&mut self.rng)
        } else {
            self.confidence_wrong.sample(&mut self.rng)
        };
        Answer { shown, confidence }
    }

    /// Whether a run shows on this frame, `total` runs per second starting,
    /// `since_last_s` after the last frame ([`show_chance`]).
    fn starts_run(&mut self, total_per_s: f64, since_last_s: Option<f64>) -> bool {
        // The first frame: as if the camera had been running.
        let interval = since_last_s.unwrap_or(1.0 / 30.0);
        let p = show_chance(total_per_s, self.config.run_mean_s, interval);
        self.rng.random::<f64>() < p
    }

    fn steady_wrong_class(&mut self, truth: Terrain) -> Terrain {
        let row = self.config.wrong_class[truth.index()];
        let draw: f64 = self.rng.random();
        let mut cumulative = 0.0;
        for (i, p) in row.iter().enumerate() {
            cumulative += p;
            if draw < cumulative && i != truth.index() {
                return Terrain::ALL[i];
            }
        }
        // Rounding: the last class other than the truth.
        Terrain::ALL
            .into_iter()
            .rev()
            .find(|&t| t != truth)
            .unwrap_or(Terrain::LevelGround)
    }

    /// The classification of an [`Answer`]: the shown class at its
    /// confidence, the rest shared (a wrong answer gives the true class
    /// `truth_share_when_wrong` of it, as far as both others stay below
    /// the shown class).
    pub fn classification(&self, t_ns: TimeNs, truth: Terrain, a: Answer) -> Classification {
        let top = a.confidence.clamp(0.34, 1.0);
        let rest = 1.0 - top;
        let mut probabilities = [0.0f64; 3];
        probabilities[a.shown.index()] = top;
        if a.shown == truth {
            for (i, p) in probabilities.iter_mut().enumerate() {
                if i != a.shown.index() {
                    *p = rest / 2.0;
                }
            }
        } else {
            // Neither of the others may reach the top class: each stays
            // below 0.99 of it (possible, since top >= 0.34 > rest / 2).
            let below = top * 0.99;
            let to_truth =
                (rest * self.config.truth_share_when_wrong).clamp((rest - below).max(0.0), below);
            probabilities[truth.index()] = to_truth;
            let third = Terrain::ALL
                .into_iter()
                .find(|&t| t != truth && t != a.shown)
                .map_or(0, Terrain::index);
            probabilities[third] = (rest - to_truth).max(0.0);
        }
        Classification {
            t_ns,
            terrain: a.shown,
            confidence: top as f32,
            probabilities: probabilities.map(|p| p as f32),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME_NS: u64 = 33_333_333;

    /// Answers over `seconds` of frames at 30 fps on a path that changes
    /// every `period_s` (LG, IS, LG, DS, ...), annotated as the simulated
    /// camera does.
    fn answers(
        model: &mut CorrelatedErrors,
        seconds: f64,
        period_s: f64,
    ) -> Vec<(Terrain, Answer)> {
        let order = [
            Terrain::LevelGround,
            Terrain::InclineStairs,
            Terrain::LevelGround,
            Terrain::DeclineStairs,
        ];
        let period_ns = (period_s * 1e9) as u64;
        let frames = (seconds * 30.0) as u64;
        (0..frames)
            .map(|k| {
                let t_ns = k * FRAME_NS;
                let (truth, changes) = exohal_testkit::cyclic_truth(&order, period_ns, t_ns);
                (truth, model.answer(t_ns, truth, Some(&changes)))
            })
            .collect()
    }

    #[test]
    fn the_same_seed_gives_the_same_answers_and_another_seed_others() {
        let run = |seed| {
            let mut m = CorrelatedErrors::new(CorrelatedConfig::default(), seed).unwrap();
            answers(&mut m, 120.0, 10.0)
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn errors_come_in_runs_of_one_class_and_gather_at_changes() {
        let config = CorrelatedConfig {
            level_log_sd: 0.0,
            ..Default::default()
        };
        let mut m = CorrelatedErrors::new(config, 3).unwrap();
        let out = answers(&mut m, 4000.0, 20.0);
        let wrong: Vec<bool> = out.iter().map(|(t, a)| a.shown != *t).collect();
        let rate = wrong.iter().filter(|&&w| w).count() as f64 / wrong.len() as f64;
        let after_wrong = wrong.windows(2).filter(|w| w[0]).count() as f64;
        let wrong_after_wrong =
            wrong.windows(2).filter(|w| w[0] && w[1]).count() as f64 / after_wrong;
        // Independent errors would give P(wrong | wrong) = P(wrong).
        assert!(
            wrong_after_wrong > 5.0 * rate,
            "{wrong_after_wrong} vs {rate}"
        );
        // Frames within 0.5 s of a change err far more often than the rest.
        let near = |k: usize| {
            let t = k as f64 / 30.0;
            let phase = t % 20.0;
            phase.min(20.0 - phase) < 0.5
        };
        let share = |keep: &dyn Fn(usize) -> bool| {
            let (mut w, mut n) = (0.0, 0.0);
            for (_, &e) in wrong.iter().enumerate().filter(|(k, _)| keep(*k)) {
                w += f64::from(u8::from(e));
                n += 1.0;
            }
            w / n
        };
        let (at_changes, elsewhere) = (share(&near), share(&|k| !near(k)));
        assert!(at_changes > 2.0 * elsewhere, "{at_changes} vs {elsewhere}");
    }

    #[test]
    fn the_level_varies_from_seed_to_seed_with_mean_one() {
        let levels: Vec<f64> = (0..2000)
            .map(|seed| {
                CorrelatedErrors::new(CorrelatedConfig::default(), seed)
                    .unwrap()
                    .level()
            })
            .collect();
        let mean = levels.iter().sum::<f64>() / levels.len() as f64;
        let logs: Vec<f64> = levels.iter().map(|l| l.ln()).collect();
        let log_mean = logs.iter().sum::<f64>() / logs.len() as f64;
        let log_sd =
            (logs.iter().map(|l| (l - log_mean).powi(2)).sum::<f64>() / logs.len() as f64).sqrt();
        assert!((mean - 1.0).abs() < 0.05, "{mean}");
        let want = CorrelatedConfig::default().level_log_sd;
        assert!((log_sd - want).abs() < 0.03, "{log_sd} vs {want}");
    }

    #[test]
    fn bad_parameters_are_refused_naming_the_key() {
        let cases: Vec<(CorrelatedConfig, &str)> = vec![
            (
                CorrelatedConfig {
                    onset_per_s: [1.0, -0.1, 1.0],
                    ..Default::default()
                },
                "onset_per_s.1",
            ),
            (
                CorrelatedConfig {
                    wrong_class: [[0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.5, 0.5, 0.0]],
                    ..Default::default()
                },
                "wrong_class.0",
            ),
            (
                CorrelatedConfig {
                    run_mean_s: f64::NAN,
                    ..Default::default()
                },
                "run_mean_s",
            ),
            (
                CorrelatedConfig {
                    confidence_wrong: MeanSd { mean: 0.7, sd: 0.4 },
                    ..Default::default()
                },
                "confidence_wrong.sd",
            ),
            (
                CorrelatedConfig {
                    slow_switch_share: 1.5,
                    ..Default::default()
                },
                "slow_switch_share",
            ),
        ];
        for (config, key) in cases {
            assert_eq!(config.validate().unwrap_err().key, key);
            let e = CorrelatedErrors::new(config, 0).unwrap_err();
            assert!(
                e.message.contains(&format!("classifier.correlated.{key}:")),
                "{e}"
            );
        }
    }
}
