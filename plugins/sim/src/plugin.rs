//! The `sim` plugin: camera, IMUs and motors of the simulated exosuit, all
//! reading the world that the profile's `[world]` section describes.

use crate::devices::{
    Renderer, SharedWorld, SimCamera, SimImu, SimMotor, SimMotorConfig, SimWorld,
};
use crate::path::{Path, Segment};
use crate::render::{CameraGeometry, Scene};
use crate::walker::{PaceChange, Stop, WalkerConfig};
use exohal_core::{Camera, DeviceError, ErrorKind, Imu, Leg, Motor, Terrain};
use exohal_hal::profile::registry::{
    BuildContext, DeviceKind, ParamError, ParamSchema, ParamType, Plugin, PluginInfo, config_error,
    default_params, parse_params,
};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// The `[world]` section: the path and how the walker walks it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// `"paper"` for the paper's protocol; absent when `segments` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
    /// The path as a list of segments.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segments: Option<Vec<Segment>>,
    /// Pauses along the way.
    #[serde(default)]
    pub stops: Vec<Stop>,
    /// Changes of pace along the way.
    #[serde(default)]
    pub pace_changes: Vec<PaceChange>,
    /// How the walker walks (speeds, cadences, scatter).
    #[serde(default)]
    pub walker: WalkerConfig,
}

impl WorldConfig {
    /// The parameters of a `[world]` (and a `[course]`): read off the
    /// defaults, with the keys absent by default and the arrays of tables
    /// a default cannot type. The segments' and stops' own keys are
    /// checked by [`WorldConfig::parse`].
    pub fn schema() -> ParamSchema {
        let table_list = || ParamType::Array(Box::new(ParamType::Table));
        ParamSchema::from_defaults(&default_params(&WorldConfig::default()))
            .optional(
                "path",
                ParamType::Str,
                "\"paper\": the paper's protocol (the default when segments is absent)",
            )
            .optional(
                "segments",
                table_list(),
                "the path as segments: { kind = \"level\", length_m }, { kind = \"stairs-up\" or \"stairs-down\", steps, rise_m, tread_m }",
            )
            .typed("stops", table_list())
            .doc("stops", "pauses along the way: { at_m, duration_s }")
            .typed("pace_changes", table_list())
            .doc("pace_changes", "changes of pace along the way: { at_m, factor }")
            .typed("walker.stops", table_list())
            .doc("walker.stops", "as stops")
            .typed("walker.pace_changes", table_list())
            .doc("walker.pace_changes", "as pace_changes")
            // How a person walks: ranges that keep the walk a walk.
            .range("walker.level_speed_m_s", 0.1, 3.0)
            .doc("walker.level_speed_m_s", "walking speed on level ground, m/s")
            .range("walker.level_stride_hz", 0.2, 2.0)
            .doc("walker.level_stride_hz", "stride frequency on level ground, Hz (a stride is two steps)")
            .range("walker.ascent_stride_hz", 0.2, 2.0)
            .doc("walker.ascent_stride_hz", "stride frequency going up stairs, Hz")
            .range("walker.descent_stride_hz", 0.2, 2.0)
            .doc("walker.descent_stride_hz", "stride frequency going down stairs, Hz")
            .range("walker.period_scatter", 0.0, 0.5)
            .doc("walker.period_scatter", "relative step-to-step scatter of the stride period (standard deviation)")
            .range("walker.amplitude_scatter", 0.0, 0.5)
            .doc("walker.amplitude_scatter", "relative step-to-step scatter of the hip range of motion")
            .range("walker.standing_deg", -30.0, 60.0)
            .doc("walker.standing_deg", "hip flexion while standing, degrees")
    }

