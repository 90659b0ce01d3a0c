//! The `ak60` plugin: an AK60-6 on a kernel CAN interface (`bus = "can0"`),
//! behind an slcan adapter (`bus = "slcan:/dev/ttyACM0"`), or emulated on
//! an in-process bus that the run's motors share (`bus = "emulate"`).

use crate::driver::{Ak60Motor, DriverConfig, Opener};
use crate::emulated_bus::{EmulatedDrive, WithEmulatedDrive};
use crate::emulator::{Ak60Emulator, EmulatorConfig};
use crate::faults::{DriveFault, DriveFaults};
use crate::firmware::Firmware;
use crate::firmware::{ControlMode, MitFraming};
use crate::mit::{MitRanges, TemperatureByte};
use crate::servo::PositionSide;
use exohal_core::{DeviceError, ErrorKind, Leg, Motor};
use exohal_hal::profile::registry::{
    BuildContext, DeviceKind, FaultOffer, InjectableFault, ParamError, ParamSchema, ParamType,
    Plugin, PluginInfo, default_params, parse_params,
};
use exohal_hal::transport::can_bus::{CanTransport, InProcessBus};
use exohal_hal::transport::serial::SerialLink;
use exohal_hal::transport::slcan::SlcanLink;
use exohal_hal::transport::socketcan::SocketCan;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// What `bus` says to emulate the drives on an in-process bus.
pub const EMULATE: &str = "emulate";
/// The prefix of an slcan adapter's port in `bus`.
pub const SLCAN_PREFIX: &str = "slcan:";

/// MIT ranges: a preset (`"driver-manual-v1.0.18"`, `"aka-v3"`) or a
/// table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RangesParam {
    /// A named preset.
    Preset(String),
    /// Explicit ranges.
    Table {
        /// ±position, rad.
        position_rad: f64,
        /// ±velocity, rad/s.
        velocity_rad_s: f64,
        /// ±torque, N·m.
        torque_nm: f64,
        /// Largest Kp, N·m/rad.
        kp_max: f64,
        /// Largest Kd, N·m·s/rad.
        kd_max: f64,
    },
}

/// Rotation sense.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// The drive's positive rotation is ours.
    Normal,
    /// Every sign flipped (a motor mounted mirrored).
    Reversed,
}

/// The `[motor.*]` parameters of the ak60 plugin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ak60Params {
    /// `"can0"` (a kernel CAN interface), `"slcan:/dev/ttyACM0"` (an
    /// slcan adapter) or `"emulate"`.
    pub bus: String,
    /// The driver id, 1-254 (`exohal ak60 probe` finds it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<u8>,
    /// `"servo"` or `"mit"`: the mode the drive's firmware runs.
    pub mode: ControlMode,
    /// MIT mode: `"legacy"` (V1.x/V2) or `"v3"`.
    pub mit_framing: MitFraming,
    /// MIT ranges; absent: the framing's (driver manual V1.0.18 for
    /// legacy, AKA V3 for V3).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mit_ranges: Option<RangesParam>,
    /// Which shaft the `0x29xx` feedback's position is of: `"output"` or
    /// `"rotor"` (firmware-dependent; check on the bench).
    pub feedback_position: PositionSide,
    /// Legacy MIT replies' temperature byte: `"celsius"` or `"offset40"`.
    pub temperature_byte: TemperatureByte,
    /// `"normal"` or `"reversed"`.
    pub direction: Direction,
    /// Velocity commands are clamped to this, rad/s (output).
    pub max_velocity_rad_s: f64,
    /// MIT damping for velocity commands, N·m·s/rad.
    pub mit_kd: f64,
    /// No feedback for this long is an error, ms.
    pub feedback_timeout_ms: u64,
    /// How long start waits for the drive, ms.
    pub start_timeout_ms: u64,
    /// Report positions relative to the position at start.
    pub zero_at_start: bool,
    /// slcan: the CAN bitrate, bit/s.
    pub bitrate: u32,
    /// slcan: the adapter's serial baud rate (USB adapters ignore it).
    pub serial_baud: u32,
    /// The emulated drive behind `bus = "emulate"`.
    pub emulator: EmulatorParams,
}

