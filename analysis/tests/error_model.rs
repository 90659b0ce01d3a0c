//! The stub's correlated model against its fit: the defaults are the fit
//! of the development data, and a long run of the model, measured and
//! fitted again, gives back the parameters it was given within sampling
//! error.

use exohal_analysis::error_model::{ErrorTable, Outcome, Sequence, fit, replay_model};
use exohal_analysis::vote::{ZHANG2019_FRAME_RATE_HZ, read_scores};
use exohal_core::Terrain;
use exohal_stub::correlated::show_chance;
use exohal_stub::{CorrelatedConfig, CorrelatedErrors};
use std::path::Path;

fn development_data() -> Vec<Sequence> {
    let folder =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/terrain-scores-zhang2019");
    let mut files: Vec<_> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 30, "{}", folder.display());
    files
        .iter()
        .map(|p| {
            let name = p.display().to_string();
            let file = std::fs::File::open(p).unwrap();
            let scores = read_scores(file, &name, ZHANG2019_FRAME_RATE_HZ).unwrap();
            Sequence::from_scores(&name, &scores.frames)
        })
        .collect()
}

#[test]
fn the_defaults_are_the_fit_of_the_development_data() {
    let data = development_data();
    let table = ErrorTable::measure(&data);
    assert_eq!((table.frames, table.changes), (23_117, 120));
    // The figures docs/classifier-errors.md gives for the data.
    assert!((table.steady_wrong - 0.044).abs() < 0.0005, "{table:?}");
    assert!((table.steady_run_s - 0.093).abs() < 0.0005, "{table:?}");
    assert!((table.near_run_s - 0.128).abs() < 0.0005, "{table:?}");
    assert_eq!(fit(&data).unwrap(), CorrelatedConfig::default());
}

/// `seconds` of the model's answers at `fps` on a path that changes every
/// `period_s` (LG, IS, LG, DS, ...), annotated as the simulated camera
/// annotates its frames.
fn simulate(
    config: CorrelatedConfig,
    seed: u64,
    seconds: f64,
    period_s: f64,
    fps: f64,
) -> Sequence {
    let order = [
        Terrain::LevelGround,
        Terrain::InclineStairs,
        Terrain::LevelGround,
        Terrain::DeclineStairs,
    ];
    let mut model = CorrelatedErrors::new(config, seed).unwrap();
    let period_ns = (period_s * 1e9) as u64;
    let frame_ns = 1e9 / fps;
    let frames = (0..(seconds * fps) as u64)
        .map(|k| {
            let t_ns = (k as f64 * frame_ns) as u64;
            let (truth, changes) = exohal_testkit::cyclic_truth(&order, period_ns, t_ns);
            let answer = model.answer(t_ns, truth, Some(&changes));
            let c = model.classification(t_ns, truth, answer);
            Outcome {
                t_s: t_ns as f64 * 1e-9,
                truth,
                shown: c.terrain,
                confidence: f64::from(c.confidence),
                probabilities: c.probabilities.map(f64::from),
            }
        })
        .collect();
    Sequence::new("simulated", frames)
}

fn close(what: &str, got: f64, want: f64, relative: f64) {
    assert!(
        (got - want).abs() <= relative * want.abs(),
        "{what}: got {got}, given {want} (within {:.0} %)",
        100.0 * relative
    );
}

