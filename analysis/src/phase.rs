//! `exohal phase`: the gait-phase estimator run offline on a recorded hip
//! angle.
//!
//! Input: CSV with a header naming the columns `t_s` (seconds) and `hip_deg`
//! (degrees, one leg); other columns are ignored, in any order. Output: CSV
//! `t_s,hip_deg,theta_hat_deg,omega_rad_s,phase1_rad,psi_rad,phase_rad,step_start`,
//! one row per used input row, echoing its `t_s` and `hip_deg` text unchanged.
//!
//! The real time deltas are used (irregular sampling and gaps are normal).
//! A row whose `hip_deg` is empty, NaN or infinite, or whose time is not after
//! the previous used row, is reported on the warning stream and skipped. A
//! malformed file (no such columns, a short row, text that is not a number)
//! is an error that names the line.

use exohal_core::config::ConfigError;
use exohal_core::gait::{AdaptiveOscillator, OscillatorConfig, PhaseConfig, PhaseEstimator};
use std::io::{Read, Write};

/// Settings of an offline phase run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseOptions {
    /// The oscillator.
    pub oscillator: OscillatorConfig,
    /// Step detection and ψ.
    pub phase: PhaseConfig,
}

/// What went wrong reading or writing.
#[derive(Debug, thiserror::Error)]
pub enum PhaseCsvError {
    /// The file is not the CSV it should be.
    #[error("line {line}: {message}")]
    Malformed {
        /// 1-based line number in the input.
        line: u64,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A setting is out of range.
    #[error("invalid setting: {0}")]
    Config(#[from] ConfigError),
    /// Reading or writing failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Counts of one run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PhaseSummary {
    /// Rows written.
    pub rows: u64,
    /// Rows skipped (NaN angle, time not increasing).
    pub skipped: u64,
    /// Step starts detected.
    pub steps: u64,
}

const HEADER: [&str; 8] = [
    "t_s",
    "hip_deg",
    "theta_hat_deg",
    "omega_rad_s",
    "phase1_rad",
    "psi_rad",
    "phase_rad",
    "step_start",
];

fn malformed(line: u64, message: impl Into<String>) -> PhaseCsvError {
    PhaseCsvError::Malformed {
        line,
        message: message.into(),
    }
}

fn csv_error(e: csv::Error) -> PhaseCsvError {
    let line = e.position().map_or(0, |p| p.line());
    match e.into_kind() {
        csv::ErrorKind::Io(io) => PhaseCsvError::Io(io),
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => malformed(
            line,
            format!("row has {len} fields, the header has {expected_len}"),
        ),
        csv::ErrorKind::Utf8 { err, .. } => malformed(line, format!("not UTF-8 text: {err}")),
        other => malformed(line, format!("{other:?}")),
    }
}

/// Six decimals, without a sign on zero.
fn fixed6(x: f64) -> String {
    let text = format!("{x:.6}");
    if text == "-0.000000" {
        "0.000000".to_string()
    } else {
        text
    }
}

/// Whether a field means "no value": empty or NaN in any case.
fn is_missing(text: &str) -> bool {
    text.is_empty() || text.eq_ignore_ascii_case("nan")
}

/// Runs the estimator over `input`, writing the CSV to `output` and one line
/// per skipped row to `warnings`.
/// The largest hip angle a row may hold, degrees: a hip flexes about
/// 120° and extends about 30°; beyond a half turn the number is no angle
/// of a hip (a unit mix-up, a corrupt value) and would throw the
/// oscillators off for many cycles.
pub const MAX_HIP_DEG: f64 = 180.0;

/// The longest time a file may span from its first row, s: 1.8·10^10 s,
/// as nanoseconds in a `u64` with room to spare (570 years).
pub const MAX_SPAN_S: f64 = 1.8e10;

pub fn run_phase(
    input: impl Read,
    output: impl Write,
    mut warnings: impl Write,
    options: &PhaseOptions,
) -> Result<PhaseSummary, PhaseCsvError> {
    let mut oscillator = AdaptiveOscillator::new(options.oscillator)?;
    let mut estimator = PhaseEstimator::new(options.phase)?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(input);
    let headers = reader.headers().map_err(csv_error)?.clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h.trim().trim_start_matches('\u{feff}') == name)
            .ok_or_else(|| {
                malformed(
                    1,
                    format!(
                        "the header has no column {name:?} (it has {:?}); expected t_s,hip_deg",
                        headers.iter().collect::<Vec<_>>()
                    ),
                )
            })
    };
    let (t_column, hip_column) = (column("t_s")?, column("hip_deg")?);

