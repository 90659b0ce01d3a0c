//! # exohal-example-plugin
//!
//! The template for a plugin library: copy this crate, rename it, replace
//! the two devices. It provides
//!
//! * a classifier, [`BandClassifier`]: a toy that reads a frame's pixels
//!   (the row-to-row brightness of stairs varies far more than that of a
//!   level floor) to show how a frame arrives, not a classifier to walk on;
//! * a thigh IMU, [`BodyImu`]: the host's simulated body seen through a
//!   sensor mounted `offset_deg` off, with noise; a lab's own emulator of
//!   its sensor would look like this.
//!
//! Everything exohal-specific is the [`Plugin`] impl and the last line,
//! `export_plugin!`. The devices implement the same `exohal_core` traits
//! as the built-in plugins.

use exohal_plugin::exohal_core::{CalibrationStatus, PixelFormat};
use exohal_plugin::{
    Classification, Classifier, Context, DeviceError, ErrorKind, Frame, Imu, ImuSample, Kind, Leg,
    ParamDecl, Params, Plugin, Terrain,
};

/// The plugin: its name, parameters and factories.
pub struct ExamplePlugin;

impl Plugin for ExamplePlugin {
    const NAME: &'static str = "example";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    const SUMMARY: &'static str =
        "template plugin library: a toy pixel classifier and an IMU that reads the simulated body";
    const KINDS: &'static [Kind] = &[Kind::Classifier, Kind::Imu];

    fn parameters() -> Vec<ParamDecl> {
        vec![
            ParamDecl::float(
                "edge_threshold",
                6.0,
                "brightness step between neighbouring rows that counts as an edge, 0-255",
            )
            .range(0.0, 255.0)
            .for_kind(Kind::Classifier),
            ParamDecl::int(
                "min_edges",
                4,
                "edges in a frame from which it shows stairs",
            )
            .range(1.0, 10_000.0)
            .for_kind(Kind::Classifier),
            ParamDecl::int(
                "panic_after_frames",
                -1,
                "panic on the frame after this many (to test a host's panic barrier); -1 never",
            )
            .range(-1.0, 1e12)
            .for_kind(Kind::Classifier),
            ParamDecl::float("offset_deg", 0.0, "mounting offset of the sensor, degrees")
                .range(-45.0, 45.0)
                .for_kind(Kind::Imu),
            ParamDecl::float(
                "noise_deg",
                0.5,
                "standard deviation of the angle noise, degrees",
            )
            .range(0.0, 10.0)
            .for_kind(Kind::Imu),
        ]
    }

    fn classifier(
        params: &Params,
        _ctx: &Context,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        Ok(Box::new(BandClassifier {
            edge_threshold: params.float("edge_threshold")?,
            min_edges: params.int("min_edges")? as usize,
            panic_after_frames: u64::try_from(params.int("panic_after_frames")?).ok(),
            frames: 0,
            rows: Vec::new(),
        }))
    }

    fn imu(params: &Params, ctx: &Context) -> Result<Box<dyn Imu + Send>, DeviceError> {
        let leg = ctx
            .leg
            .ok_or_else(|| ctx.config_error("an IMU needs a leg (imu.left or imu.right)"))?;
        Ok(Box::new(BodyImu {
            ctx: ctx.clone(),
            leg,
            offset_rad: params.float("offset_deg")?.to_radians(),
            noise_rad: params.float("noise_deg")?.to_radians(),
            rng: SplitMix64(ctx.seed ^ (leg as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)),
            last_ns: None,
        }))
    }
}

/// Stairs break the picture into bands: count the rows whose mean
/// brightness steps by more than `edge_threshold` from the row above. Few
/// edges: level ground. Many: stairs, up when most edges are in the upper
/// half of the frame (the flight rises into view), down otherwise.
pub struct BandClassifier {
    edge_threshold: f64,
    min_edges: usize,
    panic_after_frames: Option<u64>,
    frames: u64,
    rows: Vec<f64>,
}

impl Classifier for BandClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        self.frames += 1;
        if self.panic_after_frames.is_some_and(|n| self.frames > n) {
            panic!(
                "example classifier: panic_after_frames reached at frame {}",
                self.frames
            );
        }
        let (w, h) = (frame.width as usize, frame.height as usize);
        if frame.format != PixelFormat::Rgb8 || frame.data.len() != w * h * 3 || h < 2 {
            return Err(DeviceError::new(
                ErrorKind::BadFrame,
                format!(
                    "example classifier: expected an RGB frame of {w}x{h} ({} bytes), got {:?} with {} bytes",
                    w * h * 3,
                    frame.format,
                    frame.data.len()
                ),
            ));
        }
        self.rows.clear();
        self.rows.extend(
            frame
                .data
                .chunks_exact(w * 3)
                .map(|row| row.iter().map(|&b| f64::from(b)).sum::<f64>() / (w * 3) as f64),
        );
        let edges: Vec<usize> = (1..h)
            .filter(|&r| (self.rows[r] - self.rows[r - 1]).abs() > self.edge_threshold)
            .collect();
        let stairs_score = (edges.len() as f32 / self.min_edges as f32).min(2.0) / 2.0;
        let (terrain, confidence) = if edges.len() < self.min_edges {
            (Terrain::LevelGround, 1.0 - 0.5 * stairs_score)
        } else {
            let upper = edges.iter().filter(|&&r| r < h / 2).count();
            let class = if 2 * upper >= edges.len() {
                Terrain::InclineStairs
            } else {
                Terrain::DeclineStairs
            };
            (class, 0.5 + 0.4 * stairs_score)
        };
        let rest = (1.0 - confidence) / 2.0;
        let mut probabilities = [rest; 3];
        probabilities[terrain.index()] = confidence;
        Ok(Classification {
            t_ns: frame.t_ns,
            terrain,
            confidence,
            probabilities,
        })
    }
}

/// The simulated body's hip angle through a sensor mounted `offset` off,
/// with Gaussian noise, stamped with the host's clock.
pub struct BodyImu {
    ctx: Context,
    leg: Leg,
    offset_rad: f64,
    noise_rad: f64,
    rng: SplitMix64,
    last_ns: Option<u64>,
}

impl Imu for BodyImu {
    fn start(&mut self) -> Result<(), DeviceError> {
        match self.ctx.body_hip(self.leg) {
            Some(_) => Ok(()),
            None => Err(self.ctx.config_error(
                "the example IMU reads the simulated body, and this run has none (use a profile with [world])",
            )),
        }
    }

    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let t_ns = self.ctx.now_ns();
        if self.last_ns.is_some_and(|last| t_ns <= last) {
            return Ok(None);
        }
        let (angle, velocity) = self.ctx.body_hip(self.leg).ok_or_else(|| {
            DeviceError::new(
                ErrorKind::Disconnected,
                "example IMU: the simulated body is gone",
            )
        })?;
        self.last_ns = Some(t_ns);
        Ok(Some(ImuSample {
            t_ns,
            hip_flexion_rad: angle + self.offset_rad + self.noise_rad * self.rng.gaussian(),
            hip_velocity_rad_s: velocity,
            calibration: CalibrationStatus::FULL,
        }))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// A small seeded generator, so that the template needs no dependency.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn unit(&mut self) -> f64 {
        ((self.next() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    fn gaussian(&mut self) -> f64 {
        let (u, v) = (self.unit(), self.unit());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

exohal_plugin::export_plugin!(ExamplePlugin);
