//! Which firmware a drive runs: the one place its spellings are read and
//! mapped. A profile says it as `mode` and `mit_framing`, `exohal ak60
//! encode`/`probe` as `--mode` and `--firmware`, `exohal emulate ak60` as
//! one `--mode` (`servo`, `mit`, `mit-v3`), a probe's report as
//! [`Firmware::name`]; all of them meet in [`Firmware::new`].

use crate::mit::MitRanges;
use serde::{Deserialize, Serialize};

/// Servo or MIT mode (a profile's `mode`, the tools' `--mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlMode {
    /// Servo mode: speed commands, the periodic `0x29xx` feedback; every
    /// AK60 frame is extended.
    Servo,
    /// MIT mode: velocity with damping, replies or `0x29xx` feedback;
    /// standard frames are legacy MIT.
    Mit,
}

/// Which MIT framing the firmware speaks (a profile's `mit_framing`, the
/// tools' `--firmware`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MitFraming {
    /// V1.x/V2: 11-bit frames, enter and exit frames, a reply per command.
    Legacy,
    /// V3: 29-bit frames `0x8xx`, the periodic feedback.
    V3,
}

/// The firmware a drive runs: its mode and, in MIT mode, its framing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Firmware {
    /// Servo mode (the default).
    Servo,
    /// MIT mode, V1.x/V2 framing.
    MitLegacy,
    /// MIT mode, V3 framing.
    MitV3,
}

/// A spelling of a firmware choice that is none of its words.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{found:?}: expected {expected}")]
pub struct FirmwareChoiceError {
    /// The words it takes.
    pub expected: &'static str,
    /// What was given.
    pub found: String,
}

fn refused(expected: &'static str, found: &str) -> FirmwareChoiceError {
    FirmwareChoiceError {
        expected,
        found: found.to_string(),
    }
}

impl ControlMode {
    /// Reads `servo` or `mit`.
    pub fn parse(s: &str) -> Result<Self, FirmwareChoiceError> {
        match s {
            "servo" => Ok(Self::Servo),
            "mit" => Ok(Self::Mit),
            other => Err(refused("servo or mit", other)),
        }
    }
}

impl MitFraming {
    /// Reads `legacy` or `v3`.
    pub fn parse(s: &str) -> Result<Self, FirmwareChoiceError> {
        match s {
            "legacy" => Ok(Self::Legacy),
            "v3" => Ok(Self::V3),
            other => Err(refused("legacy or v3", other)),
        }
    }
}

impl Firmware {
    /// The firmware a mode and a framing name; servo mode has one framing.
    pub fn new(mode: ControlMode, framing: MitFraming) -> Self {
        match (mode, framing) {
            (ControlMode::Servo, _) => Self::Servo,
            (ControlMode::Mit, MitFraming::Legacy) => Self::MitLegacy,
            (ControlMode::Mit, MitFraming::V3) => Self::MitV3,
        }
    }

    /// Reads the emulator's one-word spelling: `servo`, `mit` (legacy
    /// framing) or `mit-v3`.
    pub fn parse(s: &str) -> Result<Self, FirmwareChoiceError> {
        match s {
            "servo" => Ok(Self::Servo),
            "mit" => Ok(Self::MitLegacy),
            "mit-v3" => Ok(Self::MitV3),
            other => Err(refused("servo, mit or mit-v3", other)),
        }
    }

    /// Its mode.
    pub fn mode(self) -> ControlMode {
        match self {
            Self::Servo => ControlMode::Servo,
            Self::MitLegacy | Self::MitV3 => ControlMode::Mit,
        }
    }

    /// How a report names it: `servo`, `mit-legacy` or `mit-v3`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Servo => "servo",
            Self::MitLegacy => "mit-legacy",
            Self::MitV3 => "mit-v3",
        }
    }

    /// The MIT ranges this firmware ships with: the AKA V3 manual's for V3,
    /// the driver manual V1.0.18's otherwise.
    pub fn default_ranges(self) -> MitRanges {
        match self {
            Self::MitV3 => MitRanges::AKA_V3,
            Self::Servo | Self::MitLegacy => MitRanges::DRIVER_MANUAL_V1_0_18,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_spelling_meets_in_one_mapping() {
        for firmware in [Firmware::Servo, Firmware::MitLegacy, Firmware::MitV3] {
            let framing = if firmware == Firmware::MitV3 {
                MitFraming::V3
            } else {
                MitFraming::Legacy
            };
            assert_eq!(Firmware::new(firmware.mode(), framing), firmware);
        }
        assert_eq!(
            Firmware::new(ControlMode::Servo, MitFraming::V3),
            Firmware::Servo
        );
        assert_eq!(Firmware::parse("mit"), Ok(Firmware::MitLegacy));
        assert_eq!(Firmware::parse("mit-v3"), Ok(Firmware::MitV3));
        assert_eq!(
            Firmware::parse("mit-legacy").unwrap_err().to_string(),
            "\"mit-legacy\": expected servo, mit or mit-v3"
        );
        assert_eq!(ControlMode::parse("mit"), Ok(ControlMode::Mit));
        assert_eq!(
            MitFraming::parse("v2").unwrap_err().to_string(),
            "\"v2\": expected legacy or v3"
        );
        // The profile's words are the tools' words.
        for (word, mode) in [("servo", ControlMode::Servo), ("mit", ControlMode::Mit)] {
            let read: ControlMode = serde_json::from_str(&format!("{word:?}")).unwrap();
            assert_eq!(read, mode);
            assert_eq!(ControlMode::parse(word), Ok(mode));
        }
        for (word, framing) in [("legacy", MitFraming::Legacy), ("v3", MitFraming::V3)] {
            let read: MitFraming = serde_json::from_str(&format!("{word:?}")).unwrap();
            assert_eq!(read, framing);
            assert_eq!(MitFraming::parse(word), Ok(framing));
        }
    }
}