#[test]
fn a_long_run_of_the_model_gives_back_its_parameters() {
    let given = CorrelatedConfig {
        level_log_sd: 0.0,
        ..CorrelatedConfig::default()
    };
    for fps in [30.0, 15.5] {
        // 300 changes, 20 s apart: about 5,000 steady runs.
        let run = simulate(given.clone(), 11, 6000.0, 20.0, fps);
        let table = ErrorTable::measure(std::slice::from_ref(&run));
        let fitted = fit(std::slice::from_ref(&run)).unwrap();
        // The table's rows against what the parameters say they are. Per
        // frame, a run goes on with chance q and one starts on a frame not
        // in a run with chance h (also right after a run ends, which the
        // frames show as one run): a chain with P(wrong) = h / (h + (1 -
        // q)(1 - h)) whose runs last 1 / ((1 - q)(1 - h)) frames.
        let interval = 1.0 / fps;
        let mu = given.run_mean_s;
        let q = (-interval / mu).exp();
        let h: [f64; 3] = std::array::from_fn(|k| show_chance(given.onset_per_s[k], mu, interval));
        let w: [f64; 3] = std::array::from_fn(|k| h[k] / (h[k] + (1.0 - q) * (1.0 - h[k])));
        for k in 0..3 {
            close(
                &format!("steady wrong, {}", Terrain::ALL[k]),
                table.steady_wrong_by_class[k],
                w[k],
                0.08,
            );
        }
        // Runs start on right frames: weigh each class by its right frames
        // times h.
        let starts: [f64; 3] =
            std::array::from_fn(|k| table.steady_share_by_class[k] * (1.0 - w[k]) * h[k]);
        let total: f64 = starts.iter().sum();
        let mean_run: f64 = (0..3)
            .map(|k| starts[k] / total * interval / ((1.0 - q) * (1.0 - h[k])))
            .sum();
        close("steady run length", table.steady_run_s, mean_run, 0.05);
        close(
            "confidence right",
            table.confidence_right,
            given.confidence_right.mean,
            0.01,
        );
        close(
            "confidence wrong",
            table.confidence_wrong,
            given.confidence_wrong.mean,
            0.02,
        );
        // The fit recovers the parameters.
        close("run_mean_s", fitted.run_mean_s, mu, 0.06);
        for k in 0..3 {
            close(
                &format!("onset_per_s.{k}"),
                fitted.onset_per_s[k],
                given.onset_per_s[k],
                0.12,
            );
        }
        close(
            "wrong_class LG -> DS",
            fitted.wrong_class[1][2],
            given.wrong_class[1][2],
            0.1,
        );
        close(
            "slow_switch_share",
            fitted.slow_switch_share,
            given.slow_switch_share,
            0.35,
        );
        close(
            "slow_switch_max_s",
            fitted.slow_switch_max_s,
            given.slow_switch_max_s,
            0.15,
        );
        assert!(
            // Within half a frame at 15.5 frames/s.
            (fitted.switch_delay_mean_s - given.switch_delay_mean_s).abs() < 0.5 / 15.5,
            "switch_delay_mean_s {} vs {}",
            fitted.switch_delay_mean_s,
            given.switch_delay_mean_s
        );
        // Not asserted: the spread of the switch delays below about 0.05 s
        // (under what a frame and the errors beside a change blur) and the
        // early and late rates, a few hundredths of a second of wrong
        // frames per change, are weakly determined by 300 changes
        // (docs/classifier-errors.md says so of the fit).
        close(
            "confidence_wrong.sd",
            fitted.confidence_wrong.sd,
            given.confidence_wrong.sd,
            0.05,
        );
        close(
            "truth_share_when_wrong",
            fitted.truth_share_when_wrong,
            given.truth_share_when_wrong,
            0.05,
        );
        assert!(fitted.level_log_sd < 0.2, "{}", fitted.level_log_sd);
    }
}

/// The fitted model, run over the development data's own frames and
/// changes of terrain (its annotations made from them, as the simulated
/// camera makes them), errs as the data does: every row of the table
/// within 0.8-1.5 times the data's, confidences within 0.07, at the
/// data's frame rate, pooled over five seeds (each a draw of the level).
#[test]
fn the_fitted_model_errs_as_the_development_data_on_its_timeline() {
    let data = development_data();
    let config = CorrelatedConfig::default();
    let replayed: Vec<Sequence> = (0..5u64)
        .flat_map(|seed| {
            let config = &config;
            data.iter()
                .enumerate()
                .map(move |(i, s)| replay_model(s, config, 1000 + seed * 100 + i as u64))
        })
        .collect();
    let (want, got) = (ErrorTable::measure(&data), ErrorTable::measure(&replayed));
    for (row, w, g) in [
        ("steady wrong", want.steady_wrong, got.steady_wrong),
        ("near wrong", want.near_wrong, got.near_wrong),
        ("steady run", want.steady_run_s, got.steady_run_s),
        ("near run", want.near_run_s, got.near_run_s),
        (
            "majority-wrong windows",
            want.majority_wrong_windows,
            got.majority_wrong_windows,
        ),
        (
            "wrong after wrong",
            want.wrong_after_wrong,
            got.wrong_after_wrong,
        ),
    ] {
        let ratio = g / w;
        assert!(
            (0.8..=1.5).contains(&ratio),
            "{row}: {g} against the data's {w} ({ratio:.2}x)"
        );
    }
    for (row, w, g) in [
        (
            "confidence right",
            want.confidence_right,
            got.confidence_right,
        ),
        (
            "confidence wrong",
            want.confidence_wrong,
            got.confidence_wrong,
        ),
    ] {
        assert!((g - w).abs() <= 0.07, "{row}: {g} against the data's {w}");
    }
}
