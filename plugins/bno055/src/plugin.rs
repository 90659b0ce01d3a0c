//! The `bno055` plugin: a thigh IMU on a serial port, or on an emulator
//! served on a pseudo-terminal (`port = "emulate"`).

use crate::client::LinkPolicy;
use crate::driver::{Bno055Imu, DriverConfig};
use crate::emulator::{BodyHip, EmulatorConfig, Faults};
use crate::mounting::{Mounting, SignedAxis};
use crate::remap::{IDENTITY_REMAP, remap_registers, remap_rotation};
use crate::sensor::{AngleUnit, FusionMode, OrientationOutput, SensorConfig};
use exohal_core::{DeviceError, ErrorKind, Imu, Leg};
use exohal_hal::profile::registry::{
    BuildContext, DeviceKind, FaultOffer, InjectableFault, ParamError, ParamSchema, ParamType,
    Plugin, PluginInfo, check_params, config_error, default_params, parse_params,
};
use nalgebra::Rotation3;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// The `exohal run --fault` kinds the emulator injects, each at its onset.
const INJECTABLE: &[InjectableFault] = &[
    InjectableFault {
        name: "disconnect",
        does: "the serial line is hung up (a cable pulled)",
    },
    InjectableFault {
        name: "garbage",
        does: "every reply comes with random bytes before it (a noisy line)",
    },
    InjectableFault {
        name: "overrun",
        does: "every request is answered BUS_OVER_RUN, beyond the retry budget",
    },
    InjectableFault {
        name: "silent",
        does: "the sensor stops answering; the line stays up",
    },
    InjectableFault {
        name: "jump",
        does: "the hip angle jumps by 1.2 rad (finite, impossible between samples)",
    },
    InjectableFault {
        name: "calibration-lost",
        does: "the fusion loses its calibration (CALIB_STAT falls to 0)",
    },
];

/// `faults` with the run's injected ones added, each at its run time.
fn with_injections(mut faults: Faults, injections: &[exohal_hal::Injection]) -> Faults {
    for i in injections {
        let slot = match i.kind.as_str() {
            "disconnect" => &mut faults.disconnect_after_s,
            "garbage" => &mut faults.noise_after_s,
            "overrun" => &mut faults.overrun_after_s,
            "silent" => &mut faults.silent_after_s,
            "jump" => &mut faults.jump_after_s,
            "calibration-lost" => &mut faults.calibration_lost_after_s,
            _ => continue,
        };
        *slot = exohal_hal::plugin::fault::earliest_s(*slot, i);
    }
    faults
}

/// What `port` says to serve an emulator instead of opening a port.
pub const EMULATE: &str = "emulate";

/// The `[imu.*]` parameters of the bno055 plugin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bno055Params {
    /// The serial port (`/dev/ttyUSB0`, better a stable udev name such as
    /// `/dev/exohal-imu-left`), or `"emulate"`.
    pub port: String,
    /// Baud rate; the BNO055's UART runs at 115200.
    pub baud: u32,
    /// Samples per second, 1-100 (the fusion runs at 100 Hz).
    pub rate_hz: f64,
    /// `"imu"` (accelerometer and gyroscope) or `"ndof"` (with the
    /// magnetometer).
    pub fusion: FusionMode,
    /// `"quaternion"` or `"euler"`.
    pub orientation: OrientationOutput,
    /// `"radians"` or `"degrees"` on the sensor (converted to SI anyway).
    pub units: AngleUnit,
    /// Reported X, Y, Z as signed chip axes (AXIS_MAP_CONFIG and _SIGN),
    /// e.g. `["+y", "-x", "+z"]`.
    pub axis_remap: [String; 3],
    /// The (reported) sensor axis pointing up the thigh, towards the hip:
    /// `+x`, `-x`, `+y`, `-y`, `+z` or `-z`.
    pub up_axis: String,
    /// The (reported) sensor axis pointing forward.
    pub forward_axis: String,
    /// What the hip angle reads when the wearer stands upright, degrees;
    /// subtracted.
    pub standing_offset_deg: f64,
    /// Calibration profile file: restored at start if it exists, saved at
    /// stop once the sensor is fully calibrated.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration_file: Option<PathBuf>,
    /// Use the board's 32 kHz crystal.
    pub external_crystal: bool,
    /// Resends of a request after BUS_OVER_RUN, a timeout or garbage.
    pub retries: u32,
    /// How long a sample's reply may take, ms.
    pub read_timeout_ms: u64,
    /// A sensor silent this long is an error of the run, ms.
    pub stale_after_ms: u64,
    /// The emulator behind `port = "emulate"`.
    pub emulator: EmulatorParams,
}

