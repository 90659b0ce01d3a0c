//! The subcommands, one module each: its arguments (clap) and its run
//! function. What two commands share is here.

pub mod ak60;
pub mod bno055;
pub mod camera;
pub mod classify;
pub mod dataset;
pub mod emulate;
pub mod eval;
pub mod phase;
pub mod plugins;
pub mod profiles;
pub mod replay;
pub mod run;
pub mod train;

use std::path::PathBuf;

/// A CAN driver id, decimal or hex (`0x68`).
pub fn parse_driver_id(s: &str) -> Result<u8, String> {
    let parsed = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u8::from_str_radix(hex, 16),
        None => s.parse::<u8>(),
    };
    parsed.map_err(|_| format!("{s:?}: expected a driver id 0-255 (or 0x00-0xFF)"))
}

/// `left` or `right`.
pub fn parse_leg(s: &str) -> Result<exohal_core::Leg, String> {
    match s {
        "left" => Ok(exohal_core::Leg::Left),
        "right" => Ok(exohal_core::Leg::Right),
        other => Err(format!("{other:?}: expected left or right")),
    }
}

/// `./profiles`, when there is one: where profiles are looked for beside
/// the shipped ones.
pub fn profiles_dir() -> Option<PathBuf> {
    let dir = PathBuf::from("profiles");
    dir.is_dir().then_some(dir)
}

/// The profile's warnings, on stderr.
pub fn warn_about(profile: &exohal_hal::Profile) {
    for warning in &profile.warnings {
        eprintln!("warning: {warning}");
    }
}