/// `[motor.*.emulator]`: the emulated drive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorParams {
    /// Faults to inject, e.g. `["silent=5", "over-temperature=3"]` (seconds
    /// of run time).
    pub faults: Vec<String>,
    /// Periodic feedback rate, Hz.
    pub feedback_hz: f64,
    /// Velocity loop time constant, s.
    pub velocity_time_constant_s: f64,
    /// Legacy MIT: replies on identifier 0.
    pub reply_on_id_zero: bool,
    /// Legacy MIT: 6-byte replies.
    pub six_byte_replies: bool,
    /// Seed of lost frames; absent: from the run's seed and the leg.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The drive's CAN command timeout, ms: with no command for this long
    /// it lets go by itself (0: never). Set it on real drives too
    /// (docs/hardware.md).
    pub command_timeout_ms: f64,
}

impl Default for EmulatorParams {
    fn default() -> Self {
        let d = EmulatorConfig::default();
        Self {
            faults: Vec::new(),
            feedback_hz: d.feedback_hz,
            velocity_time_constant_s: d.velocity_time_constant_s,
            reply_on_id_zero: false,
            six_byte_replies: false,
            seed: None,
            command_timeout_ms: 250.0,
        }
    }
}

impl Default for Ak60Params {
    fn default() -> Self {
        let d = DriverConfig::servo("", 1);
        Self {
            bus: String::new(),
            id: None,
            mode: ControlMode::Servo,
            mit_framing: MitFraming::Legacy,
            mit_ranges: None,
            feedback_position: PositionSide::Output,
            temperature_byte: TemperatureByte::Celsius,
            direction: Direction::Normal,
            max_velocity_rad_s: d.max_velocity_rad_s,
            mit_kd: d.mit_kd,
            feedback_timeout_ms: d.feedback_timeout.as_millis() as u64,
            start_timeout_ms: d.start_timeout.as_millis() as u64,
            zero_at_start: true,
            bitrate: 1_000_000,
            serial_baud: 115_200,
            emulator: EmulatorParams::default(),
        }
    }
}

/// The bus a motor is on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BusSpec {
    /// A kernel CAN interface.
    SocketCan(String),
    /// An slcan adapter's serial port.
    Slcan(String),
    /// The run's in-process bus of emulated drives.
    Emulated,
}

/// Why a `bus` does not name a bus.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// Nothing given.
    #[error(
        "give the CAN interface (\"can0\"), an slcan adapter (\"slcan:/dev/ttyACM0\") or \"emulate\""
    )]
    Empty,
    /// `slcan:` without a port.
    #[error("slcan: give the adapter's port, e.g. \"slcan:/dev/ttyACM0\"")]
    NoPort,
    /// Not a network interface's name (a path, perhaps: an slcan port).
    #[error(
        "{0:?} is not a network interface name (at most 15 characters, no '/'); an slcan adapter is \"slcan:{0}\""
    )]
    NotAnInterface(String),
}

/// A word that is not one of its choices.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("expected {expected}, found {found:?}")]
pub struct ChoiceError {
    /// The choices.
    pub expected: &'static str,
    /// What was given.
    pub found: String,
}

impl BusSpec {
    /// Reads `bus` (`can0`, `slcan:/dev/ttyACM0`, `emulate`).
    pub fn parse(bus: &str) -> Result<BusSpec, BusError> {
        let bus = bus.trim();
        if bus.is_empty() {
            return Err(BusError::Empty);
        }
        if bus == EMULATE {
            return Ok(BusSpec::Emulated);
        }
        if let Some(port) = bus.strip_prefix(SLCAN_PREFIX) {
            if port.is_empty() {
                return Err(BusError::NoPort);
            }
            return Ok(BusSpec::Slcan(port.to_string()));
        }
        if bus.len() > 15 || bus.contains('/') || bus.contains(char::is_whitespace) {
            return Err(BusError::NotAnInterface(bus.to_string()));
        }
        Ok(BusSpec::SocketCan(bus.to_string()))
    }

    /// Opens a real bus (not the emulated one).
    pub fn open(
        &self,
        bitrate: u32,
        serial_baud: u32,
    ) -> Result<Box<dyn CanTransport>, DeviceError> {
        match self {
            BusSpec::SocketCan(interface) => Ok(Box::new(SocketCan::open(interface)?)),
            BusSpec::Slcan(port) => {
                let link = SerialLink::open(port, serial_baud)?;
                Ok(Box::new(SlcanLink::open(Box::new(link), bitrate)?))
            }
            BusSpec::Emulated => Err(DeviceError::new(
                ErrorKind::Config,
                "the emulated bus is opened by the plugin",
            )),
        }
    }
}

