//! # exohal-stub
//!
//! Classifiers that need no model, for running the whole controller in
//! simulation and in tests:
//!
//! * [`ConfusionClassifier`] reads the true terrain a frame carries
//!   ([`Frame::truth`]) and errs as a model says, from a seed: `model =
//!   "correlated"` ([`correlated`], what the shipped profiles use) errs in
//!   runs in time and around changes of terrain as a real network does,
//!   with parameters fitted from real outputs; `model = "independent"` (the
//!   default, so that profiles and recordings from before the correlated
//!   model read as they did) draws each frame from a confusion matrix.
//! * [`ConstantClassifier`] always answers the same class.
//!
//! Neither reads pixels.

pub mod correlated;

pub use correlated::{CorrelatedConfig, CorrelatedErrors, MeanSd};
use exohal_core::{Classification, Classifier, DeviceError, ErrorKind, Frame, Terrain};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// How the stub errs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StubModel {
    /// Each frame drawn alone from `matrix` (the stub before the correlated
    /// model; what a profile that names no model gets).
    #[default]
    Independent,
    /// Runs in time and changes of terrain ([`correlated`]), from the
    /// `[classifier.correlated]` table.
    Correlated,
}

impl StubModel {
    /// The names a profile gives.
    pub const NAMES: [&'static str; 2] = ["independent", "correlated"];
}

/// Settings of the stub classifier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfusionConfig {
    /// Which error model answers.
    pub model: StubModel,
    /// The correlated model's parameters (read when `model = "correlated"`).
    pub correlated: CorrelatedConfig,
    /// `matrix[truth][predicted]`: the probability of answering `predicted`
    /// for a frame of true class `truth`, rows in IS, LG, DS order. Each row
    /// sums to 1.
    pub matrix: [[f64; 3]; 3],
    /// Mean confidence of a correct answer.
    pub confidence_correct: f64,
    /// Mean confidence of a wrong answer (networks are less sure when wrong).
    pub confidence_wrong: f64,
    /// Standard deviation of the confidence around its mean.
    pub confidence_spread: f64,
    /// Seed of the answers.
    pub seed: u64,
}

impl Default for ConfusionConfig {
    /// The independent model (what a profile that names no model gets): a
    /// mostly diagonal per-frame matrix, level ground confused with stairs
    /// more than stairs with each other, each frame drawn alone. Its errors
    /// are independent frame to frame, so a vote of about 30 frames outvotes
    /// nearly all of them and the steps it gets wrong are those next to a
    /// transition only: on the `sim` path it scores per-step precisions
    /// well above the paper's (IS/LG/DS about 97.6/99.5/97.7 % on seed 1
    /// against 85.6/97.6/91.1 %). The correlated model
    /// (`CorrelatedConfig::default`, docs/classifier-errors.md) is what the
    /// shipped profiles name, because a network's errors come in runs and
    /// gather at changes of terrain, and those survive a vote.
    fn default() -> Self {
        Self {
            matrix: [[0.80, 0.17, 0.03], [0.06, 0.90, 0.04], [0.03, 0.12, 0.85]],
            confidence_correct: 0.85,
            confidence_wrong: 0.6,
            confidence_spread: 0.1,
            seed: 0,
            model: StubModel::Independent,
            correlated: CorrelatedConfig::default(),
        }
    }
}

impl ConfusionConfig {
    /// Checks the matrix and the confidences; keys under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), DeviceError> {
        for (i, row) in self.matrix.iter().enumerate() {
            let sum: f64 = row.iter().sum();
            if row.iter().any(|p| !(0.0..=1.0).contains(p)) || (sum - 1.0).abs() > 1e-6 {
                return Err(DeviceError::new(
                    ErrorKind::Config,
                    format!(
                        "{prefix}.matrix row {i} ({}): expected probabilities in [0, 1] summing to 1, got {row:?}",
                        Terrain::ALL[i]
                    ),
                ));
            }
        }
        for (key, v) in [
            ("confidence_correct", self.confidence_correct),
            ("confidence_wrong", self.confidence_wrong),
        ] {
            if !(1.0 / 3.0..=1.0).contains(&v) {
                return Err(DeviceError::new(
                    ErrorKind::Config,
                    format!("{prefix}.{key}: expected a number in [1/3, 1], got {v}"),
                ));
            }
        }
        if !(0.0..=0.5).contains(&self.confidence_spread) {
            return Err(DeviceError::new(
                ErrorKind::Config,
                format!(
                    "{prefix}.confidence_spread: expected a number in [0, 0.5], got {}",
                    self.confidence_spread
                ),
            ));
        }
        Ok(())
    }
}

/// The stub classifier, see the crate doc.
#[derive(Clone, Debug)]
pub struct ConfusionClassifier {
    config: ConfusionConfig,
    rng: StdRng,
    spread: Normal<f64>,
    correlated: Option<CorrelatedErrors>,
}

