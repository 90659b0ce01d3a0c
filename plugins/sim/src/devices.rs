//! The simulated exosuit's devices, all reading one shared [`SimWorld`]:
//! two thigh IMUs, a camera that looks ahead along the path, and two motors
//! pulling a tendon.
//!
//! The world's time is set by the runner ([`SimWorld::advance_to`]); the
//! devices report what exists at that time, as real devices report the
//! newest sample. In virtual time that makes a run deterministic.

use crate::path::Path;
use crate::render::{CameraGeometry, Scene};
use crate::walker::{Walker, WalkerConfig, WalkerSample};
use exohal_core::{
    CalibrationStatus, Camera, DeviceError, ErrorKind, Frame, Imu, ImuSample, Leg, Motor,
    MotorCommand, MotorFault, MotorState, PixelFormat, Terrain, TruthChange, TruthChanges,
};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use std::sync::{Arc, Mutex, MutexGuard};

/// The walker and the time, shared by every simulated device.
#[derive(Debug)]
pub struct SimWorld {
    walker: Walker,
    sample: WalkerSample,
    t_ns: u64,
}

/// A handle on the shared world.
pub type SharedWorld = Arc<Mutex<SimWorld>>;

impl SimWorld {
    /// A world where a walker with `config` walks `path` from `seed`.
    pub fn new(path: Path, config: WalkerConfig, seed: u64) -> SharedWorld {
        let mut walker = Walker::new(path, config, seed);
        let sample = walker.advance_to(0.0);
        Arc::new(Mutex::new(Self {
            walker,
            sample,
            t_ns: 0,
        }))
    }

    /// Moves the world to `t_ns` (never backwards).
    pub fn advance_to(&mut self, t_ns: u64) {
        if t_ns > self.t_ns {
            self.t_ns = t_ns;
            self.sample = self.walker.advance_to(t_ns as f64 * 1e-9);
        }
    }

    /// When the walker will have walked to `distance_m`, looking at most
    /// `horizon_s` ahead: the walker's own future (a copy of it walked on
    /// in 10 ms steps, its stops and pace changes included), `None` if it
    /// does not get there in time.
    pub fn time_at_distance(&self, distance_m: f64, horizon_s: f64) -> Option<u64> {
        const STEP_NS: u64 = 10_000_000;
        let mut walker = self.walker.clone();
        let (mut t_ns, mut d) = (self.t_ns, self.sample.distance_m);
        if d >= distance_m {
            return Some(t_ns);
        }
        let end_ns = self.t_ns.saturating_add((horizon_s * 1e9) as u64);
        while t_ns < end_ns {
            let next_ns = t_ns + STEP_NS;
            let sample = walker.advance_to(next_ns as f64 * 1e-9);
            if sample.distance_m >= distance_m {
                // Between the two steps, in proportion.
                let share = (distance_m - d) / (sample.distance_m - d);
                return Some(t_ns + (share * STEP_NS as f64) as u64);
            }
            if sample.finished {
                return None;
            }
            (t_ns, d) = (next_ns, sample.distance_m);
        }
        None
    }

    /// The world's time.
    pub fn t_ns(&self) -> u64 {
        self.t_ns
    }

    /// The walker's state now.
    pub fn sample(&self) -> &WalkerSample {
        &self.sample
    }

    /// The path.
    pub fn path(&self) -> &Path {
        self.walker.path()
    }

    /// Whether the walker reached the end of the path.
    pub fn finished(&self) -> bool {
        self.sample.finished
    }
}

fn lock(world: &SharedWorld) -> Result<MutexGuard<'_, SimWorld>, DeviceError> {
    world.lock().map_err(|_| {
        DeviceError::new(
            ErrorKind::Other,
            "sim world: a device panicked while holding it",
        )
    })
}

/// A thigh IMU: the walker's hip angle and velocity plus Gaussian noise.
#[derive(Debug)]
pub struct SimImu {
    world: SharedWorld,
    leg: Leg,
    noise: Normal<f64>,
    rng: StdRng,
    last_ns: Option<u64>,
}

