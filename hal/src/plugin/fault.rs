//! Faults to inject (docs/design.md §6): what `exohal run --fault
//! DEVICE:KIND@T_S` and a profile's `[[faults]]` say, at `T_S` seconds of
//! run time (the run's first tick and first recorded message are at 0):
//! the devices they name, their kinds, and how a spec is read and checked.
//!
//! Where a real driver is involved the fault goes into its wire-level
//! emulator, so that the driver meets it on the wire: the BNO055 emulator
//! for IMU faults, the AK60-6 emulator for motor faults (the plugins say
//! which kinds they take, [`crate::Plugin::injectable_faults`]). Camera and
//! classifier faults wrap whatever device the profile names
//! (`crate::run::inject`); the recorder's `disk-full` is an injected write
//! error ([`crate::Recorder::inject_disk_full`]).

pub use crate::plugin::Injection;
use crate::plugin::{DeviceKind, FaultOffer, InjectableFault};
use exohal_core::Leg;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A device a fault can be injected into, by its profile path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FaultTarget {
    /// `camera`.
    Camera,
    /// `classifier`.
    Classifier,
    /// `imu.left`, `imu.right`.
    Imu(Leg),
    /// `motor.left`, `motor.right`.
    Motor(Leg),
    /// `recorder`: the run's recording.
    Recorder,
}

/// A fault of hal's own: its name and what it does.
const fn own(name: &'static str, does: &'static str) -> InjectableFault {
    InjectableFault { name, does }
}

/// The camera's faults, which hal's wrapper of any camera injects.
pub const CAMERA_FAULTS: &[InjectableFault] = &[
    own("stall", "frames stop"),
    own(
        "corrupt",
        "every frame comes cut to half its length (a short transfer)",
    ),
];
/// The classifier's faults, which hal's wrapper of any classifier injects.
pub const CLASSIFIER_FAULTS: &[InjectableFault] = &[
    own("panic", "the classifier panics on every frame"),
    own(
        "slow",
        "each answer takes 1.5 times the vote's staleness limit (real time only)",
    ),
];
/// The recorder's fault.
pub const RECORDER_FAULTS: &[InjectableFault] = &[own(
    "disk-full",
    "every write fails with ENOSPC, as on a full disk",
)];

/// The `--fault` help: hal's own devices and kinds, and those of every
/// plugin's `offers` (IMUs' and motors', from their emulators).
pub fn fault_help(offers: &[(DeviceKind, &'static str, FaultOffer)]) -> String {
    let names = |faults: &[InjectableFault]| -> String {
        faults.iter().map(|f| f.name).collect::<Vec<_>>().join(", ")
    };
    let mut kinds: Vec<String> = offers
        .iter()
        .map(|(kind, plugin, offer)| {
            let devices = FaultTarget::ALL
                .iter()
                .filter(|t| t.device_kind() == Some(*kind))
                .map(|t| t.path())
                .collect::<Vec<_>>()
                .join(" / ");
            format!(
                "{devices} ({}: plugin {plugin} with {}): {}",
                offer.devices,
                offer.when,
                names(offer.faults)
            )
        })
        .collect();
    for target in [
        FaultTarget::Camera,
        FaultTarget::Classifier,
        FaultTarget::Recorder,
    ] {
        if let Some(own) = target.kinds() {
            kinds.push(format!("{}: {}", target.path(), names(own)));
        }
    }
    format!(
        "Injects a fault at T_S seconds of run time: DEVICE:KIND@T_S (repeatable; a profile's [[faults]] list does the same). Kinds: {}. Example: --fault imu.left:disconnect@5",
        kinds.join("; ")
    )
}

impl FaultTarget {
    /// Every target, in the order help lists them.
    pub const ALL: [FaultTarget; 7] = [
        FaultTarget::Imu(Leg::Left),
        FaultTarget::Imu(Leg::Right),
        FaultTarget::Motor(Leg::Left),
        FaultTarget::Motor(Leg::Right),
        FaultTarget::Camera,
        FaultTarget::Classifier,
        FaultTarget::Recorder,
    ];

    /// The profile path.
    pub fn path(self) -> &'static str {
        match self {
            FaultTarget::Camera => DeviceKind::Camera.section(None),
            FaultTarget::Classifier => DeviceKind::Classifier.section(None),
            FaultTarget::Imu(leg) => DeviceKind::Imu.section(Some(leg)),
            FaultTarget::Motor(leg) => DeviceKind::Motor.section(Some(leg)),
            FaultTarget::Recorder => "recorder",
        }
    }

    /// The kinds this device takes, where hal injects them (a camera, a
    /// classifier, the recorder); `None` for an IMU or a motor, whose
    /// faults are its plugin's ([`crate::Plugin::injectable_faults`]),
    /// checked when the profile is resolved.
    pub fn kinds(self) -> Option<&'static [InjectableFault]> {
        match self {
            FaultTarget::Camera => Some(CAMERA_FAULTS),
            FaultTarget::Classifier => Some(CLASSIFIER_FAULTS),
            FaultTarget::Recorder => Some(RECORDER_FAULTS),
            FaultTarget::Imu(_) | FaultTarget::Motor(_) => None,
        }
    }

    /// The device kind of the profile section, if it is one.
    pub fn device_kind(self) -> Option<DeviceKind> {
        match self {
            FaultTarget::Camera => Some(DeviceKind::Camera),
            FaultTarget::Classifier => Some(DeviceKind::Classifier),
            FaultTarget::Imu(_) => Some(DeviceKind::Imu),
            FaultTarget::Motor(_) => Some(DeviceKind::Motor),
            FaultTarget::Recorder => None,
        }
    }
}