impl ConfusionClassifier {
    /// A classifier with `config`, validated.
    pub fn new(config: ConfusionConfig) -> Result<Self, DeviceError> {
        config.validate("classifier")?;
        let spread = Normal::new(0.0, config.confidence_spread).map_err(|e| {
            DeviceError::new(
                ErrorKind::Config,
                format!("classifier.confidence_spread: {e}"),
            )
        })?;
        let correlated = match config.model {
            StubModel::Independent => None,
            StubModel::Correlated => Some(CorrelatedErrors::new(
                config.correlated.clone(),
                config.seed,
            )?),
        };
        Ok(Self {
            rng: StdRng::seed_from_u64(config.seed),
            config,
            spread,
            correlated,
        })
    }

    /// The correlated model's state, when it answers.
    pub fn correlated(&self) -> Option<&CorrelatedErrors> {
        self.correlated.as_ref()
    }

    /// The answer for `frame`, whose true class is `truth`.
    fn answer_frame(&mut self, frame: &Frame, truth: Terrain) -> Classification {
        match &mut self.correlated {
            Some(model) => {
                let a = model.answer(frame.t_ns, truth, frame.truth_changes.as_ref());
                model.classification(frame.t_ns, truth, a)
            }
            None => self.answer(frame.t_ns, truth),
        }
    }

    /// The independent model's answer for a frame of true class `truth` at
    /// `t_ns`.
    pub fn answer(&mut self, t_ns: u64, truth: Terrain) -> Classification {
        let row = self.config.matrix[truth.index()];
        let draw: f64 = self.rng.random();
        let mut cumulative = 0.0;
        let mut predicted = Terrain::ALL[2];
        for (i, p) in row.iter().enumerate() {
            cumulative += p;
            if draw < cumulative {
                predicted = Terrain::ALL[i];
                break;
            }
        }
        let mean = if predicted == truth {
            self.config.confidence_correct
        } else {
            self.config.confidence_wrong
        };
        // The top class must stay the top class: at least 1/3 + a margin.
        let confidence = (mean + self.spread.sample(&mut self.rng)).clamp(0.34, 1.0);
        let rest = (1.0 - confidence) / 2.0;
        let mut probabilities = [rest as f32; 3];
        probabilities[predicted.index()] = confidence as f32;
        Classification {
            t_ns,
            terrain: predicted,
            confidence: confidence as f32,
            probabilities,
        }
    }
}

impl Classifier for ConfusionClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    /// Answers from the frame's true terrain; a frame without one is an error.
    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        let truth = frame.truth.ok_or_else(|| {
            DeviceError::new(
                ErrorKind::Unsupported,
                format!("stub classifier: the frame at {} ns carries no true terrain (only simulated and labelled frames do)", frame.t_ns),
            )
        })?;
        Ok(self.answer_frame(frame, truth))
    }
}

/// A classifier that always answers `terrain` with `confidence`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstantClassifier {
    /// The answer.
    pub terrain: Terrain,
    /// Its confidence, in [0, 1].
    pub confidence: f32,
}

impl Default for ConstantClassifier {
    /// Level ground, confidence 0.9.
    fn default() -> Self {
        Self {
            terrain: Terrain::LevelGround,
            confidence: 0.9,
        }
    }
}

