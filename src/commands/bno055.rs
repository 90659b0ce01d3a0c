//! `exohal bno055`: bring-up tools for a Bosch BNO055 on a serial port.

use anyhow::Result;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum Bno055Command {
    /// Brings the sensor up and reports chip id, firmware, self-test,
    /// calibration status and a few live samples.
    Probe {
        /// The serial port (`/dev/ttyUSB0`, `/dev/pts/N`).
        port: String,
        /// Prints the report as JSON.
        #[arg(long)]
        json: bool,
        /// How many samples, 100 ms apart.
        #[arg(long, default_value_t = 5)]
        samples: usize,
        /// Fusion mode: imu or ndof.
        #[arg(long, default_value = "imu", value_parser = parse_fusion)]
        fusion: exohal_bno055::sensor::FusionMode,
        /// Saves the calibration profile to this file if the sensor is fully
        /// calibrated by the last sample.
        #[arg(long, value_name = "FILE")]
        save_calibration: Option<PathBuf>,
    },
}

pub fn parse_fusion(s: &str) -> Result<exohal_bno055::sensor::FusionMode, String> {
    match s {
        "imu" => Ok(exohal_bno055::sensor::FusionMode::Imu),
        "ndof" => Ok(exohal_bno055::sensor::FusionMode::Ndof),
        other => Err(format!("{other:?}: expected imu or ndof")),
    }
}

pub fn bno055(command: &Bno055Command) -> Result<()> {
    let Bno055Command::Probe {
        port,
        json,
        samples,
        fusion,
        save_calibration,
    } = command;
    let report = exohal_bno055::probe::probe(
        port,
        *fusion,
        (*samples).max(1),
        save_calibration.as_deref(),
    )?;
    if *json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", exohal_bno055::probe::describe(&report));
    }
    if !report.self_test.passed {
        anyhow::bail!("self-test failed: {}", report.self_test.failed.join(", "));
    }
    Ok(())
}
