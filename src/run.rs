//! `exohal run`: a profile's devices built from the registry, driven by a
//! runner, scored, and summarised.

use exohal_core::{Controller, Leg, Terrain};
use exohal_hal::{
    BuildContext, DeviceKind, Devices, Profile, Registry, RunScore, StepScorer, VirtualConfig,
    run_virtual,
};
use exohal_sim::{SimPlugin, SimRunWorld, WorldConfig};
use exohal_stub::plugin::{ConstantPlugin, StubPlugin};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The built-in plugins.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Box::new(SimPlugin));
    r.register(Box::new(StubPlugin));
    r.register(Box::new(ConstantPlugin));
    r
}

/// What went wrong setting up or running.
#[derive(Debug, thiserror::Error)]
pub enum RunFailure {
    /// The profile cannot run as it is.
    #[error("{origin}: {message}")]
    Setup {
        /// The profile.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A device failed during the run.
    #[error("{0}")]
    Device(#[from] exohal_hal::virtual_time::RunError),
}

/// A safety event as the summary reports it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SafetyEventSummary {
    /// Run time, s.
    pub t_s: f64,
    /// The faults that appeared.
    pub faults: String,
    /// The supervisor's state after it.
    pub state: String,
}

/// Per-leg time under each gain, s.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GainTime {
    /// Assisted with `M_IS`.
    #[serde(rename = "IS")]
    pub incline_stairs: f64,
    /// Assisted with `M_LG`.
    #[serde(rename = "LG")]
    pub level_ground: f64,
    /// Assisted with `M_DS`.
    #[serde(rename = "DS")]
    pub decline_stairs: f64,
    /// Motor released.
    pub released: f64,
}

/// One change of terrain's accuracy.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Transition {
    /// Changes seen over both legs.
    pub count: u64,
    /// Share of correct decisions on the step before.
    pub before: f64,
    /// Share of correct decisions on the step after.
    pub after: f64,
}

/// Everything that depends on the wall clock.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Wall {
    /// Start, seconds since the Unix epoch.
    pub started_at_unix_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// Run time over wall time.
    pub speed_vs_real_time: f64,
}

/// The summary of a run, as printed and as `--json` writes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The profile's origin.
    pub profile: String,
    /// Exo Off, Vision Off or Vision On.
    pub mode: String,
    /// The run's seed.
    pub seed: u64,
    /// Whether Ctrl-C or SIGTERM ended the run early.
    pub interrupted: bool,
    /// Run time, s.
    pub duration_s: f64,
    /// Scored steps per leg.
    pub steps: BTreeMap<&'static str, u64>,
    /// Per-class precision of the per-step decisions, TP / (TP + FP).
    pub step_precision: BTreeMap<&'static str, Option<f64>>,
    /// `confusion[truth][decided]`, classes in IS, LG, DS order.
    pub confusion: [[u64; 3]; 3],
    /// Accuracy on the step before and after each kind of terrain change.
    pub transition_accuracy: BTreeMap<String, Transition>,
    /// Time spent under each gain, per leg.
    pub time_in_gain_s: BTreeMap<&'static str, GainTime>,
    /// Counts of the run.
    pub counts: BTreeMap<&'static str, u64>,
    /// Safety events, in order.
    pub safety_events: Vec<SafetyEventSummary>,
    /// Figures that depend on the wall clock (everything else is
    /// reproducible from the seed).
    pub wall: Wall,
}

