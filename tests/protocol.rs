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
    let mut sim = Sim(world.clone());
    let stop = std::sync::atomic::AtomicBool::new(false);
    run_virtual(
        &mut controller,
        &mut devices,
        &mut sim,
        &VirtualConfig::default(),
        &stop,
        &mut |out, truth| {
            scorer.observe(out, truth);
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
    // Nearly every stride got a step start, and so a decision.
    for leg in 0..2 {
        let ratio = s.steps[leg] as f64 / o.strides[leg] as f64;
        assert!(
            ratio > 0.85 && ratio < 1.05,
            "leg {leg}: {} steps for {} strides",
            s.steps[leg],
            o.strides[leg]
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
