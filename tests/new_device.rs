//! docs/new-device.md, proved: the built-in IMU plugin it walks through is
//! this file's code (the page quotes it verbatim, checked below), and it runs
//! registered beside the built-in plugins, in a session, recorded, replayed
//! bit for bit, and refused with a clear error when its parameter is bad.

use exohal_core::{CalibrationStatus, DeviceError, ErrorKind, Imu, ImuSample, Leg};
use exohal_hal::plugin::fault::onset;
use exohal_hal::plugin::{FaultOffer, InjectableFault};
use exohal_hal::profile::registry::{ParamSchema, config_error, default_params, parse_params};
use exohal_hal::{BodyMotion, BuildContext, DeviceKind, Plugin, PluginInfo};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Parameters of `plugin = "tilted"`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TiltedParams {
    /// How far the sensor sits off the thigh's axis, degrees: it reads the
    /// hip angle plus this.
    pub tilt_deg: f64,
}

impl Default for TiltedParams {
    fn default() -> Self {
        Self { tilt_deg: 5.0 }
    }
}

impl TiltedParams {
    /// Its parameters, declared once: names, types and defaults from the
    /// struct, the range here. The host checks a profile against it.
    fn schema() -> ParamSchema {
        ParamSchema::from_defaults(&default_params(&Self::default()))
            .range("tilt_deg", -30.0, 30.0)
            .doc("tilt_deg", "how far the sensor sits off the thigh, degrees")
    }
}

/// A thigh IMU on the simulated body, mounted `tilt_rad` off the thigh.
pub struct TiltedImu {
    body: Arc<dyn BodyMotion>,
    leg: Leg,
    tilt_rad: f64,
    last_ns: Option<u64>,
    /// From this time on (run time, ns) it reads what it read then: the
    /// injected fault `stuck`.
    stuck_from_ns: Option<u64>,
    stuck_at: Option<(f64, f64)>,
}

impl Imu for TiltedImu {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let Some(t_ns) = self.body.t_ns() else {
            return Err(DeviceError::new(
                ErrorKind::Config,
                "the tilted IMU needs a body that keeps time (a [world])",
            ));
        };
        if self.last_ns.is_some_and(|last| t_ns <= last) {
            return Ok(None);
        }
        self.last_ns = Some(t_ns);
        let mut reading = self.body.hip(self.leg);
        if self.stuck_from_ns.is_some_and(|from| t_ns >= from) {
            reading = *self.stuck_at.get_or_insert(reading);
        }
        let (angle, velocity) = reading;
        Ok(Some(ImuSample {
            t_ns,
            hip_flexion_rad: angle + self.tilt_rad,
            hip_velocity_rad_s: velocity,
            calibration: CalibrationStatus::FULL,
        }))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// `plugin = "tilted"`.
pub struct TiltedPlugin;

impl Plugin for TiltedPlugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "tilted",
            version: env!("CARGO_PKG_VERSION"),
            summary: "thigh IMU on the simulated body, mounted off the thigh's axis",
            kinds: &[DeviceKind::Imu],
        }
    }

    fn schema(&self, _kind: DeviceKind) -> ParamSchema {
        TiltedParams::schema()
    }

    fn imu(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Imu + Send>, DeviceError> {
        let p: TiltedParams = parse_params(params).map_err(|e| config_error(&ctx.section, e))?;
        let body = ctx.body.clone().ok_or_else(|| {
            DeviceError::new(
                ErrorKind::Config,
                format!("[{}] needs a simulated body: add a [world]", ctx.section),
            )
        })?;
        Ok(Box::new(TiltedImu {
            body,
            leg: ctx.leg.unwrap_or(Leg::Left),
            tilt_rad: p.tilt_deg.to_radians(),
            last_ns: None,
            stuck_from_ns: onset(&ctx.faults, "stuck"),
            stuck_at: None,
        }))
    }

    fn fault_offer(&self, kind: DeviceKind) -> Option<FaultOffer> {
        (kind == DeviceKind::Imu).then_some(FaultOffer {
            devices: "tilted IMU",
            when: "any parameters",
            faults: TILTED_FAULTS,
        })
    }

    fn injectable_faults(
        &self,
        _kind: DeviceKind,
        _params: &toml::Table,
    ) -> &'static [InjectableFault] {
        TILTED_FAULTS
    }
}

/// What `exohal run --fault imu.left:stuck@T_S` does to it.
const TILTED_FAULTS: &[InjectableFault] = &[InjectableFault {
    name: "stuck",
    does: "the reading freezes where it was, as a sensor whose fusion hung",
}];

// What the page's steps 5 and 6 do, without a crate of its own.

use exohal_hal::{Operator, Pacing, run_session};
use std::path::{Path, PathBuf};

use crate::common;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn registry() -> exohal_hal::Registry {
    let mut r = exohal::builtin::registry();
    r.register(Box::new(TiltedPlugin));
    r
}