/// Builds the profile's devices and runs it in virtual time. `stop` ends the
/// run early (motors ramped to zero first); `progress` is told the share of
/// the run done, now and then.
pub fn run_profile(
    profile: &Profile,
    registry: &Registry,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<Summary, RunFailure> {
    let setup = |message: String| RunFailure::Setup {
        origin: profile.origin.clone(),
        message,
    };
    let world_table = profile.world.as_ref().ok_or_else(|| {
        setup("this profile has no [world]: it drives real hardware, which needs the real-time runner (not available yet)".into())
    })?;
    let world = WorldConfig::build(world_table, profile.run.seed)
        .map_err(|m| setup(format!("[world] {m}")))?;
    let mut sim = SimRunWorld(world.clone());
    let length_m = world.lock().map_or(1.0, |w| w.path().length_m());
    let ctx = |section: &str, leg: Option<Leg>| BuildContext {
        section: section.to_string(),
        leg,
        seed: profile.run.seed,
        world: Some(sim.handle()),
    };
    let plugin = |name: &str| {
        registry
            .get(name)
            .ok_or_else(|| setup(format!("no plugin {name:?}")))
    };
    let e = |e: exohal_core::DeviceError| setup(e.to_string());
    let c = &profile.camera;
    let k = &profile.classifier;
    let mut devices = Devices {
        camera: plugin(&c.plugin)?
            .camera(&c.params, &ctx(&c.section, None))
            .map_err(e)?,
        classifier: plugin(&k.plugin)?
            .classifier(&k.params, &ctx(&k.section, None))
            .map_err(e)?,
        imu: [
            {
                let s = profile.leg_section(DeviceKind::Imu, Leg::Left);
                plugin(&s.plugin)?
                    .imu(&s.params, &ctx(&s.section, Some(Leg::Left)))
                    .map_err(e)?
            },
            {
                let s = profile.leg_section(DeviceKind::Imu, Leg::Right);
                plugin(&s.plugin)?
                    .imu(&s.params, &ctx(&s.section, Some(Leg::Right)))
                    .map_err(e)?
            },
        ],
        motor: [
            {
                let s = profile.leg_section(DeviceKind::Motor, Leg::Left);
                plugin(&s.plugin)?
                    .motor(&s.params, &ctx(&s.section, Some(Leg::Left)))
                    .map_err(e)?
            },
            {
                let s = profile.leg_section(DeviceKind::Motor, Leg::Right);
                plugin(&s.plugin)?
                    .motor(&s.params, &ctx(&s.section, Some(Leg::Right)))
                    .map_err(e)?
            },
        ],
    };
    let mut controller = Controller::new(profile.controller).map_err(|e| setup(e.to_string()))?;
    let config = VirtualConfig {
        rate_hz: profile.run.rate_hz,
        classifier_latency_ms: profile.run.classifier_latency_ms,
        duration_s: profile.run.duration_s,
        ..Default::default()
    };
    let mut scorer = StepScorer::new();
    let mut events = Vec::new();
    let mut rejected = 0u64;
    let started = SystemTime::now();
    let clock = Instant::now();
    let duration_ns = profile.run.duration_s.map(|d| d * 1e9);
    let run = run_virtual(
        &mut controller,
        &mut devices,
        &mut sim,
        &config,
        stop,
        &mut |out, truth| {
            scorer.observe(out, truth);
            if out.t_ns % 1_000_000_000 < 10_000_000 {
                let done = match duration_ns {
                    Some(d) => out.t_ns as f64 / d,
                    None => world
                        .lock()
                        .map_or(0.0, |w| w.sample().distance_m / length_m),
                };
                progress(done.clamp(0.0, 1.0));
            }
            rejected += u64::from(out.rejected_classifications);
            if !out.safety.new.is_empty() {
                events.push(SafetyEventSummary {
                    t_s: out.t_ns as f64 * 1e-9,
                    faults: out.safety.new.to_string(),
                    state: format!("{:?}", out.safety.state).to_lowercase(),
                });
            }
        },
    )?;
    let wall_time_s = clock.elapsed().as_secs_f64();
    let score = scorer.score();
    Ok(summarise(
        profile,
        &score,
        &run,
        rejected,
        events,
        started,
        wall_time_s,
    ))
}

fn summarise(
    profile: &Profile,
    score: &RunScore,
    run: &exohal_hal::VirtualRun,
    rejected: u64,
    safety_events: Vec<SafetyEventSummary>,
    started: SystemTime,
    wall_time_s: f64,
) -> Summary {
    let names = Terrain::ALL.map(|t| t.abbreviation());
    let duration_s = run.duration_ns as f64 * 1e-9;
    Summary {
        profile: profile.origin.clone(),
        mode: profile.run.mode.to_string(),
        seed: profile.run.seed,
        interrupted: run.interrupted,
        duration_s,
        steps: BTreeMap::from([("left", score.steps[0]), ("right", score.steps[1])]),
        step_precision: names
            .iter()
            .zip(score.precision)
            .map(|(n, p)| (*n, p))
            .collect(),
        confusion: score.confusion,
        transition_accuracy: score
            .transitions
            .iter()
            .map(|t| {
                (
                    format!("{}->{}", t.from, t.to),
                    Transition {
                        count: t.count,
                        before: t.before,
                        after: t.after,
                    },
                )
            })
            .collect(),
        time_in_gain_s: Leg::BOTH
            .iter()
            .map(|leg| {
                let a = score.assisted_s[leg.index()];
                (
                    leg.name(),
                    GainTime {
                        incline_stairs: a[0],
                        level_ground: a[1],
                        decline_stairs: a[2],
                        released: score.released_s[leg.index()],
                    },
                )
            })
            .collect(),
        counts: BTreeMap::from([
            ("ticks", run.ticks),
            ("frames", run.frames),
            ("classified", run.classified),
            ("frames_dropped", run.frames_dropped),
            ("classifier_errors", run.classifier_errors),
            ("rejected_classifications", rejected),
        ]),
        safety_events,
        wall: Wall {
            started_at_unix_s: started
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            wall_time_s,
            speed_vs_real_time: if wall_time_s > 0.0 {
                duration_s / wall_time_s
            } else {
                f64::INFINITY
            },
        },
    }
}

impl Summary {
    /// The human-readable summary.
    pub fn render(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let pct = |p: Option<f64>| p.map_or("-".to_string(), |p| format!("{:.1} %", 100.0 * p));
        let _ = writeln!(
            s,
            "exohal run: {} ({}), seed {}, {:.1} s of walking",
            self.profile, self.mode, self.seed, self.duration_s
        );
        let _ = writeln!(
            s,
            "steps: left {}, right {}",
            self.steps["left"], self.steps["right"]
        );
        let _ = writeln!(
            s,
            "per-step precision: IS {}, LG {}, DS {}   (paper: 85.6 %, 97.6 %, 91.1 %)",
            pct(self.step_precision["IS"]),
            pct(self.step_precision["LG"]),
            pct(self.step_precision["DS"])
        );
        let _ = writeln!(s, "confusion (rows truth, columns decided; IS LG DS):");
        for (name, row) in ["IS", "LG", "DS"].iter().zip(self.confusion) {
            let _ = writeln!(s, "  {name} {:>6} {:>6} {:>6}", row[0], row[1], row[2]);
        }
        let _ = writeln!(s, "transitions (accuracy on the step before / after):");
        for (kind, t) in &self.transition_accuracy {
            let _ = writeln!(
                s,
                "  {kind:<7} {:>5.1} % / {:>5.1} %   ({} changes)",
                100.0 * t.before,
                100.0 * t.after,
                t.count
            );
        }
        let _ = writeln!(s, "time in each gain (s):");
        for (leg, g) in &self.time_in_gain_s {
            let _ = writeln!(
                s,
                "  {leg:<5} IS {:>6.1}  LG {:>6.1}  DS {:>6.1}  released {:>6.1}",
                g.incline_stairs, g.level_ground, g.decline_stairs, g.released
            );
        }
        let c = &self.counts;
        let _ = writeln!(
            s,
            "frames {} (classified {}, dropped {}), rejected classifications {}, ticks {}",
            c["frames"],
            c["classified"],
            c["frames_dropped"],
            c["rejected_classifications"],
            c["ticks"]
        );
        let _ = writeln!(s, "safety events: {}", self.safety_events.len());
        for e in &self.safety_events {
            let _ = writeln!(s, "  {:>8.2} s  {}  -> {}", e.t_s, e.faults, e.state);
        }
        let _ = writeln!(
            s,
            "virtual time: {:.1} s of run in {:.2} s of wall time ({:.0}x real time)",
            self.duration_s, self.wall.wall_time_s, self.wall.speed_vs_real_time
        );
        s
    }
}
