//! The operator's parameters, named by their profile keys, and what a
//! client may set them to: pure, so that every request a client can send is
//! checked here, and fuzzed.
//!
//! | parameter | type | takes |
//! |---|---|---|
//! | `assist.gains.IS`, `assist.gains.LG`, `assist.gains.DS` | float, rad | a finite number in `[live] gain_range_rad` (an integer is taken as a number) |
//! | `run.mode` | string | `exo-off`, `vision-off`, `vision-on` |
//! | `assist.decision` | string, read-only | the decision rule in force (`filter`, `paper`): shown, set only in the profile |
//!
//! An accepted value is in force at once for reading back; the controller
//! takes it at each leg's next step start.

use exohal_core::assist::DecisionRule;
use exohal_core::{AssistSettings, Mode, Terrain};
use foxglove::websocket::{Parameter, ParameterType, ParameterValue};

/// The gains' parameters, in the order of [`Terrain::ALL`].
pub const GAIN_PARAMETERS: [&str; 3] = ["assist.gains.IS", "assist.gains.LG", "assist.gains.DS"];

/// The mode's parameter.
pub const MODE_PARAMETER: &str = "run.mode";

/// The decision rule's parameter, read-only.
pub const DECISION_PARAMETER: &str = "assist.decision";

/// Why a client's value was refused: the parameter keeps its value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// No parameter of that name.
    #[error(
        "{0:?}: no such parameter (assist.gains.IS, assist.gains.LG, assist.gains.DS, run.mode; assist.decision is read-only)"
    )]
    Unknown(String),
    /// A parameter shown but not set during a run.
    #[error(
        "{0} is read-only during a run: set it in the profile or with exohal run --set {0}=..."
    )]
    ReadOnly(&'static str),
    /// A gain that is not a finite number in the range.
    #[error("{name} = {value}: expected a number of rad in [{low}, {high}]")]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// What was sent, as JSON.
        value: String,
        /// The range's ends, rad.
        low: f64,
        /// The range's ends, rad.
        high: f64,
    },
    /// A value of the wrong type (a string for a gain, a number for the
    /// mode), or none.
    #[error("{name} = {value}: expected {expected}")]
    Type {
        /// The parameter.
        name: &'static str,
        /// What was sent, as JSON.
        value: String,
        /// What it takes.
        expected: &'static str,
    },
}

/// The parameters' values and the range the gains may take.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Controls {
    settings: AssistSettings,
    range: [f64; 2],
    decision: DecisionRule,
}

fn json(value: Option<&ParameterValue>) -> String {
    match value {
        None => "nothing".into(),
        Some(v) => serde_json::to_string(v).unwrap_or_else(|_| format!("{v:?}")),
    }
}

impl Controls {
    /// The run's settings, and the gains' range (`[live] gain_range_rad`).
    pub fn new(settings: AssistSettings, range: [f64; 2]) -> Self {
        Self {
            settings,
            range,
            decision: DecisionRule::default(),
        }
    }

    /// The same, showing `decision` as the rule in force.
    pub fn with_decision(self, decision: DecisionRule) -> Self {
        Self { decision, ..self }
    }

    /// The settings in force for reading back (and, from each leg's next
    /// step start, in the controller).
    pub fn settings(&self) -> AssistSettings {
        self.settings
    }

    /// Applies one parameter a client set: the settings with it, or why
    /// not (then nothing changes).
    pub fn set(
        &mut self,
        name: &str,
        value: Option<&ParameterValue>,
    ) -> Result<AssistSettings, Refusal> {
        if let Some(i) = GAIN_PARAMETERS.iter().position(|p| *p == name) {
            let name = GAIN_PARAMETERS[i];
            let gain = match value {
                Some(ParameterValue::Float64(v)) => *v,
                // A client may send 1 for 1.0.
                Some(ParameterValue::Integer(v)) => *v as f64,
                other => {
                    return Err(Refusal::Type {
                        name,
                        value: json(other),
                        expected: "a number of rad",
                    });
                }
            };
            let [low, high] = self.range;
            if !(gain.is_finite() && (low..=high).contains(&gain)) {
                return Err(Refusal::OutOfRange {
                    name,
                    value: json(value),
                    low,
                    high,
                });
            }
            let gains = &mut self.settings.gains;
            match Terrain::ALL[i] {
                Terrain::InclineStairs => gains.incline_stairs = gain,
                Terrain::LevelGround => gains.level_ground = gain,
                Terrain::DeclineStairs => gains.decline_stairs = gain,
            }
            return Ok(self.settings);
        }
        if name == MODE_PARAMETER {
            let mode = match value {
                Some(ParameterValue::String(s)) => s.parse::<Mode>().ok(),
                _ => None,
            };
            let Some(mode) = mode else {
                return Err(Refusal::Type {
                    name: MODE_PARAMETER,
                    value: json(value),
                    expected: "\"exo-off\", \"vision-off\" or \"vision-on\"",
                });
            };
            self.settings.mode = mode;
            return Ok(self.settings);
        }
        if name == DECISION_PARAMETER {
            return Err(Refusal::ReadOnly(DECISION_PARAMETER));
        }
        Err(Refusal::Unknown(name.chars().take(100).collect()))
    }