impl Classifier for ConstantClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        if (0.0..=1.0).contains(&self.confidence) {
            Ok(())
        } else {
            Err(DeviceError::new(
                ErrorKind::Config,
                format!(
                    "classifier.confidence: expected a number in [0, 1], got {}",
                    self.confidence
                ),
            ))
        }
    }

    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        let rest = (1.0 - self.confidence) / 2.0;
        let mut probabilities = [rest; 3];
        probabilities[self.terrain.index()] = self.confidence;
        Ok(Classification {
            t_ns: frame.t_ns,
            terrain: self.terrain,
            confidence: self.confidence,
            probabilities,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_core::PixelFormat;

    fn frame(t_ns: u64, truth: Option<Terrain>) -> Frame {
        Frame {
            t_ns,
            width: 0,
            height: 0,
            format: PixelFormat::Rgb8,
            data: Vec::new(),
            truth,
            truth_changes: None,
        }
    }

    #[test]
    fn answers_follow_the_matrix() {
        let mut c = ConfusionClassifier::new(ConfusionConfig::default()).unwrap();
        let n = 20_000;
        for truth in Terrain::ALL {
            let mut counts = [0usize; 3];
            for k in 0..n {
                let a = c.classify(&frame(k, Some(truth))).unwrap();
                counts[a.terrain.index()] += 1;
                assert!(a.confidence >= 0.34 && a.confidence <= 1.0);
                assert_eq!(
                    a.probabilities.iter().copied().fold(0.0f32, f32::max),
                    a.confidence
                );
                assert!((a.probabilities.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
            for (i, &count) in counts.iter().enumerate() {
                let expected = ConfusionConfig::default().matrix[truth.index()][i];
                let got = count as f64 / n as f64;
                assert!(
                    (got - expected).abs() < 0.015,
                    "{truth} -> {}: {got} vs {expected}",
                    Terrain::ALL[i]
                );
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_answers() {
        let answers = |seed| {
            let mut c = ConfusionClassifier::new(ConfusionConfig {
                seed,
                ..Default::default()
            })
            .unwrap();
            (0..100)
                .map(|k| c.answer(k, Terrain::LevelGround))
                .collect::<Vec<_>>()
        };
        assert_eq!(answers(3), answers(3));
        assert_ne!(answers(3), answers(4));
    }

    #[test]
    fn bad_settings_and_frames_without_truth_are_errors() {
        let bad = ConfusionConfig {
            matrix: [[0.5, 0.5, 0.5], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            ..Default::default()
        };
        let e = ConfusionClassifier::new(bad).unwrap_err();
        assert!(e.message.contains("classifier.matrix row 0 (IS)"), "{e}");
        let mut c = ConfusionClassifier::new(ConfusionConfig::default()).unwrap();
        assert_eq!(
            c.classify(&frame(5, None)).unwrap_err().kind,
            ErrorKind::Unsupported
        );
        let mut k = ConstantClassifier {
            terrain: Terrain::DeclineStairs,
            confidence: 0.7,
        };
        k.start().unwrap();
        assert_eq!(
            k.classify(&frame(9, None)).unwrap().terrain,
            Terrain::DeclineStairs
        );
        assert!(
            ConstantClassifier {
                terrain: Terrain::DeclineStairs,
                confidence: 1.5
            }
            .start()
            .is_err()
        );
    }
}

/// The `stub` plugin (the confusion-matrix classifier) and the `constant`
/// plugin, for profiles.
pub mod plugin {
    use super::{ConfusionClassifier, ConfusionConfig, ConstantClassifier, StubModel};
    use exohal_core::{Classifier, DeviceError};
    use exohal_hal::profile::registry::{
        BuildContext, DeviceKind, ParamError, ParamSchema, Plugin, PluginInfo, config_error,
        default_params, parse_params,
    };

    /// `plugin = "stub"`: [`ConfusionClassifier`]. Its `seed` defaults to the
    /// run's seed.
    pub struct StubPlugin;

    impl Plugin for StubPlugin {
        fn info(&self) -> PluginInfo {
            PluginInfo {
                name: "stub",
                version: env!("CARGO_PKG_VERSION"),
                summary: "classifier that answers a frame's true terrain through a per-frame confusion matrix",
                kinds: &[DeviceKind::Classifier],
            }
        }

        fn schema(&self, _kind: DeviceKind) -> ParamSchema {
            ParamSchema::from_defaults(&default_params(&ConfusionConfig::default()))
                .range("matrix", 0.0, 1.0)
                .doc(
                    "matrix",
                    "matrix[truth][predicted], rows IS, LG, DS, each summing to 1",
                )
                .range("confidence_correct", 1.0 / 3.0, 1.0)
                .range("confidence_wrong", 1.0 / 3.0, 1.0)
                .range("confidence_spread", 0.0, 0.5)
                .choices("model", &StubModel::NAMES)
                .doc(
                    "model",
                    "how the stub errs: independent (each frame from matrix) or correlated (runs in time, changes of terrain; [classifier.correlated])",
                )
        }

        fn reads_pixels(&self) -> bool {
            false
        }

        /// Each row of the matrix sums to 1; the correlated model's
        /// parameters are checked whichever model answers.
        fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
            let config: ConfusionConfig = parse_params(params)?;
            config.correlated.validate().map_err(|e| {
                ParamError::new(format!("correlated.{}", e.key), e.expected, e.found)
            })?;
            for (i, row) in config.matrix.iter().enumerate() {
                let sum: f64 = row.iter().sum();
                if (sum - 1.0).abs() > 1e-6 {
                    return Err(ParamError::new(
                        format!("matrix.{i}"),
                        format!(
                            "probabilities summing to 1 (the {} row)",
                            exohal_core::Terrain::ALL[i]
                        ),
                        format!("{row:?}, summing to {sum}"),
                    ));
                }
            }
            Ok(())
        }

        fn classifier(
            &self,
            params: &toml::Table,
            ctx: &BuildContext,
        ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
            let mut config: ConfusionConfig =
                parse_params(params).map_err(|e| config_error(&ctx.section, e))?;
            if !params.contains_key("seed") {
                config.seed = ctx.seed;
            }
            Ok(Box::new(ConfusionClassifier::new(config)?))
        }
    }

    /// `plugin = "constant"`: [`ConstantClassifier`].
    pub struct ConstantPlugin;

    impl Plugin for ConstantPlugin {
        fn info(&self) -> PluginInfo {
            PluginInfo {
                name: "constant",
                version: env!("CARGO_PKG_VERSION"),
                summary: "classifier that always answers the same class",
                kinds: &[DeviceKind::Classifier],
            }
        }

        fn schema(&self, _kind: DeviceKind) -> ParamSchema {
            ParamSchema::from_defaults(&default_params(&ConstantClassifier::default()))
                .choices("terrain", &["IS", "LG", "DS"])
                .range("confidence", 0.0, 1.0)
        }

        fn reads_pixels(&self) -> bool {
            false
        }

        fn classifier(
            &self,
            params: &toml::Table,
            ctx: &BuildContext,
        ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
            let c: ConstantClassifier =
                parse_params(params).map_err(|e| config_error(&ctx.section, e))?;
            Ok(Box::new(c))
        }
    }
}
