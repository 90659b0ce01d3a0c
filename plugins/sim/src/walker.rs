//! A walker along a [`Path`]: cadence and stride length per terrain,
//! step-to-step variability, stops and restarts, both hips in anti-phase,
//! all from one seed.
//!
//! Time advances through [`Walker::advance_to`]; the kinematics are clean
//! (sensor noise belongs to the simulated IMU). Each leg's stride runs from
//! its heel strike to its next one; the stride's terrain is the terrain a
//! quarter stride ahead of the walker when it starts (where that foot's
//! stance is), and consecutive strides blend smoothly (smoothstep over the
//! stride), so the hip angle is continuous across terrain changes.

use crate::kinematics::template;
use crate::path::Path;
use exohal_core::{Leg, Terrain};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// A pause in the walk.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stop {
    /// Distance along the path where the walker stops, m.
    pub at_m: f64,
    /// How long it stands, s.
    pub duration_s: f64,
}

/// How the walker walks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkerConfig {
    /// Walking speed on level ground, m/s.
    pub level_speed_m_s: f64,
    /// Stride frequency on level ground, Hz (one stride = two steps).
    pub level_stride_hz: f64,
    /// Stride frequency going up stairs, Hz (one stride = two stairs).
    pub ascent_stride_hz: f64,
    /// Stride frequency going down stairs, Hz.
    pub descent_stride_hz: f64,
    /// Relative step-to-step scatter of the stride period (standard deviation).
    pub period_scatter: f64,
    /// Relative step-to-step scatter of the hip range of motion.
    pub amplitude_scatter: f64,
    /// Hip flexion while standing, degrees.
    pub standing_deg: f64,
    /// Pauses along the way.
    pub stops: Vec<Stop>,
    /// Changes of pace: from each `at_m` on, cadence (and level walking
    /// speed) is the default times `factor`.
    pub pace_changes: Vec<PaceChange>,
}

/// A change of pace along the walk.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaceChange {
    /// Distance along the path where the new pace starts, m.
    pub at_m: f64,
    /// Cadence relative to the configured one (1 = as configured).
    pub factor: f64,
}

impl Default for WalkerConfig {
    fn default() -> Self {
        Self {
            level_speed_m_s: 0.95,
            level_stride_hz: 0.9,
            ascent_stride_hz: 0.65,
            descent_stride_hz: 0.75,
            period_scatter: 0.03,
            amplitude_scatter: 0.04,
            standing_deg: 4.0,
            stops: Vec::new(),
            pace_changes: Vec::new(),
        }
    }
}

/// One leg's current and previous stride.
#[derive(Clone, Copy, Debug)]
struct Stride {
    index: i64,
    terrain: Terrain,
    amplitude: f64,
}

/// The walker's state at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkerSample {
    /// Time, s.
    pub t_s: f64,
    /// Distance walked along the path, m.
    pub distance_m: f64,
    /// Hip flexion per leg, degrees.
    pub hip_deg: [f64; 2],
    /// Hip flexion velocity per leg, degrees per second.
    pub hip_velocity_deg_s: [f64; 2],
    /// Terrain of each leg's current stride.
    pub stride_terrain: [Terrain; 2],
    /// Index of each leg's current stride.
    pub stride_index: [i64; 2],
    /// Whether the walker is standing still.
    pub standing: bool,
    /// Whether the walker reached the end of the path.
    pub finished: bool,
}

/// The walker, see the module doc.
#[derive(Clone, Debug)]
pub struct Walker {
    path: Path,
    config: WalkerConfig,
    rng: StdRng,
    normal: Normal<f64>,
    t_s: f64,
    /// Stride clock of the left leg, in strides; the right leg is half a
    /// stride behind.
    cycles: f64,
    distance_m: f64,
    /// Period factor of the current stride (1 + scatter).
    period_factor: f64,
    strides: [[Stride; 2]; 2],
    stops_done: usize,
    /// (start, end) of the stop in progress, s.
    standing: Option<(f64, f64)>,
    /// Hip angles when the last stop began, and when the stride resumed.
    frozen_deg: [f64; 2],
    resumed_at_s: Option<f64>,
    /// Mean of each terrain's template, degrees (indexed by terrain).
    template_means: [f64; 3],
}