/// `[imu.*.emulator]`: the emulated sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorParams {
    /// Faults to inject, e.g. `["overrun=0.02:3", "garbage=0.01"]`.
    pub faults: Vec<String>,
    /// The chip's tilt on the thigh, degrees (what `standing_offset_deg`
    /// should then be).
    pub tilt_deg: f64,
    /// Seed of faults and calibration offsets; absent: from the run's seed
    /// and the leg.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

impl Default for EmulatorParams {
    fn default() -> Self {
        Self {
            faults: Vec::new(),
            tilt_deg: 0.0,
            seed: None,
        }
    }
}

impl Default for Bno055Params {
    fn default() -> Self {
        Self {
            port: String::new(),
            baud: 115_200,
            rate_hz: 100.0,
            fusion: FusionMode::Imu,
            orientation: OrientationOutput::Quaternion,
            units: AngleUnit::Radians,
            axis_remap: IDENTITY_REMAP.map(|a| a.to_string()),
            up_axis: "-x".into(),
            forward_axis: "+z".into(),
            standing_offset_deg: 0.0,
            calibration_file: None,
            external_crystal: false,
            retries: 4,
            read_timeout_ms: 20,
            stale_after_ms: 500,
            emulator: EmulatorParams::default(),
        }
    }
}

impl Bno055Params {
    /// The parameters, declared once: types and defaults from
    /// [`Bno055Params::default`], ranges from the datasheet and the driver.
    pub fn schema() -> ParamSchema {
        ParamSchema::from_defaults(&default_params(&Self::default()))
            .range("baud", 1.0, 4_000_000.0)
            .range("rate_hz", 1.0, 100.0)
            .doc(
                "rate_hz",
                "samples per second (the fusion output runs at 100 Hz)",
            )
            .choices("fusion", &["imu", "ndof"])
            .choices("orientation", &["quaternion", "euler"])
            .choices("units", &["radians", "degrees"])
            .range("standing_offset_deg", -90.0, 90.0)
            .optional(
                "calibration_file",
                ParamType::Str,
                "calibration profile file",
            )
            .range("retries", 0.0, 20.0)
            .range("read_timeout_ms", 1.0, 1000.0)
            .range("stale_after_ms", 10.0, 60_000.0)
            .typed("emulator.faults", ParamType::strings())
            .range("emulator.tilt_deg", -90.0, 90.0)
            .optional(
                "emulator.seed",
                ParamType::Int,
                "seed of faults and calibration offsets",
            )
    }

    /// What the schema cannot check (axes that must parse and make a
    /// rotation, fault specs), and the sensor's configuration they give.
    pub fn validate(&self) -> Result<(SensorConfig, Faults), ParamError> {
        if self.port.trim().is_empty() {
            return Err(ParamError::new(
                "port",
                "a serial port (e.g. \"/dev/ttyUSB0\") or \"emulate\"",
                "an empty string",
            ));
        }
        const AXES: &str = "one of +x -x +y -y +z -z";
        let axis = |key: &str, value: &str| -> Result<SignedAxis, ParamError> {
            value
                .parse()
                .map_err(|_| ParamError::new(key, AXES, format!("{value:?}")))
        };
        let axis_remap = [
            axis("axis_remap.0", &self.axis_remap[0])?,
            axis("axis_remap.1", &self.axis_remap[1])?,
            axis("axis_remap.2", &self.axis_remap[2])?,
        ];
        remap_registers(axis_remap).map_err(|m| {
            ParamError::new(
                "axis_remap",
                "three different chip axes",
                format!("{:?} ({m})", self.axis_remap),
            )
        })?;
        let mounting = Mounting::new(
            axis("up_axis", &self.up_axis)?,
            axis("forward_axis", &self.forward_axis)?,
            self.standing_offset_deg.to_radians(),
        )
        .map_err(|m| {
            ParamError::new(
                "forward_axis",
                "an axis at right angles to up_axis",
                format!("{:?} ({m})", self.forward_axis),
            )
        })?;
        let faults = Faults::parse(&self.emulator.faults).map_err(|m| {
            ParamError::new(
                "emulator.faults",
                "fault specs such as \"overrun=0.02:3\"",
                m,
            )
        })?;
        Ok((
            SensorConfig {
                fusion: self.fusion,
                orientation: self.orientation,
                units: self.units,
                axis_remap,
                mounting,
                external_crystal: self.external_crystal,
            },
            faults,
        ))
    }
}

