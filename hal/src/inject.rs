//! Injected faults (docs/design.md §6): what `exohal run --fault DEVICE:KIND@T_S`
//! and a profile's `[[faults]]` put into a run, at `T_S` seconds of run time
//! (the run's first tick and first recorded message are at 0).
//!
//! Where a real driver is involved the fault goes into its wire-level
//! emulator, so that the driver meets it on the wire: the BNO055 emulator
//! for IMU faults, the AK60-6 emulator for motor faults (the plugins say
//! which kinds they take, [`crate::Plugin::injectable_faults`]). Camera and
//! classifier faults wrap whatever device the profile names
//! ([`FaultyCamera`], [`FaultyClassifier`]); the recorder's `disk-full` is an
//! injected write error ([`crate::Recorder::inject_disk_full`]).

use crate::plugin::DeviceKind;
pub use crate::plugin::Injection;
use exohal_core::{Camera, Classification, Classifier, DeviceError, Frame, Leg};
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

/// The fault kinds of each device: name and what it does.
pub const IMU_FAULTS: &[(&str, &str)] = &[
    ("disconnect", "the serial line is hung up (a cable pulled)"),
    (
        "garbage",
        "every reply comes with random bytes before it (a noisy line)",
    ),
    (
        "overrun",
        "every request is answered BUS_OVER_RUN, beyond the retry budget",
    ),
    ("silent", "the sensor stops answering; the line stays up"),
    (
        "jump",
        "the hip angle jumps by 1.2 rad (finite, impossible between samples)",
    ),
    (
        "calibration-lost",
        "the fusion loses its calibration (CALIB_STAT falls to 0)",
    ),
];
/// See [`IMU_FAULTS`].
pub const MOTOR_FAULTS: &[(&str, &str)] = &[
    ("silent", "the drive stops sending feedback"),
    (
        "over-temperature",
        "the drive reports error 1, motor over-temperature, and lets go",
    ),
    (
        "over-current",
        "the drive reports error 2, over-current, and lets go",
    ),
    (
        "hot",
        "the winding reads 90 °C, above the profile's limit, with no error code",
    ),
    ("bus-off", "the CAN controller goes bus-off"),
    (
        "diverge",
        "the drive's speed runs 8 rad/s off what it is commanded",
    ),
];
/// See [`IMU_FAULTS`].
pub const CAMERA_FAULTS: &[(&str, &str)] = &[
    ("stall", "frames stop"),
    (
        "corrupt",
        "every frame comes cut to half its length (a short transfer)",
    ),
];
/// See [`IMU_FAULTS`].
pub const CLASSIFIER_FAULTS: &[(&str, &str)] = &[
    ("panic", "the classifier panics on every frame"),
    (
        "slow",
        "each answer takes 1.5 times the vote's staleness limit (real time only)",
    ),
];
/// See [`IMU_FAULTS`].
pub const RECORDER_FAULTS: &[(&str, &str)] = &[(
    "disk-full",
    "every write fails with ENOSPC, as on a full disk",
)];

/// The `--fault` help: every device and kind.
pub const FAULT_HELP: &str = "Injects a fault at T_S seconds of run time: DEVICE:KIND@T_S (repeatable; a profile's [[faults]] list does the same). Kinds: imu.left / imu.right (emulated BNO055): disconnect, garbage, overrun, silent, jump, calibration-lost; motor.left / motor.right (emulated AK60-6): silent, over-temperature, over-current, hot, bus-off, diverge; camera: stall, corrupt; classifier: panic, slow; recorder: disk-full. Example: --fault imu.left:disconnect@5";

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

    /// The kinds this device takes.
    pub fn kinds(self) -> &'static [(&'static str, &'static str)] {
        match self {
            FaultTarget::Camera => CAMERA_FAULTS,
            FaultTarget::Classifier => CLASSIFIER_FAULTS,
            FaultTarget::Imu(_) => IMU_FAULTS,
            FaultTarget::Motor(_) => MOTOR_FAULTS,
            FaultTarget::Recorder => RECORDER_FAULTS,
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
    /// The device takes no fault of that kind.
    #[error("{} has no fault {kind:?}; expected one of {}", .target.path(), kind_list(*.target))]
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
        kind: &'static str,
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
    let kinds: Vec<&str> = target.kinds().iter().map(|(k, _)| *k).collect();
    kinds.join(", ")
}

/// One injected fault.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultSpec {
    /// Where.
    pub target: FaultTarget,
    /// What, one of the target's [`FaultTarget::kinds`].
    pub kind: &'static str,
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
        let kind = target
            .kinds()
            .iter()
            .find(|(k, _)| *k == kind.trim())
            .map(|(k, _)| *k)
            .ok_or_else(|| FaultError::UnknownKind {
                target,
                kind: kind.to_string(),
            })?;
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
            kind: self.kind.into(),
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

/// A camera with `stall` and `corrupt` faults: from its onset, by each
/// frame's acquisition time (run time), frames stop, or come cut to half
/// their length.
pub struct FaultyCamera {
    inner: Box<dyn Camera + Send>,
    stall_ns: Option<u64>,
    corrupt_ns: Option<u64>,
}