/// Parses `"output"` / `"rotor"`.
pub fn parse_position_side(s: &str) -> Result<PositionSide, ChoiceError> {
    match s {
        "output" => Ok(PositionSide::Output),
        "rotor" => Ok(PositionSide::Rotor),
        other => Err(ChoiceError {
            expected: "\"output\" or \"rotor\"",
            found: other.to_string(),
        }),
    }
}

/// Parses `"celsius"` / `"offset40"`.
pub fn parse_temperature_byte(s: &str) -> Result<TemperatureByte, ChoiceError> {
    match s {
        "celsius" => Ok(TemperatureByte::Celsius),
        "offset40" => Ok(TemperatureByte::Offset40),
        other => Err(ChoiceError {
            expected: "\"celsius\" or \"offset40\"",
            found: other.to_string(),
        }),
    }
}

/// A checked configuration: the driver's, the bus, and the emulator's.
pub struct Checked {
    /// The driver.
    pub driver: DriverConfig,
    /// The bus.
    pub bus: BusSpec,
    /// The emulated drive and its faults, for `bus = "emulate"`.
    pub emulator: (EmulatorConfig, DriveFaults),
}

impl Ak60Params {
    /// The parameters, declared once: types and defaults from
    /// [`Ak60Params::default`], ranges and choices from the driver manual.
    pub fn schema() -> ParamSchema {
        ParamSchema::from_defaults(&default_params(&Self::default()))
            .optional("id", ParamType::Int, "the driver's CAN id, 1-254")
            .range("id", 1.0, 254.0)
            .choices("mode", &["servo", "mit"])
            .choices("mit_framing", &["legacy", "v3"])
            .optional(
                "mit_ranges",
                ParamType::Any,
                "\"driver-manual-v1.0.18\", \"aka-v3\" or a table of ranges",
            )
            .choices("feedback_position", &["output", "rotor"])
            .choices("temperature_byte", &["celsius", "offset40"])
            .choices("direction", &["normal", "reversed"])
            .range("max_velocity_rad_s", 0.0, 50.0)
            .range("mit_kd", 0.0, 500.0)
            .range("feedback_timeout_ms", 5.0, 10_000.0)
            .range("start_timeout_ms", 10.0, 60_000.0)
            .range("serial_baud", 1.0, 4_000_000.0)
            .typed("emulator.faults", ParamType::strings())
            .range("emulator.feedback_hz", 1.0, 500.0)
            .range("emulator.velocity_time_constant_s", 0.0, 10.0)
            .optional("emulator.seed", ParamType::Int, "seed of lost frames")
            .range("emulator.command_timeout_ms", 0.0, 60_000.0)
    }

    /// Reads and checks section `section`'s parameters as the host does
    /// (the schema, then [`Ak60Params::check`]).
    pub fn read(section: &str, params: &toml::Table) -> Result<(Ak60Params, Checked), ParamError> {
        Self::schema().check(params)?;
        let p: Ak60Params = parse_params(params)?;
        let checked = p.check(section)?;
        Ok((p, checked))
    }

