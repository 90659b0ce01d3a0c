//! Property tests of the correlated error model: for any valid parameters
//! every chance stays in [0, 1] and every answer is a classification a
//! network could give; a bad parameter is refused by its key.

use exohal_core::Terrain;
use exohal_stub::correlated::{
    CorrelatedConfig, CorrelatedErrors, MAX_DURATION_S, MAX_ONSET_PER_S, MeanSd, show_chance,
};
use proptest::prelude::*;

fn row(truth: usize, share: f64) -> [f64; 3] {
    let mut r = [0.0; 3];
    let others: Vec<usize> = (0..3).filter(|&k| k != truth).collect();
    r[others[0]] = share;
    r[others[1]] = 1.0 - share;
    r
}

/// A confidence distribution that a beta on [1/3, 1] can have.
fn mean_sd() -> impl Strategy<Value = MeanSd> {
    (0.34f64..0.999, 0.01f64..0.99).prop_map(|(mean, fraction)| {
        let x = (mean - 1.0 / 3.0) * 1.5;
        let largest = (x * (1.0 - x)).sqrt() / 1.5;
        MeanSd {
            mean,
            sd: largest * fraction,
        }
    })
}

prop_compose! {
    fn valid_config()(
        onset in proptest::array::uniform3(0.0f64..MAX_ONSET_PER_S),
        shares in proptest::array::uniform3(0.0f64..=1.0),
        run_mean_s in 1e-3f64..2.0,
        switch_delay_mean_s in -2.0f64..2.0,
        switch_delay_sd_s in 0.0f64..2.0,
        slow_switch_share in 0.0f64..=1.0,
        slow_switch in (0.0f64..MAX_DURATION_S / 2.0, 0.0f64..MAX_DURATION_S / 2.0),
        early in (0.0f64..MAX_ONSET_PER_S, 1e-3f64..MAX_DURATION_S),
        late in (0.0f64..MAX_ONSET_PER_S, 1e-3f64..MAX_DURATION_S),
        confidence_right in mean_sd(),
        confidence_wrong in mean_sd(),
        truth_share_when_wrong in 0.0f64..=1.0,
        level_log_sd in 0.0f64..2.0,
    ) -> CorrelatedConfig {
        CorrelatedConfig {
            onset_per_s: onset,
            wrong_class: [row(0, shares[0]), row(1, shares[1]), row(2, shares[2])],
            run_mean_s,
            switch_delay_mean_s,
            switch_delay_sd_s,
            slow_switch_share,
            slow_switch_min_s: slow_switch.0,
            slow_switch_max_s: slow_switch.0 + slow_switch.1,
            early_onset_per_s: early.0,
            early_fade_s: early.1,
            late_onset_per_s: late.0,
            late_fade_s: late.1,
            confidence_right,
            confidence_wrong,
            truth_share_when_wrong,
            level_log_sd,
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn the_chance_of_a_run_stays_in_0_1(
        rate in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), -1.0f64..1e6],
        mean in prop_oneof![Just(f64::NAN), Just(0.0), 1e-9f64..100.0],
        interval in prop_oneof![Just(f64::INFINITY), Just(-1.0), 0.0f64..100.0],
    ) {
        let p = show_chance(rate, mean, interval);
        prop_assert!((0.0..=1.0).contains(&p), "{p}");
    }

    #[test]
    fn valid_parameters_give_classifications_a_network_could(
        config in valid_config(),
        seed in any::<u64>(),
        period_s in 0.5f64..20.0,
        frame_ms in 5u64..200,
    ) {
        prop_assert!(config.validate().is_ok(), "{:?}", config.validate());
        let mut model = CorrelatedErrors::new(config, seed).unwrap();
        let order = [Terrain::LevelGround, Terrain::InclineStairs, Terrain::DeclineStairs];
        let period_ns = (period_s * 1e9) as u64;
        for k in 0..600u64 {
            let t_ns = k * frame_ms * 1_000_000;
            let (truth, changes) = exohal_testkit::cyclic_truth(&order, period_ns, t_ns);
            let a = model.answer(t_ns, truth, Some(&changes));
            let c = model.classification(t_ns, truth, a);
            let confidence = f64::from(c.confidence);
            prop_assert!(confidence > 1.0 / 3.0 && confidence <= 1.0, "{c:?}");
            let sum: f32 = c.probabilities.iter().sum();
            prop_assert!((sum - 1.0).abs() < 1e-4, "{c:?}");
            prop_assert!(c.probabilities.iter().all(|p| (0.0..=1.0).contains(p)), "{c:?}");
            let top = c.probabilities.iter().copied().fold(0.0f32, f32::max);
            prop_assert_eq!(top, c.probabilities[c.terrain.index()]);
            prop_assert_eq!(c.confidence, top);
        }
    }

    #[test]
    fn a_bad_parameter_is_refused_by_its_key(
        config in valid_config(),
        which in 0usize..6,
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1.0), Just(1e9)],
    ) {
        let mut config = config;
        let key = match which {
            0 => { config.onset_per_s[2] = bad; "onset_per_s.2" }
            1 => { config.run_mean_s = bad; "run_mean_s" }
            2 => { config.late_fade_s = bad; "late_fade_s" }
            3 => { config.confidence_right.sd = bad; "confidence_right.sd" }
            4 => { config.truth_share_when_wrong = bad; "truth_share_when_wrong" }
            _ => { config.wrong_class[1][0] = bad; "wrong_class.1" }
        };
        let e = config.validate().unwrap_err();
        prop_assert_eq!(e.key.as_str(), key);
        let refused = CorrelatedErrors::new(config, 1).unwrap_err();
        prop_assert!(refused.message.contains(&format!("classifier.correlated.{key}:")), "{}", refused);
    }
}
