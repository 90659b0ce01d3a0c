//! Property tests of the decision stage under both rules
//! (`exohal_core::assist::decision`): one decision per step start, causal,
//! deterministic, a steady stream decides its class, a new class held long
//! enough wins, bad and stale classifications change nothing. (No
//! allocation in the tick: `no_alloc.rs`, under each rule.)

use exohal_core::assist::{DecisionRule, FilterConfig, TerrainDecider, VoteConfig, VoteRejection};
use exohal_core::{Classification, Terrain};
use proptest::prelude::*;

#[derive(Clone, Debug)]
enum Op {
    /// A frame `gap_ms` after the previous one, its probabilities.
    Frame { gap_ms: u64, p: [f32; 3] },
    /// A frame with an invalid confidence.
    Invalid(f32),
    /// A frame older than the staleness limit when it arrives.
    Stale,
    /// A step start.
    Step,
}

fn probabilities() -> impl Strategy<Value = [f32; 3]> {
    (0.0f32..=1.0, 0.0f32..=1.0, 0.0f32..=1.0).prop_map(|(a, b, c)| {
        let total = a + b + c;
        if total == 0.0 {
            [0.0, 1.0, 0.0]
        } else {
            [a / total, b / total, c / total]
        }
    })
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        8 => (0..200u64, probabilities()).prop_map(|(gap_ms, p)| Op::Frame { gap_ms, p }),
        1 => prop_oneof![Just(f32::NAN), Just(-0.25f32), Just(1.5f32), Just(f32::INFINITY)].prop_map(Op::Invalid),
        1 => Just(Op::Stale),
        2 => Just(Op::Step),
    ]
}

fn rule() -> impl Strategy<Value = DecisionRule> {
    prop_oneof![Just(DecisionRule::Filter), Just(DecisionRule::Paper)]
}

fn classification(t_ns: u64, p: [f32; 3]) -> Classification {
    let mut best = 0;
    for k in 1..3 {
        if p[k] > p[best] {
            best = k;
        }
    }
    Classification {
        t_ns,
        terrain: Terrain::ALL[best],
        confidence: p[best],
        probabilities: p,
    }
}

const STALENESS_MS: f64 = 100.0;

fn decider(rule: DecisionRule, lead_ms: f64) -> TerrainDecider {
    TerrainDecider::new(
        rule,
        VoteConfig {
            staleness_ms: STALENESS_MS,
            filter: FilterConfig {
                lead_ms,
                ..FilterConfig::default()
            },
            ..VoteConfig::default()
        },
    )
    .unwrap()
}

fn lead() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(450.0)]
}

/// Runs `ops`, checking that nothing but a step start changes the class in
/// force and that rejected frames change nothing; returns the decisions.
fn run(rule: DecisionRule, lead_ms: f64, ops: &[Op]) -> Vec<Terrain> {
    let mut d = decider(rule, lead_ms);
    let mut t_ns = 1_000_000_000u64;
    let mut decisions = Vec::new();
    for op in ops {
        let before = (d.decided(), d.belief(), d.sums());
        match *op {
            Op::Frame { gap_ms, p } => {
                t_ns += gap_ms * 1_000_000;
                d.push(&classification(t_ns, p), t_ns).unwrap();
                assert_eq!(d.decided(), before.0, "a frame changed the class in force");
                let belief = d.belief();
                assert!(
                    (belief.iter().sum::<f64>() - 1.0).abs() < 1e-9
                        && belief.iter().all(|b| b.is_finite() && *b > 0.0),
                    "{belief:?}"
                );
            }
            Op::Invalid(confidence) => {
                let mut c = classification(t_ns, [0.2, 0.3, 0.5]);
                c.confidence = confidence;
                assert_eq!(d.push(&c, t_ns), Err(VoteRejection::Confidence));
                assert_eq!((d.decided(), d.belief(), d.sums()), before);
            }
            Op::Stale => {
                let c = classification(t_ns, [0.9, 0.05, 0.05]);
                let late = t_ns + (STALENESS_MS as u64 + 1) * 1_000_000;
                assert_eq!(d.push(&c, late), Err(VoteRejection::Stale));
                assert_eq!((d.decided(), d.belief(), d.sums()), before);
            }
            Op::Step => {
                let decision = d.decide();
                assert_eq!(decision.terrain, d.decided());
                assert_eq!(decision.previous, before.0);
                if rule == DecisionRule::Paper {
                    assert_eq!(decision.paper.terrain, decision.terrain);
                }
                decisions.push(decision.terrain);
            }
        }
    }
    decisions
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// One decision per step start, the same for the same frames, and
    /// causal: what comes after a step start never changes its decision.
    #[test]
    fn one_causal_deterministic_decision_per_step_start(
        rule in rule(),
        lead_ms in lead(),
        ops in prop::collection::vec(op(), 0..300),
        cut in 0usize..300,
    ) {
        let decisions = run(rule, lead_ms, &ops);
        let steps = ops.iter().filter(|o| matches!(o, Op::Step)).count();
        prop_assert_eq!(decisions.len(), steps);
        prop_assert_eq!(&run(rule, lead_ms, &ops), &decisions);
        let cut = cut.min(ops.len());
        let prefix = run(rule, lead_ms, &ops[..cut]);
        prop_assert_eq!(&decisions[..prefix.len()], &prefix[..]);
    }

    /// A steady stream of one class (its probability at least 0.6, each
    /// frame 10-70 ms after the last) held for at least 2.5 s decides that
    /// class, from any history, with or without a lead. (Long enough in time, not in frames: the
    /// filter weighs a frame by its distance from the one before, so the
    /// evidence a second carries does not grow with the frame rate.)
    #[test]
    fn a_new_class_held_long_enough_wins(
        rule in rule(),
        lead_ms in lead(),
        history in prop::collection::vec(op(), 0..200),
        class in 0usize..3,
        frames in prop::collection::vec((10..70u64, 0.6f32..=1.0, 0.0f32..=1.0), 300..400),
    ) {
        let mut ops = history;
        // The step the new class starts in, then two more of it.
        ops.push(Op::Step);
        for (i, &(gap_ms, top, split)) in frames.iter().enumerate() {
            let mut p = [0.0f32; 3];
            p[class] = top;
            let (a, b) = ((class + 1) % 3, (class + 2) % 3);
            p[a] = (1.0 - top) * split;
            p[b] = (1.0 - top) * (1.0 - split);
            ops.push(Op::Frame { gap_ms, p });
            if i % 50 == 49 {
                ops.push(Op::Step);
            }
        }
        ops.push(Op::Step);
        let decisions = run(rule, lead_ms, &ops);
        let held = &decisions[decisions.len() - 2..];
        prop_assert!(
            held.iter().all(|&t| t == Terrain::ALL[class]),
            "{:?} after {} frames of {:?}", held, frames.len(), Terrain::ALL[class]
        );
    }
}
