//! The walking path as a list of segments, by default the paper's protocol:
//! level ground, eight flights of stairs up (88 steps of 18 cm rise and 26 cm
//! tread), 150 m of level ground at the top, then the stairs back down.
//!
//! Distances are measured along the walking direction (the stairs' tread
//! depth, not their slope).

use exohal_core::Terrain;
use serde::{Deserialize, Serialize};

/// One stretch of the path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Segment {
    /// Level ground of `length_m` metres.
    Level {
        /// Length, m.
        length_m: f64,
    },
    /// A flight of `steps` stairs going up.
    StairsUp {
        /// Number of stairs.
        steps: u32,
        /// Rise of one stair, m.
        rise_m: f64,
        /// Tread depth of one stair, m.
        tread_m: f64,
    },
    /// A flight of `steps` stairs going down.
    StairsDown {
        /// Number of stairs.
        steps: u32,
        /// Rise of one stair, m.
        rise_m: f64,
        /// Tread depth of one stair, m.
        tread_m: f64,
    },
}

impl Segment {
    /// The terrain class of the segment.
    pub fn terrain(&self) -> Terrain {
        match self {
            Segment::Level { .. } => Terrain::LevelGround,
            Segment::StairsUp { .. } => Terrain::InclineStairs,
            Segment::StairsDown { .. } => Terrain::DeclineStairs,
        }
    }

    /// Length along the walking direction, m.
    pub fn length_m(&self) -> f64 {
        match *self {
            Segment::Level { length_m } => length_m,
            Segment::StairsUp { steps, tread_m, .. }
            | Segment::StairsDown { steps, tread_m, .. } => f64::from(steps) * tread_m,
        }
    }

    /// Number of stairs (0 on level ground).
    pub fn stairs(&self) -> u32 {
        match *self {
            Segment::Level { .. } => 0,
            Segment::StairsUp { steps, .. } | Segment::StairsDown { steps, .. } => steps,
        }
    }
}

/// A path: segments walked in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Path {
    segments: Vec<Segment>,
    /// Distance at which each segment starts, m.
    starts_m: Vec<f64>,
}

/// Where on the path a distance falls.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Position {
    /// Index of the segment.
    pub segment: usize,
    /// The segment's terrain.
    pub terrain: Terrain,
    /// Distance into the segment, m.
    pub into_m: f64,
}

/// Why a path was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("path segment {index}: {message}")]
pub struct PathError {
    /// Index of the offending segment.
    pub index: usize,
    /// What was wrong.
    pub message: String,
}