/// Seconds over which the hips settle into standing and back.
const SETTLE_S: f64 = 0.35;

impl Walker {
    /// A walker at the start of `path`, standing at time 0, about to walk.
    pub fn new(path: Path, config: WalkerConfig, seed: u64) -> Self {
        let mut stops = config.stops.clone();
        stops.sort_by(|a, b| a.at_m.total_cmp(&b.at_m));
        let config = WalkerConfig { stops, ..config };
        let mut walker = Self {
            path,
            config,
            rng: StdRng::seed_from_u64(seed),
            normal: Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!("unit normal")),
            t_s: 0.0,
            cycles: 0.0,
            distance_m: 0.0,
            period_factor: 1.0,
            strides: [[Stride {
                index: -1,
                terrain: Terrain::LevelGround,
                amplitude: 1.0,
            }; 2]; 2],
            stops_done: 0,
            standing: None,
            frozen_deg: [0.0; 2],
            resumed_at_s: None,
            template_means: Terrain::ALL.map(|t| template(t).mean()),
        };
        for leg in Leg::BOTH {
            walker.begin_stride(leg, 0);
            walker.begin_stride(leg, 0);
        }
        walker
    }

    /// The path walked.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The configuration.
    pub fn config(&self) -> &WalkerConfig {
        &self.config
    }

    fn gaussian(&mut self) -> f64 {
        self.normal.sample(&mut self.rng)
    }

    fn stride_length_m(&self, terrain: Terrain) -> f64 {
        match terrain {
            Terrain::LevelGround => self.config.level_speed_m_s / self.config.level_stride_hz,
            // Two stairs per stride; the tread comes from the segment.
            _ => {
                let seg = self.path.segments()[self.path.position(self.distance_m).segment];
                match seg {
                    crate::path::Segment::StairsUp { tread_m, .. }
                    | crate::path::Segment::StairsDown { tread_m, .. } => 2.0 * tread_m,
                    crate::path::Segment::Level { .. } => {
                        self.config.level_speed_m_s / self.config.level_stride_hz
                    }
                }
            }
        }
    }

    /// The pace factor in force at the walker's distance.
    fn pace(&self) -> f64 {
        self.config
            .pace_changes
            .iter()
            .filter(|c| c.at_m <= self.distance_m)
            .max_by(|a, b| a.at_m.total_cmp(&b.at_m))
            .map_or(1.0, |c| c.factor.clamp(0.3, 3.0))
    }

    fn stride_hz(&self, terrain: Terrain) -> f64 {
        let base = match terrain {
            Terrain::LevelGround => self.config.level_stride_hz,
            Terrain::InclineStairs => self.config.ascent_stride_hz,
            Terrain::DeclineStairs => self.config.descent_stride_hz,
        };
        base * self.pace()
    }

    fn begin_stride(&mut self, leg: Leg, index: i64) {
        let ahead = 0.25 * self.stride_length_m(self.path.terrain_at(self.distance_m));
        let terrain = self.path.terrain_at(self.distance_m + ahead);
        let amplitude = 1.0 + self.config.amplitude_scatter * self.gaussian();
        let s = &mut self.strides[leg.index()];
        s[0] = s[1];
        s[1] = Stride {
            index,
            terrain,
            amplitude: amplitude.clamp(0.7, 1.3),
        };
        if leg == Leg::Left {
            self.period_factor =
                (1.0 + self.config.period_scatter * self.gaussian()).clamp(0.8, 1.2);
        }
    }

    /// Stride clock of `leg`, in strides.
    fn leg_cycles(&self, leg: Leg) -> f64 {
        match leg {
            Leg::Left => self.cycles,
            Leg::Right => self.cycles - 0.5,
        }
    }

    /// The clean hip angle of `leg` from the stride state, degrees.
    fn stride_angle(&self, leg: Leg) -> f64 {
        let c = self.leg_cycles(leg);
        let p = c - c.floor();
        let [previous, current] = self.strides[leg.index()];
        // smoothstep from the previous stride's shape into the current one.
        let w = p * p * (3.0 - 2.0 * p);
        let shaped = |s: Stride| {
            let mean = self.template_means[s.terrain.index()];
            mean + s.amplitude * (template(s.terrain).at(p) - mean)
        };
        (1.0 - w) * shaped(previous) + w * shaped(current)
    }

    fn hip_deg(&self, leg: Leg) -> f64 {
        let walking = self.stride_angle(leg);
        if let Some((start, _)) = self.standing {
            let k = (-(self.t_s - start) / SETTLE_S * 3.0).exp();
            return self.config.standing_deg
                + (self.frozen_deg[leg.index()] - self.config.standing_deg) * k;
        }
        match self.resumed_at_s {
            Some(at) if self.t_s - at < SETTLE_S => {
                let u = (self.t_s - at) / SETTLE_S;
                let w = u * u * (3.0 - 2.0 * u);
                (1.0 - w) * self.config.standing_deg + w * walking
            }
            _ => walking,
        }
    }

    /// Advances to `t_s` (never backwards) in steps of at most 5 ms and
    /// returns the state there.
    pub fn advance_to(&mut self, t_s: f64) -> WalkerSample {
        let target = t_s.max(self.t_s);
        while self.t_s < target {
            let dt = (target - self.t_s).min(0.005);
            self.step(dt);
        }
        self.sample()
    }

    fn step(&mut self, dt: f64) {
        let finished = self.distance_m >= self.path.length_m();
        if let Some((_, end)) = self.standing {
            self.t_s += dt;
            if self.t_s >= end {
                self.standing = None;
                self.resumed_at_s = Some(self.t_s);
            }
            return;
        }
        if finished {
            // The end of the path: stand from now on.
            self.frozen_deg = [self.hip_deg(Leg::Left), self.hip_deg(Leg::Right)];
            self.standing = Some((self.t_s, f64::INFINITY));
            self.t_s += dt;
            return;
        }
        if let Some(stop) = self.config.stops.get(self.stops_done).copied()
            && self.distance_m >= stop.at_m
        {
            self.stops_done += 1;
            self.frozen_deg = [self.hip_deg(Leg::Left), self.hip_deg(Leg::Right)];
            self.standing = Some((self.t_s, self.t_s + stop.duration_s.max(0.0)));
            self.t_s += dt;
            return;
        }
        let terrain = self.strides[0][1].terrain;
        let rate = self.stride_hz(terrain) / self.period_factor;
        let before = [
            self.leg_cycles(Leg::Left).floor(),
            self.leg_cycles(Leg::Right).floor(),
        ];
        self.cycles += rate * dt;
        self.distance_m += self.stride_length_m(terrain) * rate * dt;
        self.t_s += dt;
        for leg in Leg::BOTH {
            let now = self.leg_cycles(leg).floor();
            if now > before[leg.index()] {
                self.begin_stride(leg, now as i64);
            }
        }
    }

    /// The state at the current time.
    pub fn sample(&self) -> WalkerSample {
        let velocity = |leg: Leg| {
            // Centred difference of the clean curve, on a copy.
            let mut ahead = self.clone();
            ahead.step(0.001);
            (ahead.hip_deg(leg) - self.hip_deg(leg)) / 0.001
        };
        WalkerSample {
            t_s: self.t_s,
            distance_m: self.distance_m.min(self.path.length_m()),
            hip_deg: [self.hip_deg(Leg::Left), self.hip_deg(Leg::Right)],
            hip_velocity_deg_s: [velocity(Leg::Left), velocity(Leg::Right)],
            stride_terrain: [self.strides[0][1].terrain, self.strides[1][1].terrain],
            stride_index: [self.strides[0][1].index, self.strides[1][1].index],
            standing: self.standing.is_some(),
            finished: self.distance_m >= self.path.length_m(),
        }
    }
}
