//! Maximum hip extension found on the hip angle itself: the lowest point of
//! each cycle, confirmed once the angle has risen clear of it.
//!
//! [`PhaseEstimator`](super::PhaseEstimator) detects step starts from the
//! phase; this detector is its independent witness. It is a peak-valley
//! tracker with hysteresis (a zigzag): a minimum is confirmed when θ has risen
//! [`ExtensionDetector::HYSTERESIS_FRACTION`] of the motion amplitude above
//! it, and the next minimum is looked for only after θ has fallen as far below
//! a maximum. It needs no running mean, so it keeps counting cycles when the
//! offset and range of the hip motion change within a stride (a stair flight
//! begins or ends), where mean-crossing detectors lose a cycle to the lagging
//! mean. Bumps smaller than the hysteresis (heel strike, doubled valleys) do
//! not count.

use crate::types::TimeNs;

/// What the tracker is looking for next.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Seeking {
    /// Nothing yet (not walking): the next sample starts a valley search.
    Nothing,
    /// The lowest point since the last confirmed maximum.
    Minimum { theta_rad: f64, at_ns: TimeNs },
    /// The highest point since the last confirmed minimum.
    Maximum { theta_rad: f64 },
}

/// Peak-valley tracker of one leg's hip angle, see the module doc.
#[derive(Clone, Copy, Debug)]
pub struct ExtensionDetector {
    seeking: Seeking,
}

impl Default for ExtensionDetector {
    fn default() -> Self {
        Self::new()
    }
}

impl ExtensionDetector {
    /// Rise above a minimum (fall below a maximum) that confirms it, as a
    /// fraction of the motion amplitude `√2·RMS(θ − θ̄)` (for a sinusoid, half
    /// its peak-to-peak range, so a quarter of the range).
    pub const HYSTERESIS_FRACTION: f64 = 0.9;

    /// A detector that has seen nothing.
    pub const fn new() -> Self {
        Self {
            seeking: Seeking::Nothing,
        }
    }

    /// Forgets the search; the next sample starts afresh.
    pub fn reset(&mut self) {
        self.seeking = Seeking::Nothing;
    }

    /// Takes the hip angle `theta_rad` at `t_ns` with the current motion
    /// amplitude, rad. Returns the time of a minimum confirmed by this sample.
    /// The first minimum after a reset may be where the search began rather
    /// than a true valley; callers count cycles between confirmations.
    pub fn update(&mut self, t_ns: TimeNs, theta_rad: f64, amplitude_rad: f64) -> Option<TimeNs> {
        let hysteresis = Self::HYSTERESIS_FRACTION * amplitude_rad;
        match self.seeking {
            Seeking::Nothing => {
                self.seeking = Seeking::Minimum {
                    theta_rad,
                    at_ns: t_ns,
                };
                None
            }
            Seeking::Minimum {
                theta_rad: lowest,
                at_ns,
            } => {
                if theta_rad < lowest {
                    self.seeking = Seeking::Minimum {
                        theta_rad,
                        at_ns: t_ns,
                    };
                    None
                } else if theta_rad > lowest + hysteresis {
                    self.seeking = Seeking::Maximum { theta_rad };
                    Some(at_ns)
                } else {
                    None
                }
            }
            Seeking::Maximum { theta_rad: highest } => {
                if theta_rad > highest {
                    self.seeking = Seeking::Maximum { theta_rad };
                } else if theta_rad < highest - hysteresis {
                    self.seeking = Seeking::Minimum {
                        theta_rad,
                        at_ns: t_ns,
                    };
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn minima(signal: impl Fn(f64) -> f64, amplitude: f64, seconds: f64) -> Vec<f64> {
        let mut detector = ExtensionDetector::new();
        (0..(seconds * 100.0) as u64)
            .filter_map(|k| {
                let t = k as f64 / 100.0;
                detector.update(k * 10_000_000, signal(t), amplitude)
            })
            .map(|ns| ns as f64 * 1e-9)
            .collect()
    }

    #[test]
    fn finds_each_valley_of_a_sinusoid_once() {
        // The search starts at t = 0 on a rising flank, which it reports
        // first; then the minima of sin(2π t), at t = 0.75 + k.
        let found = minima(|t| (TAU * t).sin(), 1.0, 5.0);
        assert_eq!(found.len(), 6, "{found:?}");
        assert_eq!(found[0], 0.0);
        for (k, t) in found.iter().skip(1).enumerate() {
            assert!((t - (0.75 + k as f64)).abs() < 0.011, "{found:?}");
        }
    }

    #[test]
    fn a_bump_in_the_valley_smaller_than_the_hysteresis_does_not_count() {
        // A doubled valley: a bump of 0.3 at the bottom of a 1.0-amplitude swing.
        let doubled = |t: f64| (TAU * t).sin() + 0.3 * (-((t.fract() - 0.75) / 0.03).powi(2)).exp();
        let found = minima(doubled, 1.0, 6.5);
        assert_eq!(found.len(), 7, "{found:?}");
    }

    #[test]
    fn keeps_counting_when_offset_and_range_jump() {
        // Three cycles around 0.5 rad with range ±0.5 and a period of 1 s,
        // then, continuing from t = 3 s, cycles around 0.1 rad with range
        // ±0.4 and a period of 1.5 s: a mean-crossing detector loses a cycle
        // here, this one finds every valley.
        let signal = |t: f64| {
            if t < 3.0 {
                0.5 + 0.5 * (TAU * t).sin()
            } else {
                0.1 + 0.4 * (TAU * (t - 3.0) / 1.5 + TAU / 4.0).sin()
            }
        };
        let found = minima(signal, 0.3, 7.5);
        let expected = [0.0, 0.75, 1.75, 2.75, 3.75, 5.25, 6.75];
        assert_eq!(found.len(), expected.len(), "{found:?}");
        for (t, e) in found.iter().zip(expected) {
            assert!((t - e).abs() < 0.011, "{found:?}");
        }
    }
}
