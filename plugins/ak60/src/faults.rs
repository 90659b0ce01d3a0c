//! Faults an emulated drive suffers, on a timeline (seconds from the drive's
//! start when served alone, from the run's start on the emulated profile): what `exohal emulate
//! ak60 --fault` and a profile's `[motor.*.emulator] faults` inject.

use crate::emulator::Ak60Emulator;
use crate::servo::MotorErrorCode;
use exohal_hal::plugin::InjectableFault;

/// Faults of an emulated drive; times are seconds since it started.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriveFaults {
    /// Probability that a frame from the drive is lost.
    pub drop: f64,
    /// The drive falls silent (sends nothing) from this time on.
    pub silent_after_s: Option<f64>,
    /// The drive reports motor over-temperature (error 1) and lets go.
    pub overtemperature_after_s: Option<f64>,
    /// The drive reports over-current (error 2) and lets go.
    pub overcurrent_after_s: Option<f64>,
    /// The bus goes off: nothing is sent or received any more.
    pub bus_off_after_s: Option<f64>,
    /// The winding reads [`HOT_C`] and stays there, with no error code.
    pub hot_after_s: Option<f64>,
    /// The speed loop runs [`DIVERGE_RAD_S`] off every target.
    pub diverge_after_s: Option<f64>,
}

/// The temperature of the `hot` fault, °C: above the supervisor's default
/// 80 °C limit, below the drive's own 100 °C trip.
pub const HOT_C: f64 = 90.0;

/// The speed error of the `diverge` fault, rad/s at the output.
pub const DIVERGE_RAD_S: f64 = 8.0;

/// A fault of an emulated drive, by its one spelling: the same name in an
/// emulator's `faults` list (`over-temperature=3`), in `exohal emulate ak60
/// --fault` and in a run's `--fault motor.left:over-temperature@3`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DriveFault {
    /// Frames from the drive are lost with a probability.
    Drop,
    /// The drive sends nothing.
    Silent,
    /// Error 1, motor over-temperature; the drive lets go.
    OverTemperature,
    /// Error 2, over-current; the drive lets go.
    OverCurrent,
    /// The CAN controller goes bus-off.
    BusOff,
    /// The winding reads [`HOT_C`], with no error code.
    Hot,
    /// The speed loop runs [`DIVERGE_RAD_S`] off every target.
    Diverge,
}

impl DriveFault {
    /// Every fault, in the order help lists them.
    pub const ALL: [DriveFault; 7] = [
        DriveFault::Drop,
        DriveFault::Silent,
        DriveFault::OverTemperature,
        DriveFault::OverCurrent,
        DriveFault::BusOff,
        DriveFault::Hot,
        DriveFault::Diverge,
    ];

    /// The faults a run can inject at a time (`drop` is a rate, not an
    /// onset).
    pub const TIMED: [DriveFault; 6] = [
        DriveFault::Silent,
        DriveFault::OverTemperature,
        DriveFault::OverCurrent,
        DriveFault::Hot,
        DriveFault::BusOff,
        DriveFault::Diverge,
    ];

    /// What it does, for `exohal run --fault`'s help.
    pub const fn does(self) -> &'static str {
        match self {
            DriveFault::Drop => "each frame is lost with this probability",
            DriveFault::Silent => "the drive stops sending feedback",
            DriveFault::OverTemperature => {
                "the drive reports error 1, motor over-temperature, and lets go"
            }
            DriveFault::OverCurrent => "the drive reports error 2, over-current, and lets go",
            DriveFault::BusOff => "the CAN controller goes bus-off",
            DriveFault::Hot => {
                "the winding reads 90 °C, above the profile's limit, with no error code"
            }
            DriveFault::Diverge => "the drive's speed runs 8 rad/s off what it is commanded",
        }
    }

    /// The faults a run can inject into an emulated drive, as the plugin
    /// contract lists them: [`DriveFault::TIMED`], named and described.
    pub const INJECTABLE: [InjectableFault; 6] = {
        let mut out = [InjectableFault { name: "", does: "" }; 6];
        let mut i = 0;
        while i < out.len() {
            out[i] = InjectableFault {
                name: DriveFault::TIMED[i].name(),
                does: DriveFault::TIMED[i].does(),
            };
            i += 1;
        }
        out
    };

    /// Its one spelling.
    pub const fn name(self) -> &'static str {
        match self {
            DriveFault::Drop => "drop",
            DriveFault::Silent => "silent",
            DriveFault::OverTemperature => "over-temperature",
            DriveFault::OverCurrent => "over-current",
            DriveFault::BusOff => "bus-off",
            DriveFault::Hot => "hot",
            DriveFault::Diverge => "diverge",
        }
    }

    /// The spelling emulator fault lists used before the names were made
    /// one; still read, with a warning ([`DriveFaults::old_spellings`]).
    pub const fn old_name(self) -> Option<&'static str> {
        match self {
            DriveFault::OverTemperature => Some("overtemperature"),
            DriveFault::OverCurrent => Some("overcurrent"),
            DriveFault::BusOff => Some("busoff"),
            _ => None,
        }
    }

    /// The fault named `name` (its spelling or its old one).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == name || f.old_name() == Some(name))
    }
}