impl SimImu {
    /// The IMU on `leg`, with `noise_deg` of angle noise (standard deviation).
    pub fn new(
        world: SharedWorld,
        leg: Leg,
        noise_deg: f64,
        seed: u64,
    ) -> Result<Self, DeviceError> {
        let noise = Normal::new(0.0, noise_deg.to_radians()).map_err(|_| {
            DeviceError::new(
                ErrorKind::Config,
                format!("sim imu.{leg}: noise_deg must be finite and >= 0, got {noise_deg}"),
            )
        })?;
        Ok(Self {
            world,
            leg,
            noise,
            rng: StdRng::seed_from_u64(seed ^ (leg as u64 + 1)),
            last_ns: None,
        })
    }
}

impl Imu for SimImu {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let (t_ns, hip, velocity) = {
            let w = lock(&self.world)?;
            let s = w.sample();
            (
                w.t_ns(),
                s.hip_deg[self.leg.index()],
                s.hip_velocity_deg_s[self.leg.index()],
            )
        };
        if self.last_ns.is_some_and(|last| t_ns <= last) {
            return Ok(None);
        }
        self.last_ns = Some(t_ns);
        Ok(Some(ImuSample {
            t_ns,
            hip_flexion_rad: hip.to_radians() + self.noise.sample(&mut self.rng),
            hip_velocity_rad_s: velocity.to_radians(),
            calibration: CalibrationStatus::FULL,
        }))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// The belt camera: a frame every `1/fps` seconds, tagged with the true
/// terrain in view, the stretch from `view_near_m` to `view_far_m` ahead of
/// the walker ([`Path::salient_terrain`]: stairs win when any are in view).
/// With a [`Renderer`] it renders the view as RGB; without one a frame is
/// 0 × 0 and carries only the truth (for classifiers that read nothing else).
#[derive(Debug)]
pub struct SimCamera {
    world: SharedWorld,
    period_ns: u64,
    view_m: (f64, f64),
    next_ns: u64,
    renderer: Option<Renderer>,
    frames: u64,
    changes: ChangeTracker,
}

/// What the camera knows of the changes of its truth: the last one and
/// the next one.
#[derive(Debug, Default)]
struct ChangeTracker {
    truth: Option<Terrain>,
    /// Changes seen so far: the index of the next one.
    seen: u32,
    previous: Option<TruthChange>,
    next: Option<TruthChange>,
    /// When to look ahead again after finding nothing within
    /// [`FORESIGHT_S`].
    look_again_ns: u64,
}

/// How far ahead the camera foresees a change, s.
const FORESIGHT_S: f64 = 20.0;
/// How long a look ahead that found nothing holds, s.
const LOOK_AGAIN_S: f64 = 1.0;

impl ChangeTracker {
    /// The changes around a frame at `t_ns` whose truth is `truth`, in
    /// `world` seen from `view_m` ahead.
    fn update(
        &mut self,
        t_ns: u64,
        truth: Terrain,
        world: &SimWorld,
        view_m: (f64, f64),
    ) -> TruthChanges {
        if let Some(before) = self.truth.filter(|&before| before != truth) {
            // It happened between the last frame and this one: when the
            // last frame foresaw it, if it foresaw this one.
            let foreseen = self
                .next
                .filter(|n| n.to == truth && n.t_ns <= t_ns)
                .map_or(t_ns, |n| n.t_ns);
            self.previous = Some(TruthChange {
                index: self.seen,
                t_ns: foreseen,
                from: before,
                to: truth,
            });
            self.seen += 1;
            self.next = None;
        }
        self.truth = Some(truth);
        // The walker's future is fixed: a change foreseen stays foreseen.
        let stale = self.next.is_some_and(|n| n.index != self.seen);
        if stale || (self.next.is_none() && t_ns >= self.look_again_ns) {
            let distance_m = world.sample().distance_m;
            self.next = world
                .path()
                .next_salient_change(distance_m, view_m)
                .and_then(|(at_m, from, to)| {
                    let at_ns = world.time_at_distance(at_m, FORESIGHT_S)?;
                    Some(TruthChange {
                        index: self.seen,
                        t_ns: at_ns.max(t_ns),
                        from,
                        to,
                    })
                });
            if self.next.is_none() {
                self.look_again_ns = t_ns.saturating_add((LOOK_AGAIN_S * 1e9) as u64);
            }
        }
        TruthChanges {
            previous: self.previous,
            next: self.next,
        }
    }
}

/// What the camera renders with: the scene, the lens and the frame size.
#[derive(Clone, Debug)]
pub struct Renderer {
    /// The path's surfaces.
    pub scene: Scene,
    /// Where the camera sits and how it sees.
    pub geometry: CameraGeometry,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
}

impl SimCamera {
    /// A camera at `fps` frames per second that sees from `view_near_m` to
    /// `view_far_m` ahead.
    pub fn new(
        world: SharedWorld,
        fps: f64,
        view_near_m: f64,
        view_far_m: f64,
    ) -> Result<Self, DeviceError> {
        if !(1.0..=240.0).contains(&fps)
            || !(0.0..=10.0).contains(&view_near_m)
            || !(view_near_m..=20.0).contains(&view_far_m)
        {
            return Err(DeviceError::new(
                ErrorKind::Config,
                format!(
                    "sim camera: expected fps in 1-240 and 0 <= view_near_m <= view_far_m <= 20, got {fps}, {view_near_m} and {view_far_m}"
                ),
            ));
        }
        Ok(Self {
            world,
            period_ns: (1e9 / fps).round() as u64,
            view_m: (view_near_m, view_far_m),
            next_ns: 0,
            renderer: None,
            frames: 0,
            changes: ChangeTracker::default(),
        })
    }

