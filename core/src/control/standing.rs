//! Standing still (docs/design.md §6): the reference `M·sin(φ − π)` keeps
//! swinging while a wearer stands, since φ runs on at the frozen ω: cyclic
//! pulls on a person who is not walking. A leg whose hip angle spans less
//! than `safety.standing_range_rad` over the last `safety.standing_window_ms`
//! is standing; while either leg is, the assistance ramps to zero over
//! `safety.standing_ramp_ms` (and the motors are released at zero), and
//! once both walk again it ramps back up at the same rate. Walking moves a
//! hip by 0.5-1 rad a stride; standing sways it by 0.04-0.09 rad.
//!
//! The span is kept in ten buckets of a tenth of the window each (their
//! minimum and maximum): fixed memory, no allocation. A window with fewer
//! than nine of its ten buckets seen (the first 0.8 s of a run, a gap)
//! decides nothing, and the last decision stands: a run starts assisting,
//! as before, and releases within window + ramp if the wearer stands.

use crate::types::{Leg, TimeNs};

const BUCKETS: usize = 10;

/// One leg's hip angle span over the window.
#[derive(Clone, Copy, Debug)]
struct Span {
    /// Per bucket: its number (time / bucket length), minimum, maximum.
    buckets: [(u64, f64, f64); BUCKETS],
}

impl Span {
    const EMPTY: Span = Span {
        buckets: [(u64::MAX, 0.0, 0.0); BUCKETS],
    };

    fn add(&mut self, bucket: u64, angle: f64) {
        let slot = &mut self.buckets[(bucket % BUCKETS as u64) as usize];
        if slot.0 != bucket {
            *slot = (bucket, angle, angle);
        } else {
            slot.1 = slot.1.min(angle);
            slot.2 = slot.2.max(angle);
        }
    }

    /// The span of the buckets within the window ending at `bucket`, if at
    /// least nine of its ten were seen.
    fn range(&self, bucket: u64) -> Option<f64> {
        let oldest = bucket.saturating_sub(BUCKETS as u64 - 1);
        let (mut seen, mut low, mut high) = (0, f64::INFINITY, f64::NEG_INFINITY);
        for &(b, min, max) in &self.buckets {
            if b != u64::MAX && (oldest..=bucket).contains(&b) {
                seen += 1;
                low = low.min(min);
                high = high.max(max);
            }
        }
        (seen >= BUCKETS - 1).then_some(high - low)
    }
}

/// Whether the wearer stands, and the factor on the assistance it gives.
#[derive(Clone, Copy, Debug)]
pub struct StandingDetector {
    range_rad: f64,
    bucket_ns: u64,
    ramp_ns: u64,
    spans: [Span; 2],
    standing: [bool; 2],
    scale: f64,
    last_ns: Option<TimeNs>,
}

impl StandingDetector {
    /// A detector for a span of `range_rad` over `window_ms`, ramping over
    /// `ramp_ms`; `range_rad` 0 turns it off (the scale stays 1).
    pub fn new(range_rad: f64, window_ms: f64, ramp_ms: f64) -> Self {
        Self {
            range_rad,
            bucket_ns: ((window_ms * 1e6) as u64 / BUCKETS as u64).max(1),
            ramp_ns: (ramp_ms * 1e6) as u64,
            spans: [Span::EMPTY; 2],
            standing: [false; 2],
            scale: 1.0,
            last_ns: None,
        }
    }

    /// Takes one accepted sample of `leg`'s hip angle.
    pub fn sample(&mut self, leg: Leg, t_ns: TimeNs, angle_rad: f64) {
        if self.range_rad <= 0.0 {
            return;
        }
        let bucket = t_ns / self.bucket_ns;
        let span = &mut self.spans[leg.index()];
        span.add(bucket, angle_rad);
        if let Some(range) = span.range(bucket) {
            self.standing[leg.index()] = range < self.range_rad;
        }
    }

    /// Whether either leg stands.
    pub fn standing(&self) -> bool {
        self.standing[0] || self.standing[1]
    }

    /// The factor on the assistance at `t_ns`, `[0, 1]`: toward 0 while
    /// standing, toward 1 while walking, at `1 / ramp` per second.
    pub fn scale(&mut self, t_ns: TimeNs) -> f64 {
        let dt = self.last_ns.map_or(0, |last| t_ns.saturating_sub(last));
        self.last_ns = Some(t_ns);
        let step = if self.ramp_ns == 0 {
            1.0
        } else {
            dt as f64 / self.ramp_ns as f64
        };
        let target = if self.standing() { 0.0 } else { 1.0 };
        self.scale = if target < self.scale {
            (self.scale - step).max(target)
        } else {
            (self.scale + step).min(target)
        };
        self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    /// 100 Hz samples of both hips, `hip(t)` for `seconds`, from `from_s`;
    /// the scale at each tick.
    fn feed(
        d: &mut StandingDetector,
        from_s: f64,
        seconds: f64,
        hip: impl Fn(f64) -> f64,
    ) -> Vec<f64> {
        (0..(seconds * 100.0) as usize)
            .map(|k| {
                let t = from_s + k as f64 * 0.01;
                let t_ns = (t * 1e9) as u64;
                for leg in Leg::BOTH {
                    d.sample(leg, t_ns, hip(t + leg.index() as f64 * 0.5));
                }
                d.scale(t_ns)
            })
            .collect()
    }

    #[test]
    fn standing_releases_within_the_window_and_ramp_and_walking_resumes() {
        let mut d = StandingDetector::new(0.175, 1000.0, 500.0);
        let walk = |t: f64| 0.15 + 0.35 * (TAU * t).sin();
        let sway = |t: f64| 0.05 + 0.04 * (TAU * 0.3 * t).sin();
        let walking = feed(&mut d, 0.0, 10.0, walk);
        assert!(walking.iter().all(|&s| s == 1.0), "walking is never scaled");
        let stood = feed(&mut d, 10.0, 6.0, sway);
        // Zero within window + ramp = 1.5 s of standing, at most 2 s.
        let zero_at = stood.iter().position(|&s| s == 0.0).expect("reaches zero") as f64 * 0.01;
        assert!(zero_at <= 1.6, "zero after {zero_at} s of standing");
        assert!(
            stood[..].windows(2).all(|w| w[1] <= w[0]),
            "ramps down only"
        );
        let resumed = feed(&mut d, 16.0, 3.0, walk);
        let full_at = resumed.iter().position(|&s| s == 1.0).expect("resumes") as f64 * 0.01;
        assert!(
            full_at <= 1.2,
            "full assistance after {full_at} s of walking"
        );
    }

    #[test]
    fn off_or_too_little_seen_decides_nothing() {
        let mut off = StandingDetector::new(0.0, 1000.0, 500.0);
        assert!(feed(&mut off, 0.0, 5.0, |_| 0.1).iter().all(|&s| s == 1.0));
        // Standing from the start: nothing decided before nine tenths of
        // the window were seen (0.8 s of samples).
        let mut d = StandingDetector::new(0.175, 1000.0, 500.0);
        let scales = feed(&mut d, 0.0, 3.0, |_| 0.1);
        assert!(scales[..80].iter().all(|&s| s == 1.0));
        assert_eq!(*scales.last().unwrap(), 0.0);
    }
}