impl std::fmt::Display for DriveFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An emulated drive's fault spec that does not read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("fault {spec:?}: {why}; expected {}", DriveFaults::SYNTAX)]
pub struct DriveFaultError {
    /// The spec as written.
    pub spec: String,
    /// What is wrong with it.
    pub why: DriveSpecFault,
}

/// What is wrong with a drive fault spec.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DriveSpecFault {
    /// No `name=value`.
    #[error("no '='")]
    NoValue,
    /// A value that is not a finite number at or above zero.
    #[error("not a number >= 0")]
    NotANumber,
    /// A `drop` probability above one.
    #[error("a probability is at most 1")]
    NotAProbability,
    /// A fault the emulator does not know.
    #[error("unknown fault {0:?}")]
    Unknown(String),
}

impl DriveFaults {
    /// The syntax of [`DriveFaults::parse`].
    pub const SYNTAX: &'static str = "drop=P, silent=S, over-temperature=S, over-current=S, bus-off=S, hot=S, diverge=S (P a probability, S seconds)";

    /// Faults from `name=value` specs, e.g. `["drop=0.01", "silent=5"]`.
    pub fn parse(specs: &[String]) -> Result<Self, DriveFaultError> {
        let mut f = DriveFaults::default();
        for spec in specs {
            let bad = |why| DriveFaultError {
                spec: spec.clone(),
                why,
            };
            let (name, value) = spec
                .split_once('=')
                .ok_or_else(|| bad(DriveSpecFault::NoValue))?;
            let v: f64 = value
                .trim()
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| bad(DriveSpecFault::NotANumber))?;
            match DriveFault::from_name(name.trim()) {
                Some(DriveFault::Drop) if v > 1.0 => {
                    return Err(bad(DriveSpecFault::NotAProbability));
                }
                Some(DriveFault::Drop) => f.drop = v,
                Some(timed) => {
                    if let Some(onset) = f.onset_mut(timed) {
                        *onset = Some(v);
                    }
                }
                None => return Err(bad(DriveSpecFault::Unknown(name.trim().to_string()))),
            }
        }
        Ok(f)
    }

    /// A warning for each spec written with a fault's old spelling
    /// (`overtemperature=3` for `over-temperature=3`).
    pub fn old_spellings(specs: &[String]) -> Vec<String> {
        specs
            .iter()
            .filter_map(|spec| {
                let name = spec.split_once('=')?.0.trim();
                let fault = DriveFault::from_name(name)?;
                (fault.old_name() == Some(name)).then(|| {
                    format!(
                        "fault {spec:?}: {name:?} is the old spelling of {:?}; write {:?}",
                        fault.name(),
                        spec.replacen(name, fault.name(), 1)
                    )
                })
            })
            .collect()
    }

    /// When a timed fault starts, s (`None` in it: never); `None` for
    /// [`DriveFault::Drop`], a rate with no onset.
    pub fn onset_mut(&mut self, fault: DriveFault) -> Option<&mut Option<f64>> {
        Some(match fault {
            DriveFault::Drop => return None,
            DriveFault::Silent => &mut self.silent_after_s,
            DriveFault::OverTemperature => &mut self.overtemperature_after_s,
            DriveFault::OverCurrent => &mut self.overcurrent_after_s,
            DriveFault::BusOff => &mut self.bus_off_after_s,
            DriveFault::Hot => &mut self.hot_after_s,
            DriveFault::Diverge => &mut self.diverge_after_s,
        })
    }
}

/// What the faults do at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Effects {
    /// The drive sends nothing.
    pub silent: bool,
    /// The bus is off.
    pub bus_off: bool,
}

/// Applies [`DriveFaults`] to a drive as time passes.
#[derive(Clone, Debug)]
pub struct FaultTimeline {
    faults: DriveFaults,
    rng: u64,
    injected: [bool; 4],
}

impl FaultTimeline {
    /// A timeline for `faults`; `seed` draws the lost frames.
    pub fn new(faults: DriveFaults, seed: u64) -> Self {
        Self {
            faults,
            rng: seed | 1,
            injected: [false; 4],
        }
    }

