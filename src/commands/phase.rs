//! `exohal phase`: the gait-phase estimator offline on a recorded hip angle.

use anyhow::{Context, Result};
use clap::Args;
use exohal_analysis::phase::{PhaseOptions, run_phase};
use exohal_core::gait::{OscillatorConfig, PhaseConfig, PsiMode};
use exohal_hal::transport::input::{LineCapped, MAX_LINE_BYTES};
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Write};
use std::path::PathBuf;

#[derive(Args)]
pub struct PhaseArgs {
    /// The recorded hip angle (CSV).
    #[arg(long)]
    input: PathBuf,
    /// Where to write the result (CSV); stdout if absent.
    #[arg(long)]
    output: Option<PathBuf>,
    /// Amplitude learning gain η, 1/s.
    #[arg(long)]
    eta: Option<f64>,
    /// Phase coupling gain νφ, 1/s.
    #[arg(long)]
    nu_phi: Option<f64>,
    /// Frequency learning gain νω, 1/s².
    #[arg(long)]
    nu_omega: Option<f64>,
    /// Number of harmonics besides the offset.
    #[arg(long)]
    harmonics: Option<usize>,
    /// Initial gait frequency, Hz.
    #[arg(long)]
    omega_init_hz: Option<f64>,
    /// Which ψ: the paper's Eqs. (6)-(7), or the smoothed one (default).
    #[arg(long, value_parser = ["paper", "smoothed"])]
    psi: Option<String>,
    /// Longest time constant of the smoothed ψ, s.
    #[arg(long)]
    psi_time_constant_s: Option<f64>,
}

impl PhaseArgs {
    fn options(&self) -> Result<PhaseOptions> {
        let mut oscillator = OscillatorConfig::default();
        let mut phase = PhaseConfig::default();
        if let Some(v) = self.eta {
            oscillator.eta = v;
        }
        if let Some(v) = self.nu_phi {
            oscillator.nu_phi = v;
        }
        if let Some(v) = self.nu_omega {
            oscillator.nu_omega = v;
        }
        if let Some(v) = self.harmonics {
            oscillator.harmonics = v;
        }
        if let Some(hz) = self.omega_init_hz {
            oscillator.omega_init_rad_s = std::f64::consts::TAU * hz;
        }
        if let Some(psi) = &self.psi {
            phase.psi = psi.parse::<PsiMode>().map_err(anyhow::Error::msg)?;
        }
        if let Some(v) = self.psi_time_constant_s {
            phase.psi_time_constant_s = v;
        }
        Ok(PhaseOptions { oscillator, phase })
    }
}

pub fn phase(args: &PhaseArgs) -> Result<()> {
    let options = args.options()?;
    if let Some(output) = &args.output {
        super::check_output("--output", output, &[&args.input])?;
    }
    let input =
        File::open(&args.input).with_context(|| format!("cannot open {}", args.input.display()))?;
    // A line longer than any row ends the read (`--input /dev/zero`).
    let input = LineCapped::new(input, MAX_LINE_BYTES);
    let stderr = io::stderr().lock();
    let summary = match &args.output {
        Some(path) => {
            let file =
                File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
            run_phase(
                BufReader::new(input),
                BufWriter::new(file),
                stderr,
                &options,
            )
        }
        None => run_phase(
            BufReader::new(input),
            BufWriter::new(io::stdout().lock()),
            stderr,
            &options,
        ),
    }
    .with_context(|| format!("{}", args.input.display()))?;
    let mut err = io::stderr().lock();
    writeln!(
        err,
        "exohal phase: {} rows, {} skipped, {} step starts",
        summary.rows, summary.skipped, summary.steps
    )?;
    Ok(())
}
