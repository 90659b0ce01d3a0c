//! Validation errors of the controller's configuration.
//!
//! Each configuration struct checks itself once, before the controller is
//! built; below that nothing re-checks. The key is the dotted profile path
//! (`oscillator.eta`), so the profile loader can point at the file and line.

/// A configuration value out of its range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{key}: expected {expected}, got {got}")]
pub struct ConfigError {
    /// Dotted key, as in the profile (`oscillator.eta`).
    pub key: String,
    /// What is allowed.
    pub expected: String,
    /// What was given.
    pub got: String,
}

/// Checks that `value` is finite and lies in `[min, max]`.
pub(crate) fn check_range(key: &str, value: f64, min: f64, max: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else {
        Err(ConfigError {
            key: key.to_string(),
            expected: format!("a number in [{min}, {max}]"),
            got: value.to_string(),
        })
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError {
            key: key.to_string(),
            expected: "a finite number > 0".to_string(),
            got: value.to_string(),
        })
    }
}

/// Fails with `expected` unless `ok`.
pub(crate) fn check(
    key: &str,
    ok: bool,
    expected: &str,
    got: impl ToString,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            key: key.to_string(),
            expected: expected.to_string(),
            got: got.to_string(),
        })
    }
}
