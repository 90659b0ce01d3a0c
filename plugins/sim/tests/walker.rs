//! The walker on the paper's protocol: duration, strides per terrain, range
//! of motion, continuity, stops, determinism, and whether the controller's
//! phase estimator locks onto it.

use exohal_core::Terrain;
use exohal_core::gait::{AdaptiveOscillator, OscillatorConfig, PhaseConfig, PhaseEstimator};
use exohal_sim::{Path, Stop, Walker, WalkerConfig, WalkerSample};

fn walk(config: WalkerConfig, seed: u64, rate_hz: f64) -> Vec<WalkerSample> {
    let mut w = Walker::new(Path::paper_protocol(), config, seed);
    let mut out = Vec::new();
    let mut k = 0u64;
    loop {
        let s = w.advance_to(k as f64 / rate_hz);
        out.push(s);
        if s.finished && s.t_s > 1.0 || k > 20 * 60 * rate_hz as u64 {
            break;
        }
        k += 1;
    }
    out
}

#[test]
fn the_protocol_takes_minutes_and_has_the_right_strides() {
    let samples = walk(WalkerConfig::default(), 1, 100.0);
    let duration = samples.last().unwrap().t_s;
    assert!((300.0..480.0).contains(&duration), "{duration} s");
    // Strides per terrain, left leg.
    let mut strides = [0u32; 3];
    for pair in samples.windows(2) {
        if pair[1].stride_index[0] != pair[0].stride_index[0] {
            strides[pair[1].stride_terrain[0].index()] += 1;
        }
    }
    // 88 stairs each way, two per stride, about 44 strides (landings are level).
    let (up, down) = (
        strides[Terrain::InclineStairs.index()],
        strides[Terrain::DeclineStairs.index()],
    );
    assert!(
        (38..=48).contains(&up) && (38..=48).contains(&down),
        "{strides:?}"
    );
    assert!(strides[Terrain::LevelGround.index()] > 150, "{strides:?}");
}

#[test]
fn ascent_flexes_more_and_the_angle_never_jumps() {
    let samples = walk(WalkerConfig::default(), 2, 100.0);
    // Range of motion of every left stride, by its terrain.
    let mut ranges: [Vec<f64>; 3] = Default::default();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for pair in samples.windows(2) {
        for leg in 0..2 {
            let d = (pair[1].hip_deg[leg] - pair[0].hip_deg[leg]).abs();
            assert!(d < 4.0, "hip jumped {d} deg at {} s", pair[1].t_s);
        }
        if pair[1].stride_index[0] != pair[0].stride_index[0] {
            ranges[pair[0].stride_terrain[0].index()].push(hi - lo);
            (lo, hi) = (f64::INFINITY, f64::NEG_INFINITY);
        }
        lo = lo.min(pair[1].hip_deg[0]);
        hi = hi.max(pair[1].hip_deg[0]);
    }
    let median = |t: Terrain| {
        let mut v = ranges[t.index()].clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (level, up, down) = (
        median(Terrain::LevelGround),
        median(Terrain::InclineStairs),
        median(Terrain::DeclineStairs),
    );
    assert!(up > level + 15.0, "ascent {up} vs level {level}");
    assert!(down < level, "descent {down} vs level {level}");
}

#[test]
fn a_stop_stands_still_for_its_duration() {
    let config = WalkerConfig {
        stops: vec![Stop {
            at_m: 100.0,
            duration_s: 5.0,
        }],
        ..Default::default()
    };
    let samples = walk(config, 3, 100.0);
    let standing: Vec<&WalkerSample> = samples
        .iter()
        .filter(|s| s.standing && !s.finished)
        .collect();
    let span = standing.last().unwrap().t_s - standing[0].t_s;
    assert!((span - 5.0).abs() < 0.05, "{span}");
    let late: Vec<f64> = standing
        .iter()
        .filter(|s| s.t_s > standing[0].t_s + 1.0)
        .map(|s| s.hip_deg[0])
        .collect();
    assert!(
        late.iter().all(|h| (h - 4.0).abs() < 0.5),
        "not standing still"
    );
}

#[test]
fn the_same_seed_walks_the_same_walk() {
    let a = walk(WalkerConfig::default(), 7, 50.0);
    let b = walk(WalkerConfig::default(), 7, 50.0);
    let c = walk(WalkerConfig::default(), 8, 50.0);
    assert_eq!(a, b);
    assert_ne!(a.len(), 0);
    assert!(a.iter().zip(&c).any(|(x, y)| x.hip_deg != y.hip_deg));
}

#[test]
fn the_phase_estimator_finds_one_step_start_per_stride() {
    let samples = walk(WalkerConfig::default(), 4, 100.0);
    let mut osc = AdaptiveOscillator::new(OscillatorConfig::default()).unwrap();
    let mut phase = PhaseEstimator::new(PhaseConfig::default()).unwrap();
    let (mut detected, mut strides) = (0, 0);
    for pair in samples.windows(2) {
        let s = pair[1];
        if s.finished {
            break;
        }
        let u = osc
            .update((s.t_s * 1e9) as u64, s.hip_deg[0].to_radians())
            .unwrap();
        detected += phase.update((s.t_s * 1e9) as u64, &u, &osc).step_start as u32;
        strides += (s.stride_index[0] != pair[0].stride_index[0]) as u32;
    }
    let ratio = detected as f64 / strides as f64;
    println!("{detected} step starts for {strides} strides");
    // The misses are at the stair landings, where offset, range and cadence
    // change twice within two strides and the oscillators need a stride or
    // two to re-lock (257 of 274 with seed 4).
    assert!(
        (0.9..1.05).contains(&ratio),
        "{detected} step starts for {strides} strides"
    );
}

#[test]
fn a_pace_change_changes_the_cadence_from_where_it_starts() {
    use exohal_sim::PaceChange;
    let config = WalkerConfig {
        pace_changes: vec![PaceChange {
            at_m: 170.0,
            factor: 1.3,
        }],
        ..Default::default()
    };
    let samples = walk(config, 5, 100.0);
    // Stride starts of the left leg on the long level stretch at the top
    // (about 60-210 m), before and after the change.
    let starts: Vec<(f64, f64)> = samples
        .windows(2)
        .filter(|p| {
            p[1].stride_index[0] != p[0].stride_index[0]
                && p[1].stride_terrain[0] == Terrain::LevelGround
        })
        .map(|p| (p[1].t_s, p[1].distance_m))
        .collect();
    let rate = |lo: f64, hi: f64| {
        let s: Vec<f64> = starts
            .iter()
            .filter(|(_, d)| *d > lo && *d < hi)
            .map(|(t, _)| *t)
            .collect();
        (s.len() - 1) as f64 / (s.last().unwrap() - s[0])
    };
    let (before, after) = (rate(80.0, 160.0), rate(175.0, 200.0));
    assert!(
        (after / before - 1.3).abs() < 0.08,
        "stride rate {before:.3} Hz then {after:.3} Hz"
    );
}