    /// What the schema cannot check (the bus, a required id, the MIT
    /// ranges, limits that are exclusive or depend on another key) for the
    /// motor in `section`, and the driver's and emulator's configurations.
    pub fn check(&self, section: &str) -> Result<Checked, ParamError> {
        let bus = BusSpec::parse(&self.bus).map_err(|m| {
            ParamError::new(
                "bus",
                "a CAN interface (\"can0\"), an slcan adapter (\"slcan:/dev/ttyACM0\") or \"emulate\"",
                format!("{:?}: {m}", self.bus),
            )
        })?;
        let id = self.id.ok_or_else(|| {
            ParamError::new(
                "id",
                "the drive's CAN id, 1-254 (`exohal ak60 probe BUS --id N` checks one)",
                "nothing",
            )
        })?;
        if !(1..=254).contains(&id) {
            return Err(ParamError::new("id", "an integer in [1, 254]", id));
        }
        let firmware = Firmware::new(self.mode, self.mit_framing);
        let ranges = match &self.mit_ranges {
            None => firmware.default_ranges(),
            Some(RangesParam::Preset(p)) => match p.as_str() {
                "driver-manual-v1.0.18" => MitRanges::DRIVER_MANUAL_V1_0_18,
                "aka-v3" => MitRanges::AKA_V3,
                other => {
                    return Err(ParamError::new(
                        "mit_ranges",
                        "\"driver-manual-v1.0.18\", \"aka-v3\" or a table",
                        format!("{other:?}"),
                    ));
                }
            },
            Some(RangesParam::Table {
                position_rad,
                velocity_rad_s,
                torque_nm,
                kp_max,
                kd_max,
            }) => {
                let r = MitRanges {
                    position_rad: *position_rad,
                    velocity_rad_s: *velocity_rad_s,
                    torque_nm: *torque_nm,
                    kp_max: *kp_max,
                    kd_max: *kd_max,
                };
                if [
                    r.position_rad,
                    r.velocity_rad_s,
                    r.torque_nm,
                    r.kp_max,
                    r.kd_max,
                ]
                .iter()
                .any(|v| !(v.is_finite() && *v > 0.0))
                {
                    return Err(ParamError::new(
                        "mit_ranges",
                        "every range more than 0",
                        format!("{r:?}"),
                    ));
                }
                r
            }
        };
        let (position_side, temperature) = (self.feedback_position, self.temperature_byte);
        if self.max_velocity_rad_s <= 0.0 {
            return Err(ParamError::new(
                "max_velocity_rad_s",
                "more than 0 and at most 50 (the AK60-6 tops out near 40)",
                self.max_velocity_rad_s,
            ));
        }
        if !(self.mit_kd > 0.0 && self.mit_kd <= ranges.kd_max) {
            return Err(ParamError::new(
                "mit_kd",
                format!("more than 0 and at most the MIT range's {}", ranges.kd_max),
                self.mit_kd,
            ));
        }
        if exohal_hal::transport::slcan::bitrate_command(self.bitrate).is_none() {
            return Err(ParamError::new(
                "bitrate",
                "one of slcan's 10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k and 1M bit/s (the AK60-6 runs at 1000000)",
                self.bitrate,
            ));
        }
        let e = &self.emulator;
        let faults = DriveFaults::parse(&e.faults).map_err(|m| {
            ParamError::new("emulator.faults", "fault specs such as \"silent=5\"", m)
        })?;
        if e.velocity_time_constant_s <= 0.0 {
            return Err(ParamError::new(
                "emulator.velocity_time_constant_s",
                "more than 0 and at most 10",
                e.velocity_time_constant_s,
            ));
        }
        let driver = DriverConfig {
            section: section.to_string(),
            driver_id: id,
            firmware,
            position_side,
            ranges,
            temperature,
            reversed: self.direction == Direction::Reversed,
            max_velocity_rad_s: self.max_velocity_rad_s,
            mit_kd: self.mit_kd,
            feedback_timeout: Duration::from_millis(self.feedback_timeout_ms),
            start_timeout: Duration::from_millis(self.start_timeout_ms),
            zero_at_start: self.zero_at_start,
        };
        let emulator = EmulatorConfig {
            driver_id: id,
            firmware,
            feedback_hz: e.feedback_hz,
            velocity_time_constant_s: e.velocity_time_constant_s,
            reply_on_id_zero: e.reply_on_id_zero,
            six_byte_replies: e.six_byte_replies,
            position_side,
            mit_ranges: Some(ranges),
            temperature_byte: temperature,
            command_timeout_s: e.command_timeout_ms * 1e-3,
            ..EmulatorConfig::default()
        };
        Ok(Checked {
            driver,
            bus,
            emulator: (emulator, faults),
        })
    }
}

/// The run's emulated CAN bus, shared by its emulated motors.
pub struct EmulatedCan(pub InProcessBus);

/// The `ak60` plugin.
pub struct Ak60Plugin;