impl Path {
    /// A path of `segments`; each must have a positive, finite length.
    pub fn new(segments: Vec<Segment>) -> Result<Self, PathError> {
        if segments.is_empty() {
            return Err(PathError {
                index: 0,
                message: "a path needs at least one segment".into(),
            });
        }
        let mut starts_m = Vec::with_capacity(segments.len());
        let mut at = 0.0;
        for (index, s) in segments.iter().enumerate() {
            let ok = match *s {
                Segment::Level { length_m } => length_m.is_finite() && length_m > 0.0,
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
                    steps > 0 && (0.05..=0.30).contains(&rise_m) && (0.15..=0.50).contains(&tread_m)
                }
            };
            if !ok {
                return Err(PathError {
                    index,
                    message: format!(
                        "{s:?}: expected a positive length, or stairs with 1+ steps, a rise of 0.05-0.30 m and a tread of 0.15-0.50 m"
                    ),
                });
            }
            starts_m.push(at);
            at += s.length_m();
        }
        Ok(Self { segments, starts_m })
    }

    /// The paper's protocol: 16 m of level ground, eight flights of 11 stairs
    /// (18 cm rise, 26 cm tread) with 1.5 m landings, 150 m of level ground,
    /// the same stairs down, and 16 m of level ground back to the start:
    /// about 250 m and 88 stairs each way.
    pub fn paper_protocol() -> Self {
        let (rise_m, tread_m) = (0.18, 0.26);
        // Eight flights of 11 stairs with 1.5 m landings between them.
        let flights = |stairs: Segment| {
            (0..8).flat_map(move |flight| {
                let landing = (flight > 0).then_some(Segment::Level { length_m: 1.5 });
                landing.into_iter().chain(std::iter::once(stairs))
            })
        };
        let mut segments = vec![Segment::Level { length_m: 16.0 }];
        segments.extend(flights(Segment::StairsUp {
            steps: 11,
            rise_m,
            tread_m,
        }));
        segments.push(Segment::Level { length_m: 150.0 });
        segments.extend(flights(Segment::StairsDown {
            steps: 11,
            rise_m,
            tread_m,
        }));
        segments.push(Segment::Level { length_m: 16.0 });
        Self::new(segments).unwrap_or_else(|e| unreachable!("the protocol path is valid: {e}"))
    }

    /// The segments.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Total length, m.
    pub fn length_m(&self) -> f64 {
        self.starts_m.last().copied().unwrap_or(0.0)
            + self.segments.last().map_or(0.0, Segment::length_m)
    }

    /// Where `distance_m` falls; past the end it is the end of the last
    /// segment, before the start the start.
    pub fn position(&self, distance_m: f64) -> Position {
        let d = distance_m.clamp(0.0, self.length_m());
        let segment = self.starts_m.partition_point(|&s| s <= d).saturating_sub(1);
        Position {
            segment,
            terrain: self.segments[segment].terrain(),
            into_m: d - self.starts_m[segment],
        }
    }

    /// The terrain at `distance_m`.
    pub fn terrain_at(&self, distance_m: f64) -> Terrain {
        self.position(distance_m).terrain
    }

    /// The terrain a camera viewing the stretch from `from_m` to `to_m`
    /// reports: stairs win when any are in view (they dominate the picture),
    /// the nearest flight first; level ground otherwise.
    pub fn salient_terrain(&self, from_m: f64, to_m: f64) -> Terrain {
        let (from_m, to_m) = (from_m.max(0.0), to_m.min(self.length_m()));
        let first = self.position(from_m).segment;
        for (i, segment) in self.segments.iter().enumerate().skip(first) {
            if self.starts_m[i] > to_m {
                break;
            }
            if segment.terrain() != Terrain::LevelGround {
                return segment.terrain();
            }
        }
        Terrain::LevelGround
    }

    /// The next change of what a camera viewing `view_m` (near, far) ahead
    /// of a walker at `distance_m` reports ([`Path::salient_terrain`]): the
    /// walker's distance at it, the terrain before and the terrain after.
    /// `None` when nothing changes before the path ends.
    ///
    /// The report can only change where the near or the far edge of the
    /// view crosses a segment boundary, so those distances are the
    /// candidates, tried in order.
    pub fn next_salient_change(
        &self,
        distance_m: f64,
        view_m: (f64, f64),
    ) -> Option<(f64, Terrain, Terrain)> {
        /// How far past a candidate the new report is read, m.
        const PAST_M: f64 = 1e-6;
        let seen = |d: f64| self.salient_terrain(d + view_m.0, d + view_m.1);
        let now = seen(distance_m);
        let mut candidates: Vec<f64> = self
            .starts_m
            .iter()
            .skip(1)
            .chain(std::iter::once(&self.length_m()))
            .flat_map(|&b| [b - view_m.0, b - view_m.1])
            .filter(|&c| c > distance_m && c <= self.length_m())
            .collect();
        candidates.sort_by(f64::total_cmp);
        candidates.into_iter().find_map(|c| {
            let after = seen(c + PAST_M);
            (after != now).then_some((c, now, after))
        })
    }

    /// Distance at which segment `index` starts, m.
    pub fn segment_start_m(&self, index: usize) -> f64 {
        self.starts_m
            .get(index)
            .copied()
            .unwrap_or_else(|| self.length_m())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_protocol_has_88_stairs_each_way_and_about_250_m() {
        let p = Path::paper_protocol();
        let up: u32 = p
            .segments()
            .iter()
            .filter(|s| s.terrain() == Terrain::InclineStairs)
            .map(Segment::stairs)
            .sum();
        let down: u32 = p
            .segments()
            .iter()
            .filter(|s| s.terrain() == Terrain::DeclineStairs)
            .map(Segment::stairs)
            .sum();
        assert_eq!((up, down), (88, 88));
        assert!((p.length_m() - 250.0).abs() < 10.0, "{}", p.length_m());
        assert_eq!(p.terrain_at(0.0), Terrain::LevelGround);
        assert_eq!(p.terrain_at(16.1), Terrain::InclineStairs);
        assert_eq!(p.terrain_at(p.length_m() - 1.0), Terrain::LevelGround);
        assert_eq!(p.terrain_at(p.length_m() - 17.0), Terrain::DeclineStairs);
    }

    #[test]
    fn stairs_in_view_win() {
        let p = Path::paper_protocol();
        assert_eq!(p.salient_terrain(14.0, 15.5), Terrain::LevelGround);
        assert_eq!(p.salient_terrain(15.0, 16.5), Terrain::InclineStairs);
        // On a landing, the next flight is in view.
        let landing = p.segment_start_m(2);
        assert_eq!(p.terrain_at(landing + 0.2), Terrain::LevelGround);
        assert_eq!(
            p.salient_terrain(landing + 0.2, landing + 1.5),
            Terrain::InclineStairs
        );
    }

    #[test]
    fn bad_segments_are_named() {
        let e = Path::new(vec![
            Segment::Level { length_m: 3.0 },
            Segment::StairsUp {
                steps: 4,
                rise_m: 0.5,
                tread_m: 0.26,
            },
        ])
        .unwrap_err();
        assert_eq!(e.index, 1);
        assert!(Path::new(vec![]).is_err());
        assert!(Path::new(vec![Segment::Level { length_m: f64::NAN }]).is_err());
    }

    #[test]
    fn the_next_salient_change_is_where_the_view_first_reports_another_terrain() {
        let p = Path::paper_protocol();
        let view = (0.55, 1.4);
        let seen = |d: f64| p.salient_terrain(d + view.0, d + view.1);
        let mut changes = 0;
        let mut d = 0.0;
        while d < p.length_m() {
            match p.next_salient_change(d, view) {
                Some((at, from, to)) => {
                    assert!(at > d);
                    assert_eq!(from, seen(d));
                    assert_ne!(from, to);
                    // Walked in 1 cm steps, nothing changes before it.
                    let mut x = d;
                    while x + 0.01 < at {
                        x += 0.01;
                        assert_eq!(seen(x), from, "at {x} m, before the change at {at} m");
                    }
                    assert_eq!(seen(at + 1e-3), to, "just past {at} m");
                    changes += 1;
                    d = at + 1e-3;
                }
                None => break,
            }
        }
        // Each of the 16 flights comes into view and leaves it: a 1.5 m
        // landing is longer than the 0.85 m the view spans.
        assert_eq!(changes, 32);
    }
}
