//! The paper's whole protocol in virtual time: the simulated walker, IMUs,
//! camera and motors, the stub classifier, the real controller.

use exohal_core::{Controller, ControllerConfig, Leg, Mode, Terrain, TickOutput};
use exohal_hal::{Devices, RunScore, StepScorer, VirtualConfig, World, run_virtual};
use exohal_sim::{
    Path, SharedWorld, SimCamera, SimImu, SimMotor, SimMotorConfig, SimWorld, WalkerConfig,
};
use exohal_stub::{ConfusionClassifier, ConfusionConfig};
use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};

struct Sim(SharedWorld);

impl World for Sim {
    fn advance_to(&mut self, t_ns: u64) {
        self.0.lock().unwrap().advance_to(t_ns);
    }
    fn finished(&self) -> bool {
        self.0.lock().unwrap().finished()
    }
    fn truth(&self, leg: Leg) -> Option<Terrain> {
        Some(self.0.lock().unwrap().sample().stride_terrain[leg.index()])
    }
}

struct Outcome {
    score: RunScore,
    hash: u64,
    ticks: Vec<TickOutput>,
    strides: [i64; 2],
    /// Per leg, the walker's strides (index, step starts in it), in order.
    stride_steps: [Vec<(i64, u32)>; 2],
}

fn protocol(mode: Mode, seed: u64) -> Outcome {
    let world = SimWorld::new(Path::paper_protocol(), WalkerConfig::default(), seed);
    let mut devices = Devices {
        camera: Box::new(SimCamera::new(world.clone(), 30.0, 0.3, 1.4).unwrap()),
        classifier: Box::new(
            ConfusionClassifier::new(ConfusionConfig {
                seed,
                ..Default::default()
            })
            .unwrap(),
        ),
        imu: [
            Box::new(SimImu::new(world.clone(), Leg::Left, 0.5, seed).unwrap()),
            Box::new(SimImu::new(world.clone(), Leg::Right, 0.5, seed).unwrap()),
        ],
        motor: [
            Box::new(SimMotor::new(
                world.clone(),
                Leg::Left,
                SimMotorConfig::default(),
            )),
            Box::new(SimMotor::new(
                world.clone(),
                Leg::Right,
                SimMotorConfig::default(),
            )),
        ],
    };
    let mut controller = Controller::new(ControllerConfig::with_mode(mode)).unwrap();
    let mut scorer = StepScorer::new();
    let mut hasher = DefaultHasher::new();
    let mut ticks = Vec::new();
    let mut stride_steps: [Vec<(i64, u32)>; 2] = [Vec::new(), Vec::new()];
    let mut sim = Sim(world.clone());
    let operator = exohal_hal::Operator::new();
    run_virtual(
        &mut controller,
        &mut devices,
        &mut sim,
        &VirtualConfig::default(),
        &operator,
        &exohal_hal::record::Sinks::default(),
        &mut |view: &exohal_hal::TickView<'_>| {
            let (out, truth) = (view.output, view.truth);
            scorer.observe(out, truth);
            let stride = world.lock().unwrap().sample().stride_index;
            for leg in 0..2 {
                let strides = &mut stride_steps[leg];
                if strides
                    .last()
                    .is_none_or(|&(index, _)| index != stride[leg])
                {
                    strides.push((stride[leg], 0));
                }
                let last = strides.last_mut().unwrap();
                last.1 += u32::from(out.legs[leg].step_start);
            }
            format!("{out:?}").hash(&mut hasher);
            ticks.push(*out);
        },
    )
    .unwrap();
    let strides = world.lock().unwrap().sample().stride_index;
    Outcome {
        score: scorer.score(),
        hash: hasher.finish(),
        ticks,
        strides,
        stride_steps,
    }
}

#[test]
fn vision_on_spends_the_stairs_in_the_stair_gains() {
    let o = protocol(Mode::VisionOn, 11);
    let s = &o.score;
    println!("steps {:?}, strides {:?}", s.steps, o.strides);
    println!("confusion (truth x decided, IS LG DS) {:?}", s.confusion);
    println!(
        "precision IS {:?} LG {:?} DS {:?}",
        s.precision[0], s.precision[1], s.precision[2]
    );
    for t in &s.transitions {
        println!(
            "{} -> {}: {} changes, before {:.2}, after {:.2}",
            t.from, t.to, t.count, t.before, t.after
        );
    }
    // Every stride got exactly one step start, and so one decision. Not
    // counted: the first, which begins at t = 0 in full swing before the
    // oscillator can have seen any walking, and the last, which the walker
    // begins and never finishes at the end of the path.
    let fallback: Vec<usize> = (0..2)
        .map(|leg| o.ticks.iter().filter(|t| t.legs[leg].fallback_step).count())
        .collect();
    println!("fallback step starts per leg {fallback:?}");
    for leg in 0..2 {
        let strides = &o.stride_steps[leg];
        assert!(strides.len() > 250, "leg {leg}: {} strides", strides.len());
        let wrong: Vec<_> = strides[1..strides.len() - 1]
            .iter()
            .filter(|&&(_, steps)| steps != 1)
            .collect();
        assert!(
            wrong.is_empty(),
            "leg {leg}: strides (index, step starts) without exactly one: {wrong:?}"
        );
    }
    // Stair steps are spent mostly in the stair gains.
    let is_row = s.confusion[Terrain::InclineStairs.index()];
    let ds_row = s.confusion[Terrain::DeclineStairs.index()];
    assert!(
        is_row[0] as f64 > 0.6 * is_row.iter().sum::<u64>() as f64,
        "{is_row:?}"
    );
    assert!(
        ds_row[2] as f64 > 0.6 * ds_row.iter().sum::<u64>() as f64,
        "{ds_row:?}"
    );
    assert!(
        s.precision.iter().all(|p| p.is_some_and(|p| p > 0.6)),
        "{:?}",
        s.precision
    );
    assert_eq!(
        s.transitions.len(),
        4,
        "all four kinds of change are walked"
    );
}

#[test]
fn vision_off_uses_the_level_ground_gain_everywhere() {
    let o = protocol(Mode::VisionOff, 12);
    let m_lg = ControllerConfig::default().gains.level_ground;
    assert!(
        o.ticks
            .iter()
            .all(|t| t.legs.iter().all(|l| l.gain_rad == m_lg))
    );
    assert!(
        o.ticks.iter().any(|t| !t.commands[0].is_release()),
        "never assisted"
    );
}

#[test]
fn exo_off_never_assists() {
    let o = protocol(Mode::ExoOff, 13);
    assert!(
        o.ticks
            .iter()
            .all(|t| t.commands.iter().all(|c| c.is_release()))
    );
    assert!(
        o.score.steps.iter().all(|&n| n > 100),
        "the estimator still runs: {:?}",
        o.score.steps
    );
}

#[test]
fn the_same_seed_gives_bit_identical_telemetry() {
    let (a, b, c) = (
        protocol(Mode::VisionOn, 21),
        protocol(Mode::VisionOn, 21),
        protocol(Mode::VisionOn, 22),
    );
    assert_eq!(a.hash, b.hash);
    assert_ne!(a.hash, c.hash);
}
