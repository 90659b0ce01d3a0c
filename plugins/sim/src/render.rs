//! The belt camera's picture of the path ahead, rendered from the path's
//! geometry: treads, risers and level floor seen from a camera at belt
//! height pitched down, with walls on either side, procedural textures and
//! varied lighting.
//!
//! The ground is 2.5-D (its height depends only on the distance along the
//! path), so each pixel's ray is intersected analytically with the tread
//! planes and riser planes in front of the camera, nearest first.

use crate::path::{Path, Segment};
use exohal_hal::ParamError;
use serde::{Deserialize, Serialize};

/// Where the camera sits and how it sees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraGeometry {
    /// Height of the lens above the ground under the walker, m.
    pub height_m: f64,
    /// Downward pitch of the optical axis, degrees.
    pub pitch_deg: f64,
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Vertical field of view, degrees. A frame is rendered at any size with
    /// these two angles, as the controller squashes the C920's 16:9 picture
    /// to the classifier's square input.
    pub vertical_fov_deg: f64,
    /// Width of the walkway between the walls, m (the paper's stairs: 1.2).
    pub walkway_m: f64,
}

impl Default for CameraGeometry {
    /// A Logitech C920 on the front of the belt, 1 m up, pitched 40° down.
    /// Its lens sees 78° diagonally, 70.4° × 43.3° over the 16:9 sensor, so
    /// the bottom of the picture is the ground 0.54 m ahead
    /// ([`CameraGeometry::nearest_ground_m`]).
    fn default() -> Self {
        Self {
            height_m: 1.0,
            pitch_deg: 40.0,
            fov_deg: 70.4,
            vertical_fov_deg: 43.3,
            walkway_m: 1.2,
        }
    }
}

impl CameraGeometry {
    /// How far ahead the bottom edge of the picture meets level ground, m:
    /// `height / tan(pitch + vertical_fov / 2)`; nearer ground is out of
    /// view. 0 when the bottom edge looks straight down or behind, infinite
    /// when it looks at or above the horizon.
    pub fn nearest_ground_m(&self) -> f64 {
        let lowest = (self.pitch_deg + self.vertical_fov_deg / 2.0).to_radians();
        if lowest >= std::f64::consts::FRAC_PI_2 {
            0.0
        } else if lowest <= 0.0 {
            f64::INFINITY
        } else {
            self.height_m / lowest.tan()
        }
    }

    /// Checks every value, naming the first key out of range.
    pub fn check(&self) -> Result<(), ParamError> {
        let values = [
            self.height_m,
            self.pitch_deg,
            self.fov_deg,
            self.vertical_fov_deg,
            self.walkway_m,
        ];
        for ((key, low, high), value) in Self::RANGES.iter().zip(values) {
            if !(*low..=*high).contains(&value) {
                return Err(ParamError::new(
                    *key,
                    format!("a number in [{low}, {high}]"),
                    value,
                ));
            }
        }
        Ok(())
    }

