//! Faults an emulated drive suffers, on a timeline (seconds from the drive's
//! start when served alone, from the run's start on the emulated profile): what `exohal emulate
//! ak60 --fault` and a profile's `[motor.*.emulator] faults` inject.

use crate::emulator::Ak60Emulator;
use crate::servo::MotorErrorCode;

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

impl DriveFaults {
    /// The syntax of [`DriveFaults::parse`].
    pub const SYNTAX: &'static str = "drop=P, silent=S, overtemperature=S, overcurrent=S, busoff=S, hot=S, diverge=S (P a probability, S seconds)";

    /// Faults from `name=value` specs, e.g. `["drop=0.01", "silent=5"]`.
    pub fn parse(specs: &[String]) -> Result<Self, String> {
        let mut f = DriveFaults::default();
        for spec in specs {
            let bad = |why: &str| format!("fault {spec:?}: {why}; expected {}", Self::SYNTAX);
            let (name, value) = spec.split_once('=').ok_or_else(|| bad("no '='"))?;
            let v: f64 = value
                .trim()
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| bad("not a number >= 0"))?;
            match name.trim() {
                "drop" if v <= 1.0 => f.drop = v,
                "drop" => return Err(bad("a probability is at most 1")),
                "silent" => f.silent_after_s = Some(v),
                "overtemperature" => f.overtemperature_after_s = Some(v),
                "overcurrent" => f.overcurrent_after_s = Some(v),
                "busoff" => f.bus_off_after_s = Some(v),
                "hot" => f.hot_after_s = Some(v),
                "diverge" => f.diverge_after_s = Some(v),
                other => return Err(bad(&format!("unknown fault {other:?}"))),
            }
        }
        Ok(f)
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
        let f = DriveFaults::parse(&["drop=0.5".into(), "busoff=2".into(), "overcurrent=1".into()])
            .unwrap();
        assert_eq!(f.drop, 0.5);
        assert_eq!(f.bus_off_after_s, Some(2.0));
        assert_eq!(f.overcurrent_after_s, Some(1.0));
        assert!(
            DriveFaults::parse(&["warp=1".into()])
                .unwrap_err()
                .contains("warp")
        );
        assert!(
            DriveFaults::parse(&["drop=2".into()])
                .unwrap_err()
                .contains("at most 1")
        );
        assert!(
            DriveFaults::parse(&["silent".into()])
                .unwrap_err()
                .contains("no '='")
        );
    }

    #[test]
    fn error_codes_are_injected_when_due_and_effects_hold_from_then() {
        let mut drive = Ak60Emulator::new(EmulatorConfig::default());
        let mut t = FaultTimeline::new(
            DriveFaults::parse(&["overcurrent=1".into(), "silent=2".into()]).unwrap(),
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