    /// Every parameter with its value.
    pub fn parameters(&self) -> Vec<Parameter> {
        let mut out: Vec<Parameter> = GAIN_PARAMETERS
            .iter()
            .zip(Terrain::ALL)
            .map(|(name, terrain)| Parameter {
                name: (*name).into(),
                r#type: Some(ParameterType::Float64),
                value: Some(ParameterValue::Float64(self.settings.gains.of(terrain))),
            })
            .collect();
        out.push(Parameter {
            name: MODE_PARAMETER.into(),
            r#type: None,
            value: Some(ParameterValue::String(self.settings.mode.name().into())),
        });
        out.push(Parameter {
            name: DECISION_PARAMETER.into(),
            r#type: None,
            value: Some(ParameterValue::String(self.decision.name().into())),
        });
        out
    }

    /// The parameters named (all of them for none), unknown names left out.
    pub fn named(&self, names: &[String]) -> Vec<Parameter> {
        let all = self.parameters();
        if names.is_empty() {
            return all;
        }
        all.into_iter()
            .filter(|p| names.contains(&p.name))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_core::assist::AssistGains;

    fn controls() -> Controls {
        Controls::new(
            AssistSettings {
                mode: Mode::VisionOn,
                gains: AssistGains::default(),
            },
            [0.0, 2.0],
        )
    }

    #[test]
    fn a_gain_within_the_range_is_taken_and_an_integer_is_a_number() {
        let mut c = controls();
        let s = c
            .set("assist.gains.IS", Some(&ParameterValue::Float64(1.7)))
            .unwrap();
        assert_eq!(s.gains.incline_stairs, 1.7);
        let s = c
            .set("assist.gains.LG", Some(&ParameterValue::Integer(2)))
            .unwrap();
        assert_eq!(s.gains.level_ground, 2.0);
        assert_eq!(c.settings(), s, "reads back at once");
        let lg = c.named(&["assist.gains.LG".into()]);
        assert_eq!(lg.len(), 1);
        assert_eq!(lg[0].value, Some(ParameterValue::Float64(2.0)));
    }

    #[test]
    fn a_refused_value_changes_nothing_and_says_why() {
        let mut c = controls();
        let before = c.settings();
        for (name, value, why) in [
            (
                "assist.gains.IS",
                Some(ParameterValue::Float64(2.5)),
                "in [0, 2]",
            ),
            (
                "assist.gains.IS",
                Some(ParameterValue::Float64(-0.1)),
                "in [0, 2]",
            ),
            (
                "assist.gains.DS",
                Some(ParameterValue::Float64(f64::NAN)),
                "in [0, 2]",
            ),
            (
                "assist.gains.DS",
                Some(ParameterValue::String("1".into())),
                "a number of rad",
            ),
            ("assist.gains.LG", None, "a number of rad"),
            (
                "run.mode",
                Some(ParameterValue::String("turbo".into())),
                "\"vision-on\"",
            ),
            ("run.mode", Some(ParameterValue::Integer(1)), "\"exo-off\""),
            (
                "assist.decision",
                Some(ParameterValue::String("paper".into())),
                "read-only during a run",
            ),
            (
                "assist.gains.XX",
                Some(ParameterValue::Float64(1.0)),
                "no such parameter",
            ),
        ] {
            let e = c.set(name, value.as_ref()).unwrap_err();
            assert!(e.to_string().contains(why), "{name}: {e}");
            assert_eq!(c.settings(), before, "{name}: unchanged");
        }
    }

    #[test]
    fn the_mode_takes_its_three_names() {
        let mut c = controls();
        for mode in [Mode::ExoOff, Mode::VisionOff, Mode::VisionOn] {
            let s = c
                .set(
                    "run.mode",
                    Some(&ParameterValue::String(mode.name().into())),
                )
                .unwrap();
            assert_eq!(s.mode, mode);
        }
        assert_eq!(c.parameters().len(), 5);
        let shown = c
            .with_decision(DecisionRule::Paper)
            .named(&["assist.decision".into()]);
        assert_eq!(shown[0].value, Some(ParameterValue::String("paper".into())));
    }
}