impl FromStr for FaultTarget {
    type Err = FaultError;

    fn from_str(s: &str) -> Result<Self, FaultError> {
        FaultTarget::ALL
            .into_iter()
            .find(|t| t.path() == s.trim())
            .ok_or_else(|| FaultError::UnknownDevice(s.to_string()))
    }
}

/// Why a fault (`--fault DEVICE:KIND@T_S` or a profile's `[[faults]]`)
/// was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// No device of that name takes faults.
    #[error("unknown device {0:?}; expected one of {all}", all = target_list())]
    UnknownDevice(String),
    /// The device takes no fault of that kind (or, for an IMU or a motor,
    /// the name is no fault's name).
    #[error("{} has no fault {kind:?}; expected {}", .target.path(), kind_list(*.target))]
    UnknownKind {
        /// The device.
        target: FaultTarget,
        /// The kind asked for.
        kind: String,
    },
    /// An onset that is not seconds of run time in [0, 86400].
    #[error(
        "the time of {}:{kind} is {at_s}; expected seconds of run time in [0, 86400]",
        .target.path()
    )]
    Onset {
        /// The device.
        target: FaultTarget,
        /// The kind.
        kind: String,
        /// The time given, s.
        at_s: f64,
    },
    /// A `DEVICE:KIND@T_S` that does not read.
    #[error("--fault {spec:?}: {why}; expected DEVICE:KIND@T_S, e.g. imu.left:disconnect@5")]
    Spec {
        /// As written.
        spec: String,
        /// Which part is wrong.
        why: String,
    },
}

fn target_list() -> String {
    let all: Vec<&str> = FaultTarget::ALL.iter().map(|t| t.path()).collect();
    all.join(", ")
}

fn kind_list(target: FaultTarget) -> String {
    match target.kinds() {
        Some(kinds) => {
            let names: Vec<&str> = kinds.iter().map(|f| f.name).collect();
            format!("one of {}", names.join(", "))
        }
        None => "a fault's name: lowercase letters, digits and '-'".into(),
    }
}

/// One injected fault.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultSpec {
    /// Where.
    pub target: FaultTarget,
    /// What: one of the target's [`FaultTarget::kinds`], or for an IMU or
    /// a motor a name its plugin's [`crate::Plugin::injectable_faults`]
    /// must list.
    pub kind: String,
    /// When, s of run time.
    pub at_s: f64,
}

/// `[[faults]]` as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFault {
    device: String,
    kind: String,
    at_s: f64,
}

impl FaultSpec {
    /// A fault from its parts, checked.
    pub fn new(device: &str, kind: &str, at_s: f64) -> Result<Self, FaultError> {
        let target: FaultTarget = device.parse()?;
        let kind = kind.trim();
        let known = match target.kinds() {
            Some(own) => own.iter().any(|f| f.name == kind),
            None => {
                !kind.is_empty()
                    && kind
                        .bytes()
                        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
            }
        };
        if !known {
            return Err(FaultError::UnknownKind {
                target,
                kind: kind.to_string(),
            });
        }
        let kind = kind.to_string();
        if !(at_s.is_finite() && (0.0..=86_400.0).contains(&at_s)) {
            return Err(FaultError::Onset { target, kind, at_s });
        }
        Ok(Self { target, kind, at_s })
    }

    /// The onset, ns of run time.
    pub fn at_ns(&self) -> u64 {
        (self.at_s * 1e9).round() as u64
    }
}

impl<'de> Deserialize<'de> for FaultSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = RawFault::deserialize(d)?;
        FaultSpec::new(&raw.device, &raw.kind, raw.at_s).map_err(serde::de::Error::custom)
    }
}

impl Serialize for FaultSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        RawFault {
            device: self.target.path().into(),
            kind: self.kind.clone(),
            at_s: self.at_s,
        }
        .serialize(s)
    }
}

impl FromStr for FaultSpec {
    type Err = FaultError;