/// The shipped `sim` profile with both IMU sections changed, as step 6 has it.
fn profile_file(name: &str, left_tilt: &str) -> PathBuf {
    let sim = std::fs::read_to_string(Path::new(ROOT).join("profiles/sim.toml")).unwrap();
    let imus = format!(
        "[imu.left]\nplugin = \"tilted\"\ntilt_deg = {left_tilt}\n\n[imu.right]\nplugin = \"tilted\"\ntilt_deg = -3.0\n"
    );
    let start = sim.find("[imu.left]").unwrap();
    let end = sim.find("[motor.left]").unwrap();
    let text = format!("{}{imus}\n{}", &sim[..start], &sim[end..]);
    let path = common::temp("new_device", name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_page_quotes_this_code_verbatim() {
    let page = std::fs::read_to_string(Path::new(ROOT).join("docs/new-device.md")).unwrap();
    let here = std::fs::read_to_string(Path::new(ROOT).join("tests/new_device.rs")).unwrap();
    let mut quoted = 0;
    for block in page.split("```rust\n").skip(1) {
        let code = block.split("```").next().unwrap();
        if code.starts_with("r.register(") {
            // Step 5's line, for src/builtin.rs: the shape of its lines there.
            let builtin = std::fs::read_to_string(Path::new(ROOT).join("src/builtin.rs")).unwrap();
            assert!(
                builtin.contains("    r.register(Box::new(exohal_"),
                "{builtin}"
            );
            continue;
        }
        assert!(
            here.contains(code),
            "docs/new-device.md quotes code this file lacks:\n{code}"
        );
        quoted += 1;
    }
    assert_eq!(
        quoted, 5,
        "the parameters, the device, the plugin, its fault and the imports"
    );
}

#[test]
fn the_new_imu_runs_records_and_replays_bit_for_bit() {
    let registry = registry();
    let info = registry
        .get("tilted")
        .expect("registered")
        .parameters(DeviceKind::Imu);
    assert_eq!(info["tilt_deg"].as_float(), Some(5.0));
    let file = profile_file("tilted.toml", "5.0");
    let recording = common::temp("new_device", "tilted.mcap");
    let _ = std::fs::remove_file(&recording);
    let sets = vec![
        "run.duration_s=20".to_string(),
        format!("run.record={}", recording.display()),
    ];
    let profile = registry
        .load_profile(file.to_str().unwrap(), &sets, None)
        .unwrap();
    assert_eq!(profile.imu[0].plugin, "tilted");
    let report = run_session(
        &profile,
        &registry,
        Pacing::Virtual,
        &Operator::new(),
        &mut |_| {},
    )
    .unwrap();
    assert!(
        report.safety_events.is_empty(),
        "{:?}",
        report.safety_events
    );
    assert!(
        report.decisions.steps["left"] >= 15,
        "{:?}",
        report.decisions.steps
    );
    assert!(
        report.decisions.steps["right"] >= 15,
        "{:?}",
        report.decisions.steps
    );
    let assisted = &report.time_in_gain_s["left"];
    assert!(
        assisted.level_ground > 10.0,
        "assisted on level ground: {assisted:?}"
    );
    let check = exohal_analysis::replay::check(&recording, &registry).unwrap();
    assert!(check.divergence.is_none(), "{check:?}");
}

#[test]
fn a_bad_tilt_is_refused_naming_the_file_section_and_range() {
    let file = profile_file("too-tilted.toml", "50.0");
    let e = registry()
        .load_profile(file.to_str().unwrap(), &[], None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("too-tilted.toml:")
            && e.contains("imu.left.tilt_deg")
            && e.contains("expected a number in [-30, 30], found 50"),
        "{e}"
    );
}

#[test]
fn the_new_imu_s_fault_needs_nothing_outside_its_plugin() {
    // Its fault is its crate's code only: the registry is the built-in one
    // plus the one line of step 5, and hal offers the fault in `--fault`'s
    // help, checks a profile's [[faults]] against it and hands it to the
    // factory.
    let registry = registry();
    let help = registry.fault_help();
    assert!(
        help.contains(
            "imu.left / imu.right (tilted IMU: plugin tilted with any parameters): stuck"
        ),
        "{help}"
    );
    let file = profile_file("tilted-stuck.toml", "5.0");
    let mut profile = registry
        .load_profile(
            file.to_str().unwrap(),
            &["run.duration_s=12".to_string()],
            None,
        )
        .unwrap();
    let stuck: exohal_hal::FaultSpec = "imu.left:stuck@5".parse().unwrap();
    registry.add_faults(&mut profile, &[stuck]).unwrap();
    let melt: exohal_hal::FaultSpec = "imu.left:melt@5".parse().unwrap();
    let e = registry
        .add_faults(&mut profile.clone(), &[melt])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("imu.left has no fault \"melt\"; plugin \"tilted\" injects stuck here"),
        "{e}"
    );
    let report = run_session(
        &profile,
        &registry,
        Pacing::Virtual,
        &Operator::new(),
        &mut |_| {},
    )
    .unwrap();
    // The stuck reading stops assistance: an IMU fault of the supervisor
    // on that leg (no new sample, or a frozen one), after the onset and
    // within the limits of either.
    let first = report
        .safety_events
        .first()
        .unwrap_or_else(|| panic!("no safety event: {:?}", report.safety_events));
    assert_eq!(first.device, "imu.left", "{first:?}");
    assert!(first.kind.starts_with("imu-"), "{first:?}");
    assert!((5.0..6.5).contains(&first.t_s), "{first:?}");
}