impl FaultyCamera {
    /// Wraps `inner`; `faults` are the camera's.
    pub fn new(inner: Box<dyn Camera + Send>, faults: &[Injection]) -> Self {
        Self {
            inner,
            stall_ns: onset(faults, "stall"),
            corrupt_ns: onset(faults, "corrupt"),
        }
    }
}

impl Camera for FaultyCamera {
    fn start(&mut self) -> Result<(), DeviceError> {
        self.inner.start()
    }

    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        let Some(mut frame) = self.inner.read()? else {
            return Ok(None);
        };
        if self.stall_ns.is_some_and(|at| frame.t_ns >= at) {
            return Ok(None);
        }
        if self.corrupt_ns.is_some_and(|at| frame.t_ns >= at) {
            let half = frame.data.len() / 2;
            frame.data.truncate(half);
        }
        Ok(Some(frame))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.inner.stop()
    }
}

/// A classifier with `panic` and `slow` faults, from its onset by each
/// frame's acquisition time.
pub struct FaultyClassifier {
    inner: Box<dyn Classifier + Send>,
    panic_ns: Option<u64>,
    slow_ns: Option<u64>,
    slow_by: std::time::Duration,
}

impl FaultyClassifier {
    /// Wraps `inner`; `faults` are the classifier's; a slow answer takes
    /// `slow_by` (1.5 times the vote's staleness limit).
    pub fn new(
        inner: Box<dyn Classifier + Send>,
        faults: &[Injection],
        slow_by: std::time::Duration,
    ) -> Self {
        Self {
            inner,
            panic_ns: onset(faults, "panic"),
            slow_ns: onset(faults, "slow"),
            slow_by,
        }
    }
}

impl Classifier for FaultyClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        self.inner.start()
    }

    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        if self.panic_ns.is_some_and(|at| frame.t_ns >= at) {
            panic!(
                "injected fault classifier:panic on the frame at {} ns",
                frame.t_ns
            );
        }
        let answer = self.inner.classify(frame);
        if self.slow_ns.is_some_and(|at| frame.t_ns >= at) {
            std::thread::sleep(self.slow_by);
        }
        answer
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.inner.stop()
    }

    fn engine(&self) -> Option<exohal_core::ClassifierEngine> {
        self.inner.engine()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_name_the_part() {
        let f: FaultSpec = "imu.left:disconnect@5".parse().unwrap();
        assert_eq!(f.target, FaultTarget::Imu(Leg::Left));
        assert_eq!((f.kind, f.at_ns()), ("disconnect", 5_000_000_000));
        assert_eq!(f.to_string(), "imu.left:disconnect@5");
        let f: FaultSpec = "recorder:disk-full@2.5s".parse().unwrap();
        assert_eq!(f.at_ns(), 2_500_000_000);
        for (bad, names) in [
            ("imu.left", "no ':'"),
            ("imu.left:disconnect", "no '@'"),
            ("imu.middle:disconnect@1", "unknown device \"imu.middle\""),
            ("motor.right:explode@1", "no fault \"explode\""),
            ("camera:stall@soon", "\"soon\" is not a number"),
            ("camera:stall@-1", "expected seconds of run time"),
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(
                matches!(&e, FaultError::Spec { spec, why } if spec == bad && why.contains(names)),
                "{bad}: {e}"
            );
        }
        assert_eq!(
            FaultSpec::new("motor.right", "explode", 1.0),
            Err(FaultError::UnknownKind {
                target: FaultTarget::Motor(Leg::Right),
                kind: "explode".into()
            })
        );
        assert!(matches!(
            FaultSpec::new("camera", "stall", f64::NAN),
            Err(FaultError::Onset { kind: "stall", .. })
        ));
    }

    #[test]
    fn the_help_lists_every_kind_of_every_device() {
        for target in FaultTarget::ALL {
            assert!(FAULT_HELP.contains(target.path()), "{}", target.path());
            for (kind, _) in target.kinds() {
                assert!(FAULT_HELP.contains(kind), "{kind}");
            }
        }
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

    struct Frames(u64);
    impl Camera for Frames {
        fn start(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
        fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
            self.0 += 1;
            Ok(Some(Frame {
                t_ns: self.0 * 100_000_000,
                width: 2,
                height: 2,
                format: exohal_core::PixelFormat::Rgb8,
                data: vec![0; 12],
                truth: None,
                truth_changes: None,
            }))
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    #[test]
    fn camera_faults_start_at_their_onset_by_frame_time() {
        let corrupt = [Injection {
            kind: "corrupt",
            at_ns: 300_000_000,
        }];
        let mut camera = FaultyCamera::new(Box::new(Frames(0)), &corrupt);
        let lengths: Vec<usize> = (0..4)
            .map(|_| camera.read().unwrap().unwrap().data.len())
            .collect();
        assert_eq!(lengths, [12, 12, 6, 6]);
        assert!(camera.read().unwrap().unwrap().check().is_err());
        let stall = [Injection {
            kind: "stall",
            at_ns: 200_000_000,
        }];
        let mut camera = FaultyCamera::new(Box::new(Frames(0)), &stall);
        assert!(camera.read().unwrap().is_some());
        assert!(camera.read().unwrap().is_none());
        assert!(camera.read().unwrap().is_none());
    }
}
