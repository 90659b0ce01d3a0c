//! Causal cubic-spline smoothing of the reference: θr sampled at the
//! reference rate becomes θref, continuous in value and slope, at whatever
//! rate the low-level loop evaluates it.
//!
//! The knots are the θr samples, each with the backward-difference slope
//! `m_k = (θr_k − θr_{k−1}) / (t_k − t_{k−1})`: no future sample is used. When
//! a knot arrives at `t_k`, a cubic Hermite segment starts from θref's own
//! value and slope at `t_k` and reaches the knot's value and slope one
//! reference period `T` later. With evenly spaced knots this is exactly the C¹
//! Hermite spline through the knots, delayed by one period (`θref(t) =
//! H(t − T)`); with jittered knots it stays C¹ by construction, because every
//! segment starts where the last one was. Past a segment's end θref continues
//! along its end slope until the next knot.

use crate::types::{NS_PER_S, TimeNs};

/// The causal spline, see the module doc.
#[derive(Clone, Debug)]
pub struct CausalSpline {
    period_s: f64,
    /// Latest knot: time and value.
    knot: Option<(TimeNs, f64)>,
    segment: Segment,
}

#[derive(Clone, Copy, Debug)]
struct Segment {
    start_ns: TimeNs,
    duration_s: f64,
    y0: f64,
    v0: f64,
    y1: f64,
    v1: f64,
}

impl Segment {
    fn hold(t_ns: TimeNs, value: f64) -> Self {
        Self {
            start_ns: t_ns,
            duration_s: 1.0,
            y0: value,
            v0: 0.0,
            y1: value,
            v1: 0.0,
        }
    }

    /// Value and slope at `t_ns`.
    fn eval(&self, t_ns: TimeNs) -> (f64, f64) {
        let elapsed = t_ns.saturating_sub(self.start_ns) as f64 / NS_PER_S;
        let d = self.duration_s;
        if elapsed >= d {
            return (self.y1 + self.v1 * (elapsed - d), self.v1);
        }
        // Cubic Hermite basis on s = elapsed / d.
        let s = elapsed / d;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        let value = h00 * self.y0 + h10 * d * self.v0 + h01 * self.y1 + h11 * d * self.v1;
        let slope = ((6.0 * s2 - 6.0 * s) * self.y0
            + (3.0 * s2 - 4.0 * s + 1.0) * d * self.v0
            + (-6.0 * s2 + 6.0 * s) * self.y1
            + (3.0 * s2 - 2.0 * s) * d * self.v1)
            / d;
        (value, slope)
    }
}

impl CausalSpline {
    /// A spline whose knots come every `period_s` seconds, holding `0`.
    pub fn new(period_s: f64) -> Self {
        Self {
            period_s,
            knot: None,
            segment: Segment::hold(0, 0.0),
        }
    }

    /// The reference period `T`, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Holds `value` from `t_ns` on and forgets earlier knots.
    pub fn reset(&mut self, t_ns: TimeNs, value: f64) {
        self.knot = Some((t_ns, value));
        self.segment = Segment::hold(t_ns, value);
    }

    /// Adds the knot θr(`t_ns`) = `value`. A non-finite value, or a time not
    /// after the previous knot, is ignored.
    pub fn push(&mut self, t_ns: TimeNs, value: f64) {
        if !value.is_finite() {
            return;
        }
        let Some((t_prev, y_prev)) = self.knot else {
            self.reset(t_ns, value);
            return;
        };
        if t_ns <= t_prev {
            return;
        }
        let slope = (value - y_prev) / ((t_ns - t_prev) as f64 / NS_PER_S);
        let (y0, v0) = self.segment.eval(t_ns);
        self.segment = Segment {
            start_ns: t_ns,
            duration_s: self.period_s,
            y0,
            v0,
            y1: value,
            v1: slope,
        };
        self.knot = Some((t_ns, value));
    }

    /// θref and its slope (rad, rad/s) at `t_ns`.
    pub fn eval(&self, t_ns: TimeNs) -> (f64, f64) {
        self.segment.eval(t_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ramp_comes_out_delayed_by_one_period() {
        let mut s = CausalSpline::new(0.01);
        for k in 0..50u64 {
            let t = k * 10_000_000;
            s.push(t, 2.0 * k as f64 * 0.01);
            let (y, v) = s.eval(t);
            if k >= 2 {
                assert!(
                    (y - 2.0 * (k as f64 - 1.0) * 0.01).abs() < 1e-12,
                    "k {k}: {y}"
                );
                assert!((v - 2.0).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn between_knots_it_interpolates_smoothly() {
        let mut s = CausalSpline::new(0.01);
        s.push(0, 0.0);
        s.push(10_000_000, 1.0);
        let (y_mid, _) = s.eval(15_000_000);
        assert!(y_mid > 0.0 && y_mid < 1.0);
        let (y_end, v_end) = s.eval(20_000_000);
        assert!((y_end - 1.0).abs() < 1e-12 && (v_end - 100.0).abs() < 1e-9);
    }
}