    let mut writer = csv::Writer::from_writer(output);
    writer.write_record(HEADER).map_err(csv_error)?;
    let mut summary = PhaseSummary::default();
    let mut origin_s: Option<f64> = None;
    let mut last_ns: Option<u64> = None;
    let mut record = csv::StringRecord::new();
    while reader.read_record(&mut record).map_err(csv_error)? {
        let line = record.position().map_or(0, |p| p.line());
        let t_text = record.get(t_column).unwrap_or_default();
        let hip_text = record.get(hip_column).unwrap_or_default();
        let t_s: f64 = t_text
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| {
                malformed(
                    line,
                    format!("t_s: expected a finite number of seconds, got {t_text:?}"),
                )
            })?;
        let hip = hip_text.trim();
        let hip_deg: f64 = if is_missing(hip) {
            f64::NAN
        } else {
            hip.parse().map_err(|_| {
                malformed(
                    line,
                    format!("hip_deg: expected a number of degrees, got {hip_text:?}"),
                )
            })?
        };
        if !hip_deg.is_finite() {
            writeln!(
                warnings,
                "line {line}: hip_deg is {hip_text:?}, not a finite angle; row skipped"
            )?;
            summary.skipped += 1;
            continue;
        }
        if hip_deg.abs() > MAX_HIP_DEG {
            writeln!(
                warnings,
                "line {line}: hip_deg is {hip_text:?}, beyond ±{MAX_HIP_DEG}°: not a hip angle; row skipped"
            )?;
            summary.skipped += 1;
            continue;
        }
        let origin = *origin_s.get_or_insert(t_s);
        let since_s = t_s - origin;
        if since_s >= MAX_SPAN_S {
            writeln!(
                warnings,
                "line {line}: t_s {t_text:?} is {since_s:e} s after the first row, beyond {MAX_SPAN_S:e} s; row skipped"
            )?;
            summary.skipped += 1;
            continue;
        }
        let t_ns = if since_s >= 0.0 {
            (since_s * 1e9).round() as u64
        } else {
            0
        };
        if since_s < 0.0 || last_ns.is_some_and(|last| t_ns <= last) {
            writeln!(
                warnings,
                "line {line}: t_s {t_text:?} is not after the previous row; row skipped"
            )?;
            summary.skipped += 1;
            continue;
        }
        last_ns = Some(t_ns);
        let Ok(update) = oscillator.update(t_ns, hip_deg.to_radians()) else {
            // Unreachable with a finite angle and an increasing time; keep
            // going rather than lose the rest of the file.
            summary.skipped += 1;
            continue;
        };
        let phase = estimator.update(t_ns, &update, &oscillator);
        summary.rows += 1;
        summary.steps += u64::from(phase.step_start);
        writer
            .write_record([
                t_text,
                hip_text,
                &fixed6(update.theta_hat.to_degrees()),
                &fixed6(update.omega),
                &fixed6(phase.phase1),
                &fixed6(phase.psi),
                &fixed6(phase.phase),
                if phase.step_start { "1" } else { "0" },
            ])
            .map_err(csv_error)?;
    }
    writer.flush()?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(input: &str) -> (Result<PhaseSummary, PhaseCsvError>, String, String) {
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let r = run_phase(
            input.as_bytes(),
            &mut out,
            &mut err,
            &PhaseOptions::default(),
        );
        (
            r,
            String::from_utf8(out).unwrap(),
            String::from_utf8(err).unwrap(),
        )
    }

    #[test]
    fn echoes_time_text_and_skips_nan_rows() {
        let (r, out, err) = run("t_s,hip_deg\n0.000,10\n0.0100,nan\n0.02,11.5\n");
        let s = r.unwrap();
        assert_eq!((s.rows, s.skipped), (2, 1));
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(
            lines[0],
            "t_s,hip_deg,theta_hat_deg,omega_rad_s,phase1_rad,psi_rad,phase_rad,step_start"
        );
        assert!(lines[1].starts_with("0.000,10,"), "{}", lines[1]);
        assert!(lines[2].starts_with("0.02,11.5,"), "{}", lines[2]);
        assert_eq!(lines.len(), 3);
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn columns_are_found_by_name() {
        let (r, out, _) = run("other,hip_deg,t_s\nx,10,0\ny,12,0.01\n");
        assert_eq!(r.unwrap().rows, 2);
        assert!(out.lines().nth(2).unwrap().starts_with("0.01,12,"));
    }

    #[test]
    fn malformed_files_name_the_line() {
        let e = run("t_s,hip_deg\n0,1\n0.01,abc\n").0.unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 3: hip_deg: expected a number of degrees, got \"abc\""
        );
        let e = run("t_s,hip_deg\n0,1\n0.01\n").0.unwrap_err();
        assert_eq!(e.to_string(), "line 3: row has 1 fields, the header has 2");
        let e = run("time,hip\n0,1\n").0.unwrap_err();
        assert!(
            e.to_string()
                .starts_with("line 1: the header has no column \"t_s\""),
            "{e}"
        );
        let e = run("t_s,hip_deg\nnow,1\n").0.unwrap_err();
        assert!(e.to_string().starts_with("line 2: t_s:"), "{e}");
    }

    #[test]
    fn time_going_backwards_is_skipped_with_a_warning() {
        let (r, _, err) = run("t_s,hip_deg\n1.0,1\n0.5,2\n1.0,3\n1.01,4\n");
        assert_eq!(r.unwrap().rows, 2);
        assert_eq!(err.lines().count(), 2, "{err}");
    }

    #[test]
    fn an_impossible_angle_or_time_is_skipped_saying_why() {
        let (r, out, err) = run("t_s,hip_deg\n0,1\n0.01,1e20\n1e300,2\n0.02,3\n");
        let s = r.unwrap();
        assert_eq!((s.rows, s.skipped), (2, 2), "{out}");
        assert!(
            err.contains("line 3: hip_deg is \"1e20\", beyond ±180°"),
            "{err}"
        );
        assert!(
            err.contains("line 4: t_s \"1e300\" is 1e300 s after the first row"),
            "{err}"
        );
        assert!(!err.contains("not after the previous row"), "{err}");
    }

    #[test]
    fn an_endless_line_is_an_error_naming_it() {
        use exohal_hal::transport::input::LineCapped;
        use std::io::Read;
        let input = LineCapped::new(b"t_s,hip_deg\n0,1\n".chain(std::io::repeat(b'1')), 4096);
        let mut out = Vec::new();
        let e = run_phase(input, &mut out, Vec::new(), &PhaseOptions::default()).unwrap_err();
        assert!(
            e.to_string().contains("line 3 is longer than 4096 bytes"),
            "{e}"
        );
    }
}
