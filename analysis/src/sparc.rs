//! Spectral arc length (SPARC), Balasubramanian et al. 2015: the smoothness
//! of a speed profile, the more negative the less smooth.
//!
//! The speed profile is zero-padded to `nfft = 2^(ceil(log2 N) + 4)` points;
//! its magnitude spectrum, normalised by its maximum, is kept up to
//! [`CUTOFF_HZ`], and within that, over the contiguous band from the first to
//! the last bin at least [`AMPLITUDE_THRESHOLD`]; SPARC is minus the arc
//! length of that curve with the frequency axis normalised to the band:
//! `−Σ √((Δf / (f_end − f_start))² + ΔM²)`.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

/// Highest frequency of the spectrum kept, Hz.
pub const CUTOFF_HZ: f64 = 10.0;
/// Magnitude (normalised) that bounds the band kept.
pub const AMPLITUDE_THRESHOLD: f64 = 0.05;

/// SPARC of `speed` sampled at `sample_rate_hz`; `None` for fewer than two
/// samples or a profile with no spectrum (all zero, or not finite).
pub fn sparc(speed: &[f64], sample_rate_hz: f64) -> Option<f64> {
    let rate_ok = sample_rate_hz.is_finite() && sample_rate_hz > 0.0;
    if speed.len() < 2 || !rate_ok || speed.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let nfft = 1usize << ((speed.len() as f64).log2().ceil() as u32 + 4);
    let mut buffer: Vec<Complex<f64>> = speed
        .iter()
        .map(|&v| Complex::new(v, 0.0))
        .chain(std::iter::repeat(Complex::new(0.0, 0.0)))
        .take(nfft)
        .collect();
    FftPlanner::new()
        .plan_fft_forward(nfft)
        .process(&mut buffer);
    let df = sample_rate_hz / nfft as f64;
    // Bins 0..=fc.
    let kept = ((CUTOFF_HZ / df).floor() as usize + 1).min(nfft / 2 + 1);
    let magnitude: Vec<f64> = buffer[..kept].iter().map(|c| c.norm()).collect();
    let peak = magnitude.iter().cloned().fold(0.0, f64::max);
    if peak <= 0.0 {
        return None;
    }
    let normalised: Vec<f64> = magnitude.iter().map(|m| m / peak).collect();
    let first = normalised.iter().position(|&m| m >= AMPLITUDE_THRESHOLD)?;
    let last = normalised.iter().rposition(|&m| m >= AMPLITUDE_THRESHOLD)?;
    let band = &normalised[first..=last];
    if band.len() < 2 {
        return Some(0.0);
    }
    let width = (last - first) as f64 * df;
    let step = df / width;
    Some(
        -band
            .windows(2)
            .map(|w| (step * step + (w[1] - w[0]).powi(2)).sqrt())
            .sum::<f64>(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_implementations_check_value() {
        // exp(−5 t²), t in [−1, 1) at 100 Hz: −1.41403.
        let speed: Vec<f64> = (0..200)
            .map(|k| {
                let t = -1.0 + k as f64 / 100.0;
                (-5.0 * t * t).exp()
            })
            .collect();
        let value = sparc(&speed, 100.0).unwrap();
        assert!((value - -1.41403).abs() < 5e-5, "{value}");
    }

    #[test]
    fn a_jerkier_profile_is_less_smooth() {
        let smooth: Vec<f64> = (0..200)
            .map(|k| (std::f64::consts::PI * k as f64 / 200.0).sin())
            .collect();
        let jerky: Vec<f64> = smooth
            .iter()
            .enumerate()
            .map(|(k, v)| v * (1.0 + 0.3 * (k as f64 * 0.8).sin()))
            .collect();
        assert!(sparc(&jerky, 100.0).unwrap() < sparc(&smooth, 100.0).unwrap());
    }

    #[test]
    fn degenerate_profiles_have_no_value() {
        assert_eq!(sparc(&[1.0], 100.0), None);
        assert_eq!(sparc(&[0.0; 50], 100.0), None);
        assert_eq!(sparc(&[1.0, f64::NAN], 100.0), None);
    }
}
