//! `exohal ak60`: bus tools for the T-Motor AK60-6 on CAN (decode a candump
//! log, encode a command frame, probe a drive on a bus).

use super::{parse_driver_id, parse_leg, profiles_dir};
use anyhow::{Context, Result};
use clap::Subcommand;
use exohal_ak60::firmware::{ControlMode, MitFraming};
use exohal_ak60::{candump, probe};
use exohal_hal::transport::input::{LineCapped, MAX_LINE_BYTES};
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Write};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum Ak60Command {
    /// Decodes a candump log (`candump -L` lines: `(timestamp) iface
    /// ID#DATA`): one JSON object per frame on stdout, one a line, fields in
    /// output-side SI units; lines and frames it does not understand go to
    /// stderr with their line numbers.
    Decode {
        /// The log (`-` for standard input).
        file: PathBuf,
        /// Read the firmware variant (mode, position side, temperature
        /// byte, MIT ranges) from this profile's ak60 motor section; the
        /// flags below override it.
        #[arg(long)]
        profile: Option<String>,
        /// With --profile: the motor section, left or right.
        #[arg(long, default_value = "left", value_parser = parse_leg)]
        motor: exohal_core::Leg,
        /// How standard (11-bit) frames are read: servo (they are not the
        /// motor's; the default) or mit (legacy MIT).
        #[arg(long, value_parser = ControlMode::parse)]
        mode: Option<ControlMode>,
        /// Which shaft the servo feedback's position is of (firmware
        /// differs): output (the default) or rotor.
        #[arg(long, value_parser = exohal_ak60::plugin::parse_position_side)]
        position_side: Option<exohal_ak60::servo::PositionSide>,
        /// Legacy MIT replies' temperature byte: celsius (the default) or
        /// offset40.
        #[arg(long, value_parser = exohal_ak60::plugin::parse_temperature_byte)]
        temperature: Option<exohal_ak60::mit::TemperatureByte>,
    },
    /// Prints the `ID#DATA` of one command, as `cansend` takes it.
    ///
    /// Servo fields: duty, current_a, brake_current_a, velocity_rad_s,
    /// position_rad (with velocity_rad_s and acceleration_rad_s2: position
    /// and speed), origin=temporary|permanent. MIT fields: position_rad,
    /// velocity_rad_s, kp, kd, torque_nm (absent: 0), or
    /// special=enter|exit|zero (legacy firmware).
    Encode {
        /// servo or mit.
        #[arg(long, value_parser = ControlMode::parse)]
        mode: ControlMode,
        /// MIT framing: legacy (V1.x, V2) or v3.
        #[arg(long, default_value = "legacy", value_parser = MitFraming::parse)]
        firmware: MitFraming,
        /// The driver id, 0-255 (decimal, or hex as 0x68).
        #[arg(long, value_parser = parse_driver_id)]
        id: u8,
        /// FIELD=VALUE, in SI units.
        #[arg(allow_hyphen_values = true)]
        fields: Vec<String>,
    },
    /// Talks to a motor: waits for its feedback, reports it and its rate,
    /// and leaves it released. Commands no motion. When nothing answers it
    /// says what to check and which other drive ids it heard.
    Probe {
        /// The bus: a CAN interface (can0) or an slcan adapter
        /// (slcan:/dev/ttyACM0).
        bus: String,
        /// The driver id (decimal, or hex as 0x68).
        #[arg(long, value_parser = parse_driver_id)]
        id: u8,
        /// servo or mit.
        #[arg(long, default_value = "servo", value_parser = ControlMode::parse)]
        mode: ControlMode,
        /// MIT framing: legacy (V1.x, V2) or v3.
        #[arg(long, default_value = "legacy", value_parser = MitFraming::parse)]
        firmware: MitFraming,
        /// Which shaft the servo feedback's position is of: output or rotor.
        #[arg(long, default_value = "output", value_parser = exohal_ak60::plugin::parse_position_side)]
        position_side: exohal_ak60::servo::PositionSide,
        /// How long to listen, ms.
        #[arg(long, default_value_t = 1000)]
        listen_ms: u64,
        /// slcan adapters: the CAN bitrate, bit/s.
        #[arg(long, default_value_t = 1_000_000)]
        bitrate: u32,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

pub fn ak60(command: &Ak60Command) -> Result<()> {
    match command {
        Ak60Command::Decode {
            file,
            profile,
            motor,
            mode,
            position_side,
            temperature,
        } => {
            let mut options = match profile {
                Some(spec) => {
                    let (origin, text) = exohal::builtin::registry()
                        .find_profile(spec, profiles_dir().as_deref())
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    candump::options_from_profile(&origin, &text, *motor)
                        .map_err(anyhow::Error::msg)?
                }
                None => candump::DecodeOptions::default(),
            };
            options.mode = mode.unwrap_or(options.mode);
            options.position_side = position_side.unwrap_or(options.position_side);
            options.temperature = temperature.unwrap_or(options.temperature);
            let input: Box<dyn io::Read> = if file.as_os_str() == "-" {
                Box::new(io::stdin().lock())
            } else {
                Box::new(
                    File::open(file).with_context(|| format!("cannot open {}", file.display()))?,
                )
            };
            let input = BufReader::new(LineCapped::new(input, MAX_LINE_BYTES));
            let mut out = BufWriter::new(io::stdout().lock());
            let counts = candump::decode(input, &mut out, &mut io::stderr(), &options)
                .with_context(|| format!("{}", file.display()))?;
            out.flush()?;
            eprintln!(
                "{}: {} frames decoded, {} lines or frames not understood (listed above)",
                file.display(),
                counts.decoded,
                counts.not_understood
            );
            Ok(())
        }
        Ak60Command::Encode {
            mode,
            firmware,
            id,
            fields,
        } => {
            let frame =
                candump::encode(*mode, *firmware, *id, fields).map_err(anyhow::Error::msg)?;
            println!("{}", exohal_hal::transport::can::format_candump(&frame));
            Ok(())
        }
        Ak60Command::Probe {
            bus,
            id,
            mode,
            firmware,
            position_side,
            listen_ms,
            bitrate,
            json,
        } => {
            let report = probe::probe(&probe::ProbeOptions {
                bus: bus.clone(),
                id: *id,
                mode: *mode,
                firmware: *firmware,
                position_side: *position_side,
                listen: std::time::Duration::from_millis(*listen_ms),
                bitrate: *bitrate,
            })
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            if *json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "ak60 id {} on {} ({}): feedback {:.1} Hz; position {:.4} rad, velocity {:.3} rad/s, current {:.2} A, {:.0} °C, {}",
                    report.driver_id,
                    report.bus,
                    report.firmware,
                    report.feedback_hz,
                    report.position_rad,
                    report.velocity_rad_s,
                    report.current_a,
                    report.temperature_c,
                    match report.fault {
                        exohal_core::MotorFault::NoFault => "no error".to_string(),
                        f => format!(
                            "error: {}",
                            serde_json::to_value(f)?.as_str().unwrap_or("?")
                        ),
                    }
                );
            }
            Ok(())
        }
    }
}