    /// `DEVICE:KIND@T_S`, e.g. `imu.left:disconnect@5`.
    fn from_str(s: &str) -> Result<Self, FaultError> {
        let bad = |why: String| FaultError::Spec {
            spec: s.to_string(),
            why,
        };
        let (device, rest) = s
            .split_once(':')
            .ok_or_else(|| bad("no ':' after the device".into()))?;
        let (kind, at) = rest
            .split_once('@')
            .ok_or_else(|| bad("no '@' before the time".into()))?;
        let at_s: f64 = at
            .trim()
            .trim_end_matches('s')
            .parse()
            .map_err(|_| bad(format!("{at:?} is not a number of seconds")))?;
        FaultSpec::new(device, kind, at_s).map_err(|e| bad(e.to_string()))
    }
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}@{}", self.target.path(), self.kind, self.at_s)
    }
}

/// The earlier of a fault time already set (s, from an emulator's own
/// `faults` list) and an injection's onset: what an emulator's timed fault
/// becomes when both name it.
pub fn earliest_s(set: Option<f64>, injection: &Injection) -> Option<f64> {
    let at = injection.at_ns as f64 * 1e-9;
    Some(set.map_or(at, |s| s.min(at)))
}

/// The onset of the first fault named `kind` among `faults`.
pub fn onset(faults: &[Injection], kind: &str) -> Option<u64> {
    faults
        .iter()
        .filter(|f| f.kind == kind)
        .map(|f| f.at_ns)
        .min()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_name_the_part() {
        let f: FaultSpec = "imu.left:disconnect@5".parse().unwrap();
        assert_eq!(f.target, FaultTarget::Imu(Leg::Left));
        assert_eq!((f.kind.as_str(), f.at_ns()), ("disconnect", 5_000_000_000));
        assert_eq!(f.to_string(), "imu.left:disconnect@5");
        let f: FaultSpec = "recorder:disk-full@2.5s".parse().unwrap();
        assert_eq!(f.at_ns(), 2_500_000_000);
        for (bad, names) in [
            ("imu.left", "no ':'"),
            ("imu.left:disconnect", "no '@'"),
            ("imu.middle:disconnect@1", "unknown device \"imu.middle\""),
            ("motor.right:Explode!@1", "no fault \"Explode!\""),
            (
                "camera:explode@1",
                "no fault \"explode\"; expected one of stall, corrupt",
            ),
            ("camera:stall@soon", "\"soon\" is not a number"),
            ("camera:stall@-1", "expected seconds of run time"),
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(
                matches!(&e, FaultError::Spec { spec, why } if spec == bad && why.contains(names)),
                "{bad}: {e}"
            );
        }
        // An IMU's or a motor's kinds are its plugin's, checked when the
        // profile resolves; here only the name's shape.
        assert!(FaultSpec::new("motor.right", "explode", 1.0).is_ok());
        assert_eq!(
            FaultSpec::new("camera", "explode", 1.0),
            Err(FaultError::UnknownKind {
                target: FaultTarget::Camera,
                kind: "explode".into()
            })
        );
        assert!(matches!(
            FaultSpec::new("camera", "stall", f64::NAN),
            Err(FaultError::Onset { ref kind, .. }) if kind == "stall"
        ));
    }

    #[test]
    fn the_help_lists_every_kind_of_every_device() {
        const MELTS: &[InjectableFault] = &[own("melt", "it melts")];
        let offer = FaultOffer {
            devices: "emulated thing",
            when: "port = \"emulate\"",
            faults: MELTS,
        };
        let help = fault_help(&[(DeviceKind::Imu, "thing", offer)]);
        let listed = FaultTarget::ALL
            .into_iter()
            .filter(|t| t.kinds().is_some() || t.device_kind() == Some(DeviceKind::Imu));
        for target in listed {
            assert!(help.contains(target.path()), "{}: {help}", target.path());
            for kind in target.kinds().into_iter().flatten() {
                assert!(help.contains(kind.name), "{}: {help}", kind.name);
            }
        }
        assert!(
            help.contains(
                "imu.left / imu.right (emulated thing: plugin thing with port = \"emulate\"): melt"
            ),
            "{help}"
        );
        assert!(!help.contains("motor.left /"), "{help}");
    }

    #[test]
    fn profile_entries_deserialize_through_the_same_checks() {
        #[derive(Deserialize)]
        struct Doc {
            faults: Vec<FaultSpec>,
        }
        let doc: Doc =
            toml::from_str("[[faults]]\ndevice = \"motor.left\"\nkind = \"bus-off\"\nat_s = 3.0\n")
                .unwrap();
        assert_eq!(doc.faults[0].to_string(), "motor.left:bus-off@3");
        let e =
            toml::from_str::<Doc>("[[faults]]\ndevice = \"camera\"\nkind = \"panic\"\nat_s = 1\n")
                .err()
                .unwrap()
                .to_string();
        assert!(e.contains("camera has no fault \"panic\""), "{e}");
    }
}