/// The chip-frame mounting that, seen through `remap`, is `reported`: what
/// an emulator behind a remapping driver must model.
pub fn chip_mounting(remap: [SignedAxis; 3], reported: &Mounting, tilt_rad: f64) -> Mounting {
    let (config, sign) = remap_registers(remap).unwrap_or((0x24, 0));
    let matrix = remap_rotation(config, sign).unwrap_or_else(nalgebra::Matrix3::identity);
    // reported = A·chip, so chip_from_thigh = Aᵀ·reported_from_thigh.
    let chip_from_thigh =
        Rotation3::from_matrix_unchecked(matrix.transpose()) * reported.sensor_from_thigh();
    Mounting::from_rotation(chip_from_thigh, tilt_rad)
}

/// The `bno055` plugin.
pub struct Bno055Plugin;

impl Plugin for Bno055Plugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "bno055",
            version: env!("CARGO_PKG_VERSION"),
            summary: "Bosch BNO055 thigh IMU over its UART protocol (or port = \"emulate\": a wire-level emulator on a pseudo-terminal)",
            kinds: &[DeviceKind::Imu],
        }
    }

    fn schema(&self, kind: DeviceKind) -> ParamSchema {
        match kind {
            DeviceKind::Imu => Bno055Params::schema(),
            _ => ParamSchema::new(),
        }
    }

    fn path_parameters(&self, kind: DeviceKind) -> &'static [&'static str] {
        match kind {
            DeviceKind::Imu => &["calibration_file"],
            _ => &[],
        }
    }

    fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        parse_params::<Bno055Params>(params)?.validate().map(drop)
    }

    fn is_hardware(&self) -> bool {
        true
    }

    fn fault_offer(&self, kind: DeviceKind) -> Option<FaultOffer> {
        (kind == DeviceKind::Imu).then_some(FaultOffer {
            devices: "emulated BNO055",
            when: "port = \"emulate\"",
            faults: INJECTABLE,
        })
    }

    fn injectable_faults(
        &self,
        kind: DeviceKind,
        params: &toml::Table,
    ) -> &'static [InjectableFault] {
        let emulated = params
            .get("port")
            .and_then(|p| p.as_str())
            .is_some_and(|p| p.trim() == EMULATE);
        if kind == DeviceKind::Imu && emulated {
            INJECTABLE
        } else {
            &[]
        }
    }

    fn imu(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Imu + Send>, DeviceError> {
        let param_error = |e: ParamError| config_error(&ctx.section, e);
        check_params(self, DeviceKind::Imu, params).map_err(param_error)?;
        let p: Bno055Params = parse_params(params).map_err(param_error)?;
        let (sensor, faults) = p.validate().map_err(param_error)?;
        let config_error =
            |m: String| DeviceError::new(ErrorKind::Config, format!("[{}] {m}", ctx.section));
        let leg = ctx.leg.unwrap_or(Leg::Left);
        let emulate = p.port.trim() == EMULATE;
        let emulator = if emulate {
            let body = ctx.body.clone().ok_or_else(|| {
                config_error(
                    "port = \"emulate\" needs a simulated body for the emulator to follow: add a [world] section".into(),
                )
            })?;
            let config = EmulatorConfig {
                mounting: chip_mounting(
                    sensor.axis_remap,
                    &sensor.mounting,
                    p.emulator.tilt_deg.to_radians(),
                ),
                heading_rad: 0.5,
                seed: p
                    .emulator
                    .seed
                    .unwrap_or(ctx.seed.wrapping_mul(31).wrapping_add(leg as u64 + 1)),
                faults: with_injections(faults, &ctx.faults),
                fault_clock: Some(ctx.clock.clone()),
            };
            Some((config, BodyHip { body, leg }))
        } else {
            None
        };
        let config = DriverConfig {
            section: ctx.section.clone(),
            port: (!emulate).then(|| p.port.clone()),
            baud: p.baud,
            sensor,
            rate_hz: p.rate_hz,
            calibration_file: p.calibration_file.clone(),
            policy: LinkPolicy {
                retries: p.retries,
                read_timeout: Duration::from_millis(p.read_timeout_ms),
                ..LinkPolicy::default()
            },
            stale_after: Duration::from_millis(p.stale_after_ms),
            emulator,
        };
        Ok(Box::new(Bno055Imu::new(config, ctx.clock.clone())))
    }
}