    /// Renders every frame with `renderer` from now on.
    pub fn with_renderer(mut self, renderer: Renderer) -> Self {
        self.renderer = Some(renderer);
        self
    }

    /// The true terrain the camera sees now.
    pub fn terrain_in_view(world: &SimWorld, view_m: (f64, f64)) -> Terrain {
        let d = world.sample().distance_m;
        world.path().salient_terrain(d + view_m.0, d + view_m.1)
    }
}

impl Camera for SimCamera {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        let w = lock(&self.world)?;
        let t_ns = w.t_ns();
        if t_ns < self.next_ns {
            return Ok(None);
        }
        // Frames are due on a fixed grid; a late read gets the newest one.
        self.next_ns = (t_ns / self.period_ns + 1) * self.period_ns;
        let truth = Self::terrain_in_view(&w, self.view_m);
        let at_m = w.sample().distance_m;
        let truth_changes = self.changes.update(t_ns, truth, &w, self.view_m);
        drop(w);
        self.frames += 1;
        let (width, height, data) = match &self.renderer {
            Some(r) => {
                let mut rgb = Vec::new();
                r.scene.render(
                    at_m,
                    &r.geometry,
                    r.width as usize,
                    r.height as usize,
                    self.frames,
                    &mut rgb,
                );
                (r.width, r.height, rgb)
            }
            None => (0, 0, Vec::new()),
        };
        Ok(Some(Frame {
            t_ns,
            width,
            height,
            format: PixelFormat::Rgb8,
            data,
            truth: Some(truth),
            truth_changes: Some(truth_changes),
        }))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// Limits and dynamics of a simulated AK60-6 pulling a tendon.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimMotorConfig {
    /// Time constant of the drive's velocity loop, s.
    pub velocity_time_constant_s: f64,
    /// Largest output speed, rad/s (the AK60-6 reaches about 20 at 14.8 V).
    pub max_velocity_rad_s: f64,
    /// Peak output torque, N·m (AK60-6: 9).
    pub max_torque_nm: f64,
    /// Output torque per ampere, N·m/A (AK60-6: about 9 N·m at 11.2 A).
    pub torque_constant_nm_a: f64,
    /// Inertia seen at the output shaft, kg·m² (rotor through the 6:1 gear,
    /// and the pulley).
    pub inertia_kg_m2: f64,
    /// Viscous friction at the output, N·m per rad/s.
    pub friction_nm_s: f64,
    /// Radius of the pulley winding the tendon, m (the paper's is 35 mm across).
    pub pulley_radius_m: f64,
    /// Stiffness of the tendon and harness, N/m.
    pub tendon_stiffness_n_m: f64,
    /// Tendon slack at motor position 0 and a hip at 0, m.
    pub tendon_slack_m: f64,
    /// How much tendon a hip flexion of 1 rad frees, m (the thigh anchor
    /// moves toward the belt).
    pub tendon_hip_lever_m: f64,
}

impl Default for SimMotorConfig {
    fn default() -> Self {
        Self {
            velocity_time_constant_s: 0.02,
            max_velocity_rad_s: 20.0,
            max_torque_nm: 9.0,
            torque_constant_nm_a: 0.8,
            inertia_kg_m2: 0.002,
            friction_nm_s: 0.01,
            pulley_radius_m: 0.0175,
            tendon_stiffness_n_m: 4000.0,
            tendon_slack_m: 0.01,
            tendon_hip_lever_m: 0.08,
        }
    }
}

/// A motor: the drive's velocity loop (first order) within the torque and
/// speed limits, pulling a tendon whose tension loads it; a release leaves
/// it free, and the tendon unwinds it until slack.
#[derive(Debug)]
pub struct SimMotor {
    world: SharedWorld,
    leg: Leg,
    config: SimMotorConfig,
    command: MotorCommand,
    position_rad: f64,
    velocity_rad_s: f64,
    torque_nm: f64,
    t_ns: u64,
    last_read_ns: Option<u64>,
}

impl SimMotor {
    /// The motor of `leg`, at rest at position 0.
    pub fn new(world: SharedWorld, leg: Leg, config: SimMotorConfig) -> Self {
        Self {
            world,
            leg,
            config,
            command: MotorCommand::Release,
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            torque_nm: 0.0,
            t_ns: 0,
            last_read_ns: None,
        }
    }