impl Plugin for Ak60Plugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "ak60",
            version: env!("CARGO_PKG_VERSION"),
            summary: "T-Motor AK60-6 on CAN (socketcan or slcan), servo or MIT mode (or bus = \"emulate\": wire-level emulators on an in-process bus)",
            kinds: &[DeviceKind::Motor],
        }
    }

    fn schema(&self, kind: DeviceKind) -> ParamSchema {
        match kind {
            DeviceKind::Motor => Ak60Params::schema(),
            _ => ParamSchema::new(),
        }
    }

    fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        parse_params::<Ak60Params>(params)?.check("").map(drop)
    }

    fn is_hardware(&self) -> bool {
        true
    }

    fn fault_offer(&self, kind: DeviceKind) -> Option<FaultOffer> {
        (kind == DeviceKind::Motor).then_some(FaultOffer {
            devices: "emulated AK60-6",
            when: "bus = \"emulate\"",
            faults: &DriveFault::INJECTABLE,
        })
    }

    fn injectable_faults(
        &self,
        kind: DeviceKind,
        params: &toml::Table,
    ) -> &'static [InjectableFault] {
        let emulated = params
            .get("bus")
            .and_then(|b| b.as_str())
            .is_some_and(|b| b.trim() == EMULATE);
        if kind == DeviceKind::Motor && emulated {
            &DriveFault::INJECTABLE
        } else {
            &[]
        }
    }

    fn warnings(&self, kind: DeviceKind, params: &toml::Table) -> Vec<(String, String)> {
        let specs: Vec<String> = params
            .get("emulator")
            .and_then(|e| e.get("faults"))
            .and_then(|f| f.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        if kind != DeviceKind::Motor {
            return Vec::new();
        }
        DriveFaults::old_spellings(&specs)
            .into_iter()
            .map(|w| ("emulator.faults".to_string(), w))
            .collect()
    }

    fn motor(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Motor + Send>, DeviceError> {
        let (p, checked) = Ak60Params::read(&ctx.section, params)
            .map_err(|e| exohal_hal::profile::registry::config_error(&ctx.section, e))?;
        let config_error =
            |m: String| DeviceError::new(ErrorKind::Config, format!("[{}] {m}", ctx.section));
        let (bitrate, baud) = (p.bitrate, p.serial_baud);
        let opener: Opener = match checked.bus {
            BusSpec::Emulated => {
                let seed = ctx.seed;
                let bus = ctx
                    .shared
                    .get_or_insert_with("ak60.emulated-can", || {
                        EmulatedCan(InProcessBus::new("emulated-can0", seed))
                    })
                    .ok_or_else(|| config_error("the emulated bus is taken".into()))?;
                let (drive, mut faults) = checked.emulator;
                for i in &ctx.faults {
                    let Some(slot) =
                        DriveFault::from_name(&i.kind).and_then(|fault| faults.onset_mut(fault))
                    else {
                        continue;
                    };
                    *slot = exohal_hal::plugin::fault::earliest_s(*slot, i);
                }
                let leg = ctx.leg.unwrap_or(Leg::Left);
                let clock = ctx.clock.clone();
                let fault_seed = p
                    .emulator
                    .seed
                    .unwrap_or(seed.wrapping_mul(31).wrapping_add(leg as u64 + 11));
                Box::new(move || {
                    let emulated = EmulatedDrive::spawn(
                        &bus.0,
                        Ak60Emulator::new(drive),
                        faults,
                        fault_seed,
                        clock.clone(),
                    )
                    .map_err(|e| {
                        DeviceError::new(ErrorKind::Other, format!("emulated drive: {e}"))
                    })?;
                    Ok(
                        Box::new(WithEmulatedDrive::new(Box::new(bus.0.endpoint()), emulated))
                            as Box<dyn CanTransport>,
                    )
                })
            }
            spec => Box::new(move || spec.open(bitrate, baud)),
        };
        Ok(Box::new(Ak60Motor::new(
            checked.driver,
            opener,
            ctx.clock.clone(),
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(toml_text: &str) -> Ak60Params {
        toml::from_str(toml_text).unwrap()
    }

    #[test]
    fn an_emulated_drive_takes_every_motor_fault_the_host_lists_by_its_one_name() {
        let emulated: toml::Table = toml::from_str("bus = \"emulate\"").unwrap();
        let ours: Vec<&str> = Ak60Plugin
            .injectable_faults(DeviceKind::Motor, &emulated)
            .iter()
            .map(|f| f.name)
            .collect();
        let timed: Vec<&str> = DriveFault::TIMED.iter().map(|f| f.name()).collect();
        assert_eq!(ours, timed);
        // The help offers what an emulated drive takes, each read back by
        // the drive's fault parser under the same name.
        let offer = Ak60Plugin.fault_offer(DeviceKind::Motor).unwrap();
        assert_eq!(
            offer.faults,
            Ak60Plugin.injectable_faults(DeviceKind::Motor, &emulated)
        );
        for f in offer.faults {
            assert!(DriveFault::from_name(f.name).is_some(), "{}", f.name);
            assert!(!f.does.is_empty());
        }
        let real: toml::Table = toml::from_str("bus = \"can0\"").unwrap();
        assert!(
            Ak60Plugin
                .injectable_faults(DeviceKind::Motor, &real)
                .is_empty()
        );
        let old: toml::Table =
            toml::from_str("[emulator]\nfaults = [\"busoff=1\", \"silent=2\"]").unwrap();
        let warnings = Ak60Plugin.warnings(DeviceKind::Motor, &old);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert_eq!(warnings[0].0, "emulator.faults");
        assert!(warnings[0].1.contains("\"bus-off=1\""), "{warnings:?}");
    }

    #[test]
    fn buses_parse_and_bad_ones_say_why() {
        assert_eq!(
            BusSpec::parse("can0"),
            Ok(BusSpec::SocketCan("can0".into()))
        );
        assert_eq!(
            BusSpec::parse("slcan:/dev/ttyACM0"),
            Ok(BusSpec::Slcan("/dev/ttyACM0".into()))
        );
        assert_eq!(BusSpec::parse("emulate"), Ok(BusSpec::Emulated));
        let e = BusSpec::parse("/dev/ttyACM0").unwrap_err();
        assert_eq!(e, BusError::NotAnInterface("/dev/ttyACM0".into()));
        assert!(e.to_string().contains("\"slcan:/dev/ttyACM0\""), "{e}");
        assert_eq!(BusSpec::parse(""), Err(BusError::Empty));
        assert_eq!(BusSpec::parse("slcan:"), Err(BusError::NoPort));
        assert_eq!(
            parse_position_side("stator"),
            Err(ChoiceError {
                expected: "\"output\" or \"rotor\"",
                found: "stator".into()
            })
        );
    }

    #[test]
    fn every_key_is_checked_and_named() {
        let ok = params("bus = \"can0\"\nid = 3");
        let c = ok.check("motor.left").unwrap();
        assert_eq!(c.driver.driver_id, 3);
        assert_eq!(c.driver.firmware, Firmware::Servo);
        for (text, key) in [
            ("bus = \"can0\"", "id"),
            ("bus = \"can0\"\nid = 0", "id"),
            (
                "bus = \"can0\"\nid = 1\nmax_velocity_rad_s = 0",
                "max_velocity_rad_s",
            ),
            ("bus = \"can0\"\nid = 1\nmit_kd = 9", "mit_kd"),
            ("bus = \"can0\"\nid = 1\nmit_ranges = \"v9\"", "mit_ranges"),
            (
                "bus = \"can0\"\nid = 1\nfeedback_position = \"shaft\"",
                "feedback_position",
            ),
            (
                "bus = \"can0\"\nid = 1\ntemperature_byte = \"kelvin\"",
                "temperature_byte",
            ),
            ("bus = \"can0\"\nid = 1\nbitrate = 1234", "bitrate"),
            (
                "bus = \"can0\"\nid = 1\nfeedback_timeout_ms = 1",
                "feedback_timeout_ms",
            ),
            (
                "bus = \"emulate\"\nid = 1\n[emulator]\nfaults = [\"warp=1\"]",
                "emulator.faults",
            ),
            (
                "bus = \"emulate\"\nid = 1\n[emulator]\nfeedback_hz = 0",
                "emulator.feedback_hz",
            ),
        ] {
            let table: toml::Table = toml::from_str(text).unwrap();
            let e = Ak60Params::read("motor.left", &table).err().unwrap();
            assert_eq!(e.key, key, "{text:?}: {e}");
        }
        let table: toml::Table = toml::from_str("bus = \"can0\"\nid = 1\nspeed = 3").unwrap();
        let e = exohal_hal::profile::registry::check_params(&Ak60Plugin, DeviceKind::Motor, &table)
            .unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.found.as_str()),
            ("speed", "an unknown key")
        );
    }

    #[test]
    fn mit_ranges_follow_the_framing_unless_given() {
        let v3 = params("bus = \"can0\"\nid = 1\nmode = \"mit\"\nmit_framing = \"v3\"")
            .check("m")
            .unwrap();
        assert_eq!(v3.driver.firmware, Firmware::MitV3);
        assert_eq!(v3.driver.ranges, MitRanges::AKA_V3);
        let custom = params(
            "bus = \"can0\"\nid = 1\nmode = \"mit\"\nmit_ranges = { position_rad = 12.5, velocity_rad_s = 41.87, torque_nm = 9.0, kp_max = 500.0, kd_max = 100.0 }",
        )
        .check("m")
        .unwrap();
        assert_eq!(custom.driver.ranges.velocity_rad_s, 41.87);
        assert_eq!(custom.emulator.0.mit_ranges, Some(custom.driver.ranges));
    }
}
