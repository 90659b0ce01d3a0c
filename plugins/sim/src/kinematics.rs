//! Hip flexion over one stride for each terrain, shaped after the sagittal
//! hip angles Riener et al. (2002) report for level walking, stair ascent and
//! stair descent: asymmetric swing and stance, a loading-response bump after
//! heel strike, a flat, slightly doubled valley at maximum extension near
//! toe-off, and a far larger range of motion going up stairs.
//!
//! A template is a periodic C¹ curve (Catmull-Rom through keyframes) of the
//! stride fraction from heel strike (0) to the next heel strike of the same
//! leg (1), in degrees, flexion positive.

use exohal_core::Terrain;

/// Keyframes (stride fraction, hip flexion in degrees), first and last equal.
type Keys = &'static [(f64, f64)];

const LEVEL: Keys = &[
    (0.00, 27.0),
    (0.05, 28.5),
    (0.12, 24.0),
    (0.30, 9.0),
    (0.48, -6.5),
    (0.53, -8.0),
    (0.56, -7.6),
    (0.60, -8.4),
    (0.66, -3.0),
    (0.76, 14.0),
    (0.86, 29.0),
    (0.92, 30.0),
    (1.00, 27.0),
];

const ASCENT: Keys = &[
    (0.00, 58.0),
    (0.06, 59.0),
    (0.20, 45.0),
    (0.40, 20.0),
    (0.55, 6.0),
    (0.60, 5.0),
    (0.64, 6.5),
    (0.72, 24.0),
    (0.82, 52.0),
    (0.90, 64.0),
    (0.95, 62.5),
    (1.00, 58.0),
];

const DESCENT: Keys = &[
    (0.00, 22.0),
    (0.08, 27.0),
    (0.18, 24.0),
    (0.35, 14.0),
    (0.50, 6.5),
    (0.55, 5.5),
    (0.58, 6.0),
    (0.62, 5.0),
    (0.72, 16.0),
    (0.84, 32.0),
    (0.91, 33.0),
    (1.00, 22.0),
];

/// The hip-angle template of `terrain`.
pub fn template(terrain: Terrain) -> Template {
    Template {
        keys: match terrain {
            Terrain::LevelGround => LEVEL,
            Terrain::InclineStairs => ASCENT,
            Terrain::DeclineStairs => DESCENT,
        },
    }
}

/// One terrain's stride curve.
#[derive(Clone, Copy, Debug)]
pub struct Template {
    keys: Keys,
}

impl Template {
    /// Hip flexion at stride fraction `p` (wrapped into [0, 1)), degrees.
    pub fn at(&self, p: f64) -> f64 {
        let p = p.rem_euclid(1.0);
        let k = self.keys;
        let n = k.len() - 1; // the last key repeats the first
        let i = k.partition_point(|&(x, _)| x <= p).clamp(1, n) - 1;
        let (x0, y0) = k[i];
        let (x1, y1) = k[i + 1];
        let slope = |j: usize| {
            // Centred difference with the periodic neighbours.
            let (xa, ya) = if j == 0 {
                (k[n - 1].0 - 1.0, k[n - 1].1)
            } else {
                k[j - 1]
            };
            let (xb, yb) = if j == n {
                (k[1].0 + 1.0, k[1].1)
            } else {
                k[j + 1]
            };
            (yb - ya) / (xb - xa)
        };
        let (m0, m1) = (slope(i), slope(i + 1));
        let h = x1 - x0;
        let s = (p - x0) / h;
        let (s2, s3) = (s * s, s * s * s);
        (2.0 * s3 - 3.0 * s2 + 1.0) * y0
            + (s3 - 2.0 * s2 + s) * h * m0
            + (-2.0 * s3 + 3.0 * s2) * y1
            + (s3 - s2) * h * m1
    }

    /// Mean over the stride, degrees.
    pub fn mean(&self) -> f64 {
        (0..200).map(|i| self.at(i as f64 / 200.0)).sum::<f64>() / 200.0
    }

    /// Stride fraction of maximum extension (the lowest point).
    pub fn maximum_extension(&self) -> f64 {
        let (mut best, mut at) = (f64::INFINITY, 0.0);
        for i in 0..1000 {
            let p = i as f64 / 1000.0;
            let y = self.at(p);
            if y < best {
                (best, at) = (y, p);
            }
        }
        at
    }

    /// Range of motion (max − min), degrees.
    pub fn range(&self) -> f64 {
        let values: Vec<f64> = (0..500).map(|i| self.at(i as f64 / 500.0)).collect();
        values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - values.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_are_periodic_and_continuous() {
        for t in Terrain::ALL {
            let tpl = template(t);
            assert!((tpl.at(0.0) - tpl.at(1.0 - 1e-9)).abs() < 1e-6, "{t}");
            for i in 0..1000 {
                let p = i as f64 / 1000.0;
                assert!(
                    (tpl.at(p + 1e-4) - tpl.at(p)).abs() < 0.05,
                    "{t} jumps at {p}"
                );
            }
        }
    }

    #[test]
    fn ascent_flexes_far_more_and_extension_comes_near_toe_off() {
        let (level, up, down) = (
            template(Terrain::LevelGround),
            template(Terrain::InclineStairs),
            template(Terrain::DeclineStairs),
        );
        assert!(
            up.range() > level.range() + 15.0,
            "{} vs {}",
            up.range(),
            level.range()
        );
        assert!(up.mean() > level.mean() + 15.0);
        assert!(down.range() < level.range());
        for tpl in [level, up, down] {
            let p = tpl.maximum_extension();
            assert!((0.5..0.66).contains(&p), "maximum extension at {p}");
        }
    }
}