    /// Parses a `[world]` table and builds its path.
    pub fn parse(table: &toml::Table) -> Result<(WorldConfig, Path), ParamError> {
        let config: WorldConfig = parse_params(table)?;
        let path = match (&config.path, &config.segments) {
            (Some(p), None) if p == "paper" => Path::paper_protocol(),
            (Some(p), None) => {
                return Err(ParamError::new(
                    "path",
                    "\"paper\" (or a segments list instead)",
                    format!("{p:?}"),
                ));
            }
            (None, Some(segments)) => Path::new(segments.clone())
                .map_err(|e| ParamError::new("segments", "a walkable list of segments", e))?,
            (None, None) => Path::paper_protocol(),
            (Some(_), Some(_)) => {
                return Err(ParamError::new(
                    "segments",
                    "either path or segments, not both",
                    "both",
                ));
            }
        };
        Ok((config, path))
    }

    /// The shared world this section describes, walked from `seed`.
    pub fn build(table: &toml::Table, seed: u64) -> Result<SharedWorld, ParamError> {
        let (config, path) = Self::parse(table)?;
        // Stops and pace changes may be given at [world] or [world.walker].
        let mut walker = config.walker.clone();
        walker.stops.extend(config.stops.iter().copied());
        walker
            .pace_changes
            .extend(config.pace_changes.iter().copied());
        Ok(SimWorld::new(path, walker, seed))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct CameraParams {
    /// Frames per second.
    fps: f64,
    /// Nearest ground that labels a frame, m ahead of the walker: by default
    /// where the default mount's picture begins (0.54 m, rounded up).
    view_near_m: f64,
    /// Farthest ground in view, m ahead of the walker.
    view_far_m: f64,
    /// Frame width, pixels.
    width: u32,
    /// Frame height, pixels.
    height: u32,
    /// Render pixels: `true`, `false`, or absent for "when the classifier
    /// reads pixels".
    #[serde(skip_serializing_if = "Option::is_none")]
    render: Option<bool>,
    /// Where the camera sits on the belt and how it sees.
    mount: CameraGeometry,
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            fps: 30.0,
            view_near_m: 0.55,
            view_far_m: 1.4,
            width: 400,
            height: 400,
            render: None,
            mount: CameraGeometry::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct ImuParams {
    /// Standard deviation of the hip-angle noise, degrees.
    noise_deg: f64,
}

impl Default for ImuParams {
    fn default() -> Self {
        Self { noise_deg: 0.5 }
    }
}

/// The `sim` plugin.
pub struct SimPlugin;

fn world(ctx: &BuildContext) -> Result<SharedWorld, DeviceError> {
    ctx.world
        .clone()
        .and_then(|w| w.downcast::<Mutex<SimWorld>>().ok())
        .ok_or_else(|| {
            DeviceError::new(
                ErrorKind::Config,
                format!(
                    "[{}]: the sim plugin needs a [world] section in the profile",
                    ctx.section
                ),
            )
        })
}

fn lock_path(world: &SharedWorld) -> Result<std::sync::MutexGuard<'_, SimWorld>, DeviceError> {
    world
        .lock()
        .map_err(|_| DeviceError::new(ErrorKind::Other, "sim world: poisoned"))
}

impl Plugin for SimPlugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "sim",
            version: env!("CARGO_PKG_VERSION"),
            summary: "simulated walker's thigh IMUs, a camera looking ahead along the path, motors pulling a tendon",
            kinds: &[DeviceKind::Camera, DeviceKind::Imu, DeviceKind::Motor],
        }
    }

    fn schema(&self, kind: DeviceKind) -> ParamSchema {
        match kind {
            DeviceKind::Camera => {
                let schema = ParamSchema::from_defaults(&default_params(&CameraParams::default()))
                    .range("fps", 1.0, 240.0)
                    .range("view_near_m", 0.0, 10.0)
                    .range("view_far_m", 0.0, 20.0)
                    .range("width", 1.0, 4096.0)
                    .range("height", 1.0, 4096.0)
                    .optional(
                        "render",
                        ParamType::Bool,
                        "render pixels (absent: when the classifier reads them)",
                    );
                CameraGeometry::RANGES
                    .iter()
                    .fold(schema, |schema, (key, low, high)| {
                        schema.range(&format!("mount.{key}"), *low, *high)
                    })
            }
            DeviceKind::Imu => ParamSchema::from_defaults(&default_params(&ImuParams::default()))
                .range("noise_deg", 0.0, 90.0),
            DeviceKind::Motor => {
                let schema =
                    ParamSchema::from_defaults(&default_params(&SimMotorConfig::default()));
                let keys: Vec<String> = schema.specs().iter().map(|s| s.key.clone()).collect();
                // Every dynamic quantity is finite and not negative; the
                // slack may be (a tendon pre-tensioned at 0).
                keys.iter().fold(schema, |schema, key| match key.as_str() {
                    "tendon_slack_m" => schema.range(key, -1.0, 1.0),
                    _ => schema.range(key, 0.0, f64::INFINITY),
                })
            }
            DeviceKind::Classifier => ParamSchema::new(),
        }
    }

    fn validate(&self, kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        if kind == DeviceKind::Camera {
            let p: CameraParams = parse_params(params)?;
            if p.view_far_m < p.view_near_m {
                return Err(ParamError::new(
                    "view_far_m",
                    format!("at least view_near_m ({} m)", p.view_near_m),
                    p.view_far_m,
                ));
            }
        }
        Ok(())
    }

    fn camera(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Camera + Send>, DeviceError> {
        let p: CameraParams = parse_params(params).map_err(|e| config_error(&ctx.section, e))?;
        let world = world(ctx)?;
        let camera = SimCamera::new(world.clone(), p.fps, p.view_near_m, p.view_far_m)?;
        if !p.render.unwrap_or(ctx.pixels_needed) {
            return Ok(Box::new(camera));
        }
        let scene = Scene::new(lock_path(&world)?.path(), ctx.seed);
        let renderer = Renderer {
            scene,
            geometry: p.mount,
            width: p.width,
            height: p.height,
        };
        Ok(Box::new(camera.with_renderer(renderer)))
    }

    fn imu(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Imu + Send>, DeviceError> {
        let p: ImuParams = parse_params(params).map_err(|e| config_error(&ctx.section, e))?;
        let leg = ctx.leg.unwrap_or(Leg::Left);
        Ok(Box::new(SimImu::new(
            world(ctx)?,
            leg,
            p.noise_deg,
            ctx.seed,
        )?))
    }

    fn motor(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Motor + Send>, DeviceError> {
        let p: SimMotorConfig = parse_params(params).map_err(|e| config_error(&ctx.section, e))?;
        Ok(Box::new(SimMotor::new(
            world(ctx)?,
            ctx.leg.unwrap_or(Leg::Left),
            p,
        )))
    }
}

/// The walker's body as wire-level emulators of real sensors see it: the
/// hip of each leg at the world's current time.
pub struct SimBody(pub SharedWorld);

impl exohal_hal::BodyMotion for SimBody {
    fn hip(&self, leg: Leg) -> (f64, f64) {
        self.0.lock().map_or((0.0, 0.0), |w| {
            let s = w.sample();
            (
                s.hip_deg[leg.index()].to_radians(),
                s.hip_velocity_deg_s[leg.index()].to_radians(),
            )
        })
    }

    fn t_ns(&self) -> Option<u64> {
        self.0.lock().ok().map(|w| w.t_ns())
    }
}

/// The walker's body moving in wall-clock time, for an emulator served
/// to outside clients (`exohal emulate bno055`): each look advances the
/// world to the time since the body was made.
pub struct WallClockBody {
    world: SharedWorld,
    started: std::time::Instant,
}

impl WallClockBody {
    /// A walker with the default gait on the paper's protocol, seeded,
    /// starting now.
    pub fn paper(seed: u64) -> Self {
        Self {
            world: SimWorld::new(Path::paper_protocol(), WalkerConfig::default(), seed),
            started: std::time::Instant::now(),
        }
    }
}

impl exohal_hal::BodyMotion for WallClockBody {
    fn hip(&self, leg: Leg) -> (f64, f64) {
        self.world.lock().map_or((0.0, 0.0), |mut w| {
            w.advance_to(self.started.elapsed().as_nanos() as u64);
            let s = w.sample();
            (
                s.hip_deg[leg.index()].to_radians(),
                s.hip_velocity_deg_s[leg.index()].to_radians(),
            )
        })
    }
}

/// The world as the virtual-time runner drives it.
pub struct SimRunWorld(pub SharedWorld);

impl SimRunWorld {
    /// The handle plugins downcast from [`BuildContext::world`].
    pub fn handle(&self) -> Arc<dyn std::any::Any + Send + Sync> {
        self.0.clone()
    }
}

impl exohal_hal::World for SimRunWorld {
    fn advance_to(&mut self, t_ns: u64) {
        if let Ok(mut w) = self.0.lock() {
            w.advance_to(t_ns);
        }
    }

    fn finished(&self) -> bool {
        self.0.lock().map_or(true, |w| w.finished())
    }

    fn truth(&self, leg: Leg) -> Option<Terrain> {
        self.0
            .lock()
            .ok()
            .map(|w| w.sample().stride_terrain[leg.index()])
    }

    fn distance_m(&self) -> Option<f64> {
        self.0.lock().ok().map(|w| w.sample().distance_m)
    }
}

/// The simulated world as a run's world: the profile's `[world]` (and its
/// `[course]`, the path eval measures a recording's distance along, checked
/// alike).
pub struct SimWorldPlugin;

impl exohal_hal::WorldPlugin for SimWorldPlugin {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn tables(&self) -> Vec<exohal_hal::WorldTable> {
        vec![
            exohal_hal::WorldTable {
                name: "world",
                doc: "the simulated walk: its path, stops, changes of pace and walker",
                schema: WorldConfig::schema(),
                opens_world: true,
            },
            exohal_hal::WorldTable {
                name: "course",
                doc: "the path a real walk took (path or segments, as in [world]), for exohal eval's cost of transport",
                schema: WorldConfig::schema(),
                opens_world: false,
            },
        ]
    }

    fn check(&self, profile: &exohal_hal::Profile) -> Result<(), ParamError> {
        for key in ["world", "course"] {
            if let Some(table) = profile.world_table(key) {
                WorldConfig::parse(table).map_err(|e| e.under(key))?;
            }
        }
        Ok(())
    }

    fn open(
        &self,
        profile: &exohal_hal::Profile,
    ) -> Result<exohal_hal::RunWorld, exohal_hal::WorldError> {
        let table = profile
            .world_table("world")
            .ok_or(exohal_hal::WorldError::NoTable("world"))?;
        let shared = WorldConfig::build(table, profile.run.seed).map_err(|e| e.under("world"))?;
        let sim = SimRunWorld(shared.clone());
        let handle = sim.handle();
        let length_m = shared.lock().map_or(1.0, |w| w.path().length_m());
        let walked = shared.clone();
        Ok(exohal_hal::RunWorld {
            world: Box::new(sim),
            handle,
            body: Some(Arc::new(SimBody(shared))),
            progress: Box::new(move |_t_ns| {
                walked
                    .lock()
                    .map_or(0.0, |w| w.sample().distance_m / length_m)
            }),
            stopped_early: Box::new(|| None),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SynthConfig;

    #[test]
    fn the_label_window_starts_where_the_default_picture_does() {
        // A frame's label must be something its picture shows: the window
        // starts at the bottom of the default mount's picture (0.54 m),
        // rounded up, for the sim camera and for the training pictures alike.
        let picture_starts_m = CameraGeometry::default().nearest_ground_m();
        for near in [
            CameraParams::default().view_near_m,
            SynthConfig::default().view_near_m,
        ] {
            assert!(
                (picture_starts_m..picture_starts_m + 0.05).contains(&near),
                "window from {near} m, picture from {picture_starts_m} m"
            );
        }
    }
}
