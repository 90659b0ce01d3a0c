//! `Controller::tick` never allocates: a counting global allocator watches
//! ticks that cover a vote decision at every step start, classifications
//! (valid and invalid), a fault with its ramp, and re-arming.
//!
//! The allocator needs `unsafe`, which is why it lives here and never in
//! core/src.

mod support;

use exohal_core::assist::DecisionRule;
use exohal_core::{Classification, Controller, ControllerConfig, Terrain, TickInput};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use support::rig::Rig;

struct Counting;

thread_local! {
    // Per thread: only the ticking thread's allocations count, not the test
    // harness's own on its other threads (which, on a loaded machine, it
    // makes while a tick runs). `const`, so reading it never allocates.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.get() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.get() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn tick_does_not_allocate() {
    // Under each decision rule (the filter is the default), and the filter
    // with a lead (its history of beliefs).
    for (rule, lead_ms) in [
        (DecisionRule::Filter, 0.0),
        (DecisionRule::Filter, 450.0),
        (DecisionRule::Paper, 0.0),
    ] {
        tick_does_not_allocate_under(rule, lead_ms);
    }
}

fn tick_does_not_allocate_under(rule: DecisionRule, lead_ms: f64) {
    let mut config = ControllerConfig {
        decision: rule,
        ..ControllerConfig::default()
    };
    config.vote.filter.lead_ms = lead_ms;
    let mut controller = Controller::new(config).unwrap();
    let mut rig = Rig::new(100.0, 1.0);
    let classes: Vec<Classification> = (0..3)
        .map(|i| Classification {
            t_ns: 0,
            terrain: Terrain::ALL[i],
            confidence: 0.7,
            probabilities: [0.1, 0.7, 0.2],
        })
        .collect();
    let bad = [Classification {
        t_ns: 0,
        terrain: Terrain::LevelGround,
        confidence: f32::NAN,
        probabilities: [0.0; 3],
    }];
    let mut steps = 0;
    let mut releases = 0;
    let mut assisted = 0;
    for k in 0..3000u64 {
        let mut batch = [classes[(k / 300 % 3) as usize]; 1];
        batch[0].t_ns = rig.t_ns;
        let classifications: &[Classification] = if k % 97 == 0 {
            &bad
        } else if k % 3 == 0 {
            &batch
        } else {
            &[]
        };
        let mut imu = [Some(rig.imu(0)), Some(rig.imu(1))];
        if (2000..2010).contains(&k) {
            imu[1] = None; // the right IMU goes silent for 100 ms: a fault
        }
        let input = TickInput {
            t_ns: rig.t_ns,
            imu,
            motor: [Some(rig.motor(0)), Some(rig.motor(1))],
            classifications,
        };
        COUNTING.set(k >= 500);
        if k % 700 == 600 {
            // An operator's change between two ticks, as a runner hands it.
            let mut settings = controller.assist();
            settings.gains.level_ground = 0.8 + (k % 3) as f64 * 0.1;
            controller.set_assist(settings).expect("gains in range");
        }
        let out = controller.tick(&input);
        if k == 50 || k == 2300 {
            controller.arm().expect("arming with every input fresh");
        }
        COUNTING.set(false);
        if k >= 500 {
            steps += out.legs.iter().filter(|l| l.step_start).count();
            releases += out.commands.iter().filter(|c| c.is_release()).count();
            assisted += out.commands.iter().filter(|c| !c.is_release()).count();
        }
        rig.step(&out.commands);
    }
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "tick allocated under {rule}"
    );
    // The window really covered what the doc says.
    assert!(steps > 40, "only {steps} step starts under {rule}");
    assert!(
        releases > 0 && assisted > 0,
        "releases {releases}, assisted {assisted}"
    );
}
