//! Property tests of the ranked vote (paper Eq. 10).
//!
//! Confidences are multiples of 2^-10 and scale factors are multiples of
//! 1/16, so every product and sum is exact and no tie can come from rounding.

use exohal_core::assist::{RankedVote, VoteConfig, VoteRejection};
use exohal_core::{Classification, Terrain};
use proptest::prelude::*;

#[derive(Clone, Debug)]
enum Op {
    /// A classification of class `class` with confidence `units / 1024`.
    Push { class: usize, units: u32 },
    /// A classification with an invalid confidence.
    Invalid(f32),
    /// A classification older than the staleness limit.
    Stale { class: usize, units: u32 },
    /// A step start.
    Step,
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => (0..3usize, 0..=1024u32).prop_map(|(class, units)| Op::Push { class, units }),
        1 => prop_oneof![Just(f32::NAN), Just(-0.25f32), Just(1.5f32), Just(f32::INFINITY)].prop_map(Op::Invalid),
        1 => (0..3usize, 0..=1024u32).prop_map(|(class, units)| Op::Stale { class, units }),
        2 => Just(Op::Step),
    ]
}

const NOW: u64 = 10_000_000_000;

fn classification(class: usize, confidence: f32, t_ns: u64) -> Classification {
    Classification {
        t_ns,
        terrain: Terrain::ALL[class],
        confidence,
        probabilities: [0.0; 3],
    }
}

/// The decision rule of the module doc, written independently.
fn expected_winner(sums: [f64; 3], previous: Terrain) -> Terrain {
    let best = sums.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if sums[previous.index()] == best {
        return previous;
    }
    [
        Terrain::LevelGround,
        Terrain::InclineStairs,
        Terrain::DeclineStairs,
    ]
    .into_iter()
    .find(|t| sums[t.index()] == best)
    .unwrap()
}

/// Runs `ops`, checking every invariant along the way; returns the decisions.
fn run(ops: &[Op], scale_sixteenths: u32) -> Vec<Terrain> {
    let mut vote = RankedVote::new(VoteConfig {
        staleness_ms: 100.0,
        ..Default::default()
    })
    .unwrap();
    let mut model = [0.0f64; 3];
    let mut decisions = Vec::new();
    let mut rejected = 0;
    for op in ops {
        let decided_before = vote.decided();
        let sums_before = vote.sums();
        match *op {
            Op::Push { class, units } => {
                let confidence = units as f32 / 1024.0 * scale_sixteenths as f32 / 16.0;
                vote.push(&classification(class, confidence, NOW), NOW)
                    .unwrap();
                model[class] += f64::from(confidence);
                assert_eq!(
                    vote.decided(),
                    decided_before,
                    "a classification changed the decided class"
                );
            }
            Op::Invalid(c) => {
                assert_eq!(
                    vote.push(&classification(0, c, NOW), NOW),
                    Err(VoteRejection::Confidence)
                );
                rejected += 1;
                assert_eq!(vote.sums(), sums_before);
                assert_eq!(vote.decided(), decided_before);
            }
            Op::Stale { class, units } => {
                let c = classification(class, units as f32 / 1024.0, NOW - 100_000_001);
                assert_eq!(vote.push(&c, NOW), Err(VoteRejection::Stale));
                rejected += 1;
                assert_eq!(vote.sums(), sums_before);
                assert_eq!(vote.decided(), decided_before);
            }
            Op::Step => {
                assert_eq!(vote.sums(), model);
                let d = vote.decide();
                assert_eq!(d.sums, model);
                assert_eq!(
                    d.terrain,
                    expected_winner(model, decided_before),
                    "not the argmax of {model:?}"
                );
                assert_eq!(
                    vote.sums(),
                    [0.0; 3],
                    "sums must be zero right after a decision"
                );
                model = [0.0; 3];
                decisions.push(d.terrain);
            }
        }
    }
    let k = vote.counters();
    assert_eq!(k.rejected_confidence + k.rejected_stale, rejected);
    decisions
}

/// Shuffles the pushes between consecutive steps with `seed`.
fn shuffle_within_steps(ops: &[Op], seed: u64) -> Vec<Op> {
    let mut out = Vec::new();
    let mut chunk: Vec<Op> = Vec::new();
    let mut state = seed | 1;
    let mut flush = |chunk: &mut Vec<Op>, out: &mut Vec<Op>| {
        for i in (1..chunk.len()).rev() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            chunk.swap(i, (state % (i as u64 + 1)) as usize);
        }
        out.append(chunk);
    };
    for op in ops {
        if matches!(op, Op::Step) {
            flush(&mut chunk, &mut out);
            out.push(Op::Step);
        } else {
            chunk.push(op.clone());
        }
    }
    flush(&mut chunk, &mut out);
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn winner_is_the_argmax_and_invariants_hold(ops in prop::collection::vec(op(), 0..200)) {
        run(&ops, 16);
    }

    #[test]
    fn reordering_within_a_step_never_changes_the_winner(
        ops in prop::collection::vec(op(), 0..200),
        seed in any::<u64>(),
    ) {
        prop_assert_eq!(run(&ops, 16), run(&shuffle_within_steps(&ops, seed), 16));
    }

    #[test]
    fn scaling_every_confidence_never_changes_the_winner(
        ops in prop::collection::vec(op(), 0..200),
        sixteenths in 1..=16u32,
    ) {
        prop_assert_eq!(run(&ops, 16), run(&ops, sixteenths));
    }
}
