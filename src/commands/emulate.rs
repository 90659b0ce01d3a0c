//! `exohal emulate`: wire-level emulators of the devices, for any client.

use super::{parse_driver_id, parse_leg};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::io::{self, Write};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(Subcommand)]
pub enum EmulateCommand {
    /// A BNO055 in UART mode (115200 8N1) following the simulated walker's
    /// hip on the paper's protocol in wall-clock time: page 0 and the page-1
    /// configuration registers, statuses, mode-switch and reset timing,
    /// calibration. Serves until Ctrl-C.
    Bno055(EmulateBno055Args),
    /// An AK60-6 behind an slcan (LAWICEL) adapter: open the port with any
    /// slcan client (python-can's slcan interface, slcand) at 1 Mbit/s and
    /// drive the motor as behind a CANable. Serves until Ctrl-C.
    Ak60(EmulateAk60Args),
}

#[derive(Args)]
pub struct EmulateAk60Args {
    /// The drive's id, 0-255 (decimal, or hex as 0x68).
    #[arg(long, default_value = "1", value_parser = parse_driver_id)]
    id: u8,
    /// Firmware: servo, mit (legacy framing) or mit-v3.
    #[arg(long, default_value = "servo")]
    mode: String,
    /// A fault to inject (repeatable): drop=P, silent=S, over-temperature=S,
    /// over-current=S, bus-off=S, hot=S, diverge=S (P a probability, S seconds
    /// from start; `overtemperature`, `overcurrent`, `busoff` still read).
    #[arg(long = "fault", value_name = "FAULT")]
    faults: Vec<String>,
    /// Seed of the drop fault.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Periodic feedback rate, Hz (servo and V3 firmware; 1-500).
    #[arg(long, default_value_t = 50.0)]
    feedback_hz: f64,
    /// Which shaft the feedback's position is of: output or rotor.
    #[arg(long, default_value = "output", value_parser = exohal_ak60::plugin::parse_position_side)]
    position_side: exohal_ak60::servo::PositionSide,
    /// Legacy MIT: reply on identifier 0 (old firmware's quirk).
    #[arg(long)]
    reply_on_id_zero: bool,
    /// Legacy MIT: 6-byte replies without temperature and error.
    #[arg(long)]
    six_byte_replies: bool,
}

#[derive(Args)]
pub struct EmulateBno055Args {
    /// A fault to inject (repeatable): drop=P, garbage=P, overrun=P[:BURST],
    /// slow=MS[:P], disconnect=S, silent=S.
    #[arg(long = "fault", value_name = "FAULT")]
    faults: Vec<String>,
    /// Seed of the walk, the faults and the sensor's calibration offsets.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The hip the sensor sits on: left or right.
    #[arg(long, default_value = "left", value_parser = parse_leg)]
    leg: exohal_core::Leg,
    /// The chip axis pointing up the thigh.
    #[arg(long, default_value = "-x", allow_hyphen_values = true)]
    up_axis: String,
    /// The chip axis pointing forward.
    #[arg(long, default_value = "+z", allow_hyphen_values = true)]
    forward_axis: String,
    /// The chip's tilt on the thigh, degrees (what a driver's
    /// standing_offset_deg then has to be).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    tilt_deg: f64,
}

pub fn emulate_ak60(args: &EmulateAk60Args) -> Result<()> {
    use exohal_ak60::emulator::{Ak60Emulator, EmulatorConfig};
    use exohal_ak60::firmware::Firmware;
    let firmware = Firmware::parse(&args.mode).map_err(|e| anyhow::anyhow!("--mode {e}"))?;
    use exohal_ak60::faults::DriveFaults;
    let faults = DriveFaults::parse(&args.faults)?;
    for warning in DriveFaults::old_spellings(&args.faults) {
        eprintln!("warning: --fault {warning}");
    }
    if !(1.0..=500.0).contains(&args.feedback_hz) {
        anyhow::bail!(
            "--feedback-hz {}: expected 1-500 (the drive's range)",
            args.feedback_hz
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    super::stop_on_signals(stop.clone())?;
    let (master, keep) =
        exohal_hal::transport::serial::pty_pair().context("cannot open a pseudo-terminal")?;
    let path = master.slave_path().to_string();
    println!("{path}");
    io::stdout().flush()?;
    eprintln!(
        "AK60-6 emulator ({}, driver id {}) behind an slcan adapter on {path}; Ctrl-C stops.",
        args.mode, args.id
    );
    let drive = Ak60Emulator::new(EmulatorConfig {
        driver_id: args.id,
        firmware,
        feedback_hz: args.feedback_hz,
        position_side: args.position_side,
        reply_on_id_zero: args.reply_on_id_zero,
        six_byte_replies: args.six_byte_replies,
        ..EmulatorConfig::default()
    });
    exohal_ak60::slcan_server::serve(master, keep, drive, faults, args.seed, stop)
        .with_context(|| format!("serving {path}"))
}

pub fn emulate(command: &EmulateCommand) -> Result<()> {
    use exohal_bno055::emulator::{BodyHip, Emulator, EmulatorConfig, Faults, serve};
    let args = match command {
        EmulateCommand::Bno055(args) => args,
        EmulateCommand::Ak60(args) => return emulate_ak60(args),
    };
    let axis = |name: &str, value: &str| {
        value
            .parse::<exohal_bno055::mounting::SignedAxis>()
            .map_err(|m| anyhow::anyhow!("--{name}: {m}"))
    };
    let mounting = exohal_bno055::mounting::Mounting::new(
        axis("up-axis", &args.up_axis)?,
        axis("forward-axis", &args.forward_axis)?,
        args.tilt_deg.to_radians(),
    )
    .map_err(|m| anyhow::anyhow!("--up-axis, --forward-axis: {m}"))?;
    let faults = Faults::parse(&args.faults).map_err(|e| anyhow::anyhow!("{e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    super::stop_on_signals(stop.clone())?;
    let (master, keep) = exohal_hal::transport::serial::pty_pair()
        .map_err(|e| anyhow::anyhow!("cannot open a pseudo-terminal: {e}"))?;
    let path = master.slave_path().to_string();
    println!("{path}");
    io::stdout().flush()?;
    let described = if faults == Faults::default() {
        "no faults".to_string()
    } else {
        format!("faults {}", args.faults.join(", "))
    };
    eprintln!(
        "BNO055 emulator (UART, 115200 8N1) on {path}: the {} hip of the simulated walker on the paper's protocol, seed {}, {described}. Ctrl-C stops.",
        args.leg, args.seed
    );
    let hip = BodyHip {
        body: Arc::new(exohal_sim::WallClockBody::paper(args.seed)),
        leg: args.leg,
    };
    let emulator = Emulator::new(
        EmulatorConfig {
            mounting,
            heading_rad: 0.5,
            seed: args.seed,
            faults,
            fault_clock: None,
        },
        Box::new(hip),
    );
    serve(master, keep, emulator, stop).map_err(|e| anyhow::anyhow!("{path}: {e}"))
}