    /// Injects the error codes due by `fault_time_ns` (the time faults are
    /// given in; `None` before it starts, when nothing is due) into `drive`;
    /// returns what holds now.
    pub fn apply(&mut self, drive: &mut Ak60Emulator, fault_time_ns: Option<u64>) -> Effects {
        let t_s = fault_time_ns.map_or(f64::NEG_INFINITY, |t| t as f64 * 1e-9);
        let due = |at: Option<f64>| at.is_some_and(|s| t_s >= s);
        if !self.injected[2] && due(self.faults.hot_after_s) {
            self.injected[2] = true;
            drive.overheat(HOT_C);
        }
        if !self.injected[3] && due(self.faults.diverge_after_s) {
            self.injected[3] = true;
            drive.offset_speed(DIVERGE_RAD_S);
        }
        for (i, (at, code)) in [
            (
                self.faults.overtemperature_after_s,
                MotorErrorCode::MotorOverTemperature,
            ),
            (self.faults.overcurrent_after_s, MotorErrorCode::OverCurrent),
        ]
        .into_iter()
        .enumerate()
        {
            if !self.injected[i] && due(at) {
                self.injected[i] = true;
                drive.inject(code);
            }
        }
        Effects {
            silent: due(self.faults.silent_after_s),
            bus_off: due(self.faults.bus_off_after_s),
        }
    }

    /// Whether the next frame from the drive is lost.
    pub fn drops_frame(&mut self) -> bool {
        if self.faults.drop <= 0.0 {
            return false;
        }
        // xorshift64
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        ((self.rng >> 11) as f64 / (1u64 << 53) as f64) < self.faults.drop
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::EmulatorConfig;

    #[test]
    fn faults_parse_and_unknown_ones_are_named() {
        let specs: Vec<String> = vec![
            "drop=0.5".into(),
            "bus-off=2".into(),
            "over-current=1".into(),
        ];
        let f = DriveFaults::parse(&specs).unwrap();
        assert_eq!(f.drop, 0.5);
        assert_eq!(f.bus_off_after_s, Some(2.0));
        assert_eq!(f.overcurrent_after_s, Some(1.0));
        assert!(DriveFaults::old_spellings(&specs).is_empty());
        // The old spellings still read, with a warning naming the new one.
        let old: Vec<String> = vec!["busoff=2".into(), "overcurrent=1".into(), "drop=0.5".into()];
        assert_eq!(DriveFaults::parse(&old).unwrap(), f);
        let warnings = DriveFaults::old_spellings(&old);
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        assert!(warnings[0].contains("\"bus-off=2\""), "{warnings:?}");
        let why = |spec: &str| DriveFaults::parse(&[spec.into()]).unwrap_err().why;
        assert_eq!(why("warp=1"), DriveSpecFault::Unknown("warp".into()));
        assert_eq!(why("drop=2"), DriveSpecFault::NotAProbability);
        assert_eq!(why("silent"), DriveSpecFault::NoValue);
        assert_eq!(why("silent=soon"), DriveSpecFault::NotANumber);
        let e = DriveFaults::parse(&["drop=2".into()]).unwrap_err();
        assert!(
            e.to_string()
                .contains("\"drop=2\": a probability is at most 1"),
            "{e}"
        );
    }

    #[test]
    fn every_fault_has_one_spelling_that_reads_back() {
        for fault in DriveFault::ALL {
            assert_eq!(DriveFault::from_name(fault.name()), Some(fault));
            assert!(
                DriveFaults::SYNTAX.contains(&format!("{fault}=")),
                "{fault}"
            );
        }
        let names: std::collections::HashSet<_> = DriveFault::ALL.map(DriveFault::name).into();
        assert_eq!(names.len(), DriveFault::ALL.len());
    }

    #[test]
    fn error_codes_are_injected_when_due_and_effects_hold_from_then() {
        let mut drive = Ak60Emulator::new(EmulatorConfig::default());
        let mut t = FaultTimeline::new(
            DriveFaults::parse(&["over-current=1".into(), "silent=2".into()]).unwrap(),
            1,
        );
        assert_eq!(t.apply(&mut drive, Some(500_000_000)), Effects::default());
        assert_eq!(drive.error(), MotorErrorCode::None);
        t.apply(&mut drive, Some(1_000_000_000));
        assert_eq!(drive.error(), MotorErrorCode::OverCurrent);
        assert!(t.apply(&mut drive, Some(2_000_000_000)).silent);
        let mut none = FaultTimeline::new(DriveFaults::default(), 1);
        assert!(!(0..100).any(|_| none.drops_frame()));
        let mut all = FaultTimeline::new(
            DriveFaults {
                drop: 1.0,
                ..Default::default()
            },
            1,
        );
        assert!((0..100).all(|_| all.drops_frame()));
    }
}