    /// Each field's range: (key, least, greatest), as the plugin's schema
    /// declares them.
    pub const RANGES: [(&'static str, f64, f64); 5] = [
        ("height_m", 0.1, 3.0),
        ("pitch_deg", -30.0, 90.0),
        ("fov_deg", 1.0, 170.0),
        ("vertical_fov_deg", 1.0, 170.0),
        ("walkway_m", 0.3, 20.0),
    ];
}

/// A horizontal tread or floor piece `[x0, x1)` at height `z`.
#[derive(Clone, Copy, Debug)]
struct Tread {
    x0: f64,
    x1: f64,
    z: f64,
    /// Which segment it belongs to (textures vary per segment).
    segment: usize,
}

/// The surfaces of the path, as treads; risers join consecutive treads.
#[derive(Clone, Debug)]
pub struct Scene {
    treads: Vec<Tread>,
    seed: u64,
}

fn hash(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    x ^ (x >> 33)
}

fn unit(x: u64) -> f64 {
    (hash(x) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise on a 2-D lattice, in [0, 1].
fn noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let at = |dx: i64, dy: i64| {
        unit(
            seed ^ ((xi as i64 + dx) as u64).wrapping_mul(0x9e37_79b9)
                ^ ((yi as i64 + dy) as u64).wrapping_mul(0x85eb_ca6b),
        )
    };
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let top = at(0, 0) + (at(1, 0) - at(0, 0)) * sx;
    let bottom = at(0, 1) + (at(1, 1) - at(0, 1)) * sx;
    top + (bottom - top) * sy
}

impl Scene {
    /// The surfaces of `path`; `seed` picks the textures and lighting.
    pub fn new(path: &Path, seed: u64) -> Self {
        let mut treads = Vec::new();
        let mut x = 0.0;
        let mut z = 0.0;
        for (segment, s) in path.segments().iter().enumerate() {
            match *s {
                Segment::Level { length_m } => {
                    treads.push(Tread {
                        x0: x,
                        x1: x + length_m,
                        z,
                        segment,
                    });
                    x += length_m;
                }
                Segment::StairsUp {
                    steps,
                    rise_m,
                    tread_m,
                }
                | Segment::StairsDown {
                    steps,
                    rise_m,
                    tread_m,
                } => {
                    let up = matches!(s, Segment::StairsUp { .. });
                    for _ in 0..steps {
                        z += if up { rise_m } else { -rise_m };
                        treads.push(Tread {
                            x0: x,
                            x1: x + tread_m,
                            z,
                            segment,
                        });
                        x += tread_m;
                    }
                }
            }
        }
        Self { treads, seed }
    }

    /// Height of the ground at distance `x`, m.
    pub fn height_at(&self, x: f64) -> f64 {
        let i = self
            .treads
            .partition_point(|t| t.x1 <= x)
            .min(self.treads.len().saturating_sub(1));
        self.treads.get(i).map_or(0.0, |t| t.z)
    }

    /// Renders the view from distance `at_m` into `rgb` (`width × height × 3`
    /// bytes, row-major). `frame` varies the lighting flicker and the noise.
    pub fn render(
        &self,
        at_m: f64,
        geometry: &CameraGeometry,
        width: usize,
        height: usize,
        frame: u64,
        rgb: &mut Vec<u8>,
    ) {
        rgb.clear();
        rgb.resize(width * height * 3, 0);
        let eye_z = self.height_at(at_m) + geometry.height_m;
        let pitch = geometry.pitch_deg.to_radians();
        let focal_x = (width as f64 / 2.0) / (geometry.fov_deg.to_radians() / 2.0).tan();
        let focal_y = (height as f64 / 2.0) / (geometry.vertical_fov_deg.to_radians() / 2.0).tan();
        let (sp, cp) = pitch.sin_cos();
        // Lighting of this stretch: a slow change along the path, and flicker.
        let light = 0.75
            + 0.35 * noise(self.seed ^ 0x11, at_m / 15.0, 0.0)
            + 0.03 * (unit(self.seed ^ frame) - 0.5);
        let sun = noise(self.seed ^ 0x22, at_m / 40.0, 1.0) * 0.6 + 0.4;
        let first = self.treads.partition_point(|t| t.x1 <= at_m);
        let last = self
            .treads
            .partition_point(|t| t.x0 <= at_m + 12.0)
            .min(self.treads.len());
        let half = geometry.walkway_m / 2.0;
        let shade = [
            light * (1.0 - 0.05 * sun),
            light * (1.0 - 0.05 * sun),
            light * (0.9 + 0.1 * sun),
        ];
        let render_rows = |rows: std::ops::Range<usize>, out: &mut [u8]| {
            for (k, row) in rows.enumerate() {
                for col in 0..width {
                    // Camera frame: x forward, y left, z up; pitched down.
                    let u = (col as f64 + 0.5 - width as f64 / 2.0) / focal_x;
                    let v = (row as f64 + 0.5 - height as f64 / 2.0) / focal_y;
                    let (dx, dy, dz) = (cp - v * sp, -u, -sp - v * cp);
                    let color = self.trace(at_m, eye_z, (dx, dy, dz), first, last, half, frame);
                    let i = (k * width + col) * 3;
                    for c in 0..3 {
                        out[i + c] = (color[c] * shade[c] * 255.0).clamp(0.0, 255.0) as u8;
                    }
                }
            }
        };
        // Two halves on two threads: every pixel depends on its ray alone,
        // so the picture is the same however it is split.
        let split = height / 2;
        let (top, bottom) = rgb.split_at_mut(split * width * 3);
        std::thread::scope(|scope| {
            scope.spawn(|| render_rows(0..split, top));
            render_rows(split..height, bottom);
        });
    }

    #[allow(clippy::too_many_arguments)]
    fn trace(
        &self,
        x0: f64,
        z0: f64,
        d: (f64, f64, f64),
        first: usize,
        last: usize,
        half: f64,
        frame: u64,
    ) -> [f64; 3] {
        let (dx, dy, dz) = d;
        let mut best: Option<(f64, usize, bool)> = None; // (t, tread, riser)
        let mut previous_z = self.height_at(x0);
        for i in first..last {
            let t = &self.treads[i];
            // Riser at the tread's front edge, between the previous height and this one.
            if dx > 1e-9 && t.x0 > x0 && (t.z - previous_z).abs() > 1e-6 {
                let s = (t.x0 - x0) / dx;
                let z = z0 + s * dz;
                let (lo, hi) = if t.z > previous_z {
                    (previous_z, t.z)
                } else {
                    (t.z, previous_z)
                };
                if s > 0.0 && z >= lo && z <= hi && best.is_none_or(|b| s < b.0) {
                    best = Some((s, i, true));
                }
            }
            if dz < -1e-9 {
                let s = (t.z - z0) / dz;
                let x = x0 + s * dx;
                if s > 0.0 && x >= t.x0.max(x0) && x < t.x1 && best.is_none_or(|b| s < b.0) {
                    best = Some((s, i, false));
                }
            }
            previous_z = t.z;
            if best.is_some_and(|b| x0 + b.0 * dx < t.x1) {
                break;
            }
        }
        let Some((s, i, riser)) = best else {
            // Nothing in range: the far end of the corridor.
            return [0.35, 0.36, 0.38];
        };
        let tread = &self.treads[i];
        let (x, y, z) = (x0 + s * dx, s * dy, z0 + s * dz);
        let segment_seed = hash(self.seed ^ ((tread.segment as u64 + 1) * 0x2545_f491));
        if y.abs() > half {
            // A wall: plaster with a little texture, shared by every class.
            let n = noise(segment_seed ^ 3, x * 8.0, z * 8.0);
            let base = 0.62 + 0.12 * unit(segment_seed ^ 4);
            return [base + 0.05 * n, base + 0.04 * n, base - 0.02 + 0.05 * n];
        }
        // Floor and stair materials come from one shared palette, chosen per
        // segment, so only the geometry tells stairs from level ground.
        let palette = [
            [0.55, 0.45, 0.35],
            [0.5, 0.5, 0.52],
            [0.42, 0.3, 0.22],
            [0.6, 0.58, 0.5],
            [0.35, 0.38, 0.42],
        ];
        let material = palette[(segment_seed % palette.len() as u64) as usize];
        let scale = 4.0 + 10.0 * unit(segment_seed ^ 5);
        let (a, b) = if riser { (y, z) } else { (x, y) };
        let grain = noise(segment_seed ^ 6, a * scale, b * scale);
        let tiles = if (segment_seed >> 8).is_multiple_of(2) {
            // Tiles with grout lines.
            let gx = (a * 3.0).fract().abs();
            let gy = (b * 3.0).fract().abs();
            if gx < 0.04 || gy < 0.04 { 0.7 } else { 1.0 }
        } else {
            1.0
        };
        let speckle = 0.04
            * (unit(segment_seed ^ frame.wrapping_mul(31) ^ ((a * 997.0) as i64 as u64)) - 0.5);
        // Risers face the camera and are lit less than treads; edges of treads
        // catch a highlight.
        let light = if riser { 0.72 } else { 1.0 };
        let nosing = if !riser && (x - tread.x0) < 0.02 && tread.x0 > x0 {
            1.15
        } else {
            1.0
        };
        let k = light * nosing * tiles * (0.85 + 0.3 * grain) + speckle;
        [material[0] * k, material[1] * k, material[2] * k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_row_brightness(rgb: &[u8], width: usize, row: usize) -> f64 {
        let r = &rgb[row * width * 3..(row + 1) * width * 3];
        r.iter().map(|&b| b as f64).sum::<f64>() / r.len() as f64
    }

    #[test]
    fn renders_a_full_frame_and_stairs_look_different_from_level_ground() {
        let path = Path::paper_protocol();
        let scene = Scene::new(&path, 7);
        let mut level = Vec::new();
        let mut stairs = Vec::new();
        let g = CameraGeometry::default();
        scene.render(5.0, &g, 64, 64, 0, &mut level);
        scene.render(16.5, &g, 64, 64, 0, &mut stairs);
        assert_eq!(level.len(), 64 * 64 * 3);
        // Risers break the picture into bands: the row-to-row brightness of
        // stairs varies far more than that of a level floor.
        let variation = |img: &[u8]| {
            let rows: Vec<f64> = (0..64).map(|r| mean_row_brightness(img, 64, r)).collect();
            rows.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>()
        };
        assert!(
            variation(&stairs) > 1.5 * variation(&level),
            "{} vs {}",
            variation(&stairs),
            variation(&level)
        );
        assert!(level.iter().any(|&b| b > 40), "not black");
    }

    #[test]
    fn the_default_mount_sees_the_ground_from_0_54_m_ahead() {
        let g = CameraGeometry::default();
        // 1 m / tan(40° + 21.65°)
        assert!(
            (g.nearest_ground_m() - 0.539).abs() < 0.002,
            "{}",
            g.nearest_ground_m()
        );
        let steep = CameraGeometry {
            pitch_deg: 80.0,
            ..g
        };
        assert_eq!(steep.nearest_ground_m(), 0.0);
        let up = CameraGeometry {
            pitch_deg: -25.0,
            ..g
        };
        assert_eq!(up.nearest_ground_m(), f64::INFINITY);
        assert_eq!(g.check(), Ok(()));
        let flat = CameraGeometry {
            vertical_fov_deg: 0.0,
            ..g
        };
        assert_eq!(
            flat.check(),
            Err(ParamError::new(
                "vertical_fov_deg",
                "a number in [1, 170]",
                0
            ))
        );
    }

    #[test]
    fn heights_follow_the_stairs() {
        let path = Path::paper_protocol();
        let scene = Scene::new(&path, 1);
        assert_eq!(scene.height_at(1.0), 0.0);
        let top = path.segment_start_m(16) + 1.0; // the 150 m of level ground at the top
        assert!((scene.height_at(top) - 88.0 * 0.18).abs() < 1e-9);
        assert!(scene.height_at(path.length_m() - 1.0).abs() < 1e-9);
    }
}