    /// Tendon tension for the current position and `hip_rad`, N.
    fn tension_n(&self, hip_rad: f64) -> f64 {
        let c = &self.config;
        let stretch = c.pulley_radius_m * self.position_rad - c.tendon_slack_m
            + c.tendon_hip_lever_m * (-hip_rad);
        c.tendon_stiffness_n_m * stretch.max(0.0)
    }

    fn advance(&mut self, t_ns: u64, hip_rad: f64) {
        let c = self.config;
        while self.t_ns < t_ns {
            let step_ns = (t_ns - self.t_ns).min(1_000_000);
            let dt = step_ns as f64 * 1e-9;
            let load = self.tension_n(hip_rad) * c.pulley_radius_m;
            let drive = match self.command {
                MotorCommand::Release => 0.0,
                MotorCommand::Velocity { velocity_rad_s } => {
                    let target = velocity_rad_s.clamp(-c.max_velocity_rad_s, c.max_velocity_rad_s);
                    let wanted = c.inertia_kg_m2 * (target - self.velocity_rad_s)
                        / c.velocity_time_constant_s;
                    (wanted + load + c.friction_nm_s * self.velocity_rad_s)
                        .clamp(-c.max_torque_nm, c.max_torque_nm)
                }
            };
            let acceleration =
                (drive - load - c.friction_nm_s * self.velocity_rad_s) / c.inertia_kg_m2;
            self.velocity_rad_s = (self.velocity_rad_s + acceleration * dt)
                .clamp(-c.max_velocity_rad_s, c.max_velocity_rad_s);
            self.position_rad += self.velocity_rad_s * dt;
            self.torque_nm = drive;
            self.t_ns += step_ns;
        }
    }

    fn hip_rad(&self) -> Result<(u64, f64), DeviceError> {
        let w = lock(&self.world)?;
        Ok((w.t_ns(), w.sample().hip_deg[self.leg.index()].to_radians()))
    }
}

impl Motor for SimMotor {
    fn start(&mut self) -> Result<(), DeviceError> {
        self.command = MotorCommand::Release;
        Ok(())
    }

    fn write(&mut self, command: MotorCommand) -> Result<(), DeviceError> {
        let (t_ns, hip) = self.hip_rad()?;
        self.advance(t_ns, hip);
        self.command = command;
        Ok(())
    }

    fn read(&mut self) -> Result<Option<MotorState>, DeviceError> {
        let (t_ns, hip) = self.hip_rad()?;
        if self.last_read_ns.is_some_and(|last| t_ns <= last) {
            return Ok(None);
        }
        self.advance(t_ns, hip);
        self.last_read_ns = Some(t_ns);
        Ok(Some(MotorState {
            t_ns,
            position_rad: self.position_rad,
            velocity_rad_s: self.velocity_rad_s,
            current_a: self.torque_nm / self.config.torque_constant_nm_a,
            temperature_c: 30.0,
            fault: MotorFault::NoFault,
        }))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.command = MotorCommand::Release;
        Ok(())
    }
}
