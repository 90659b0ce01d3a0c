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
pub mod vote;

use std::path::{Path, PathBuf};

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

/// The signals that end a run as an operator's stop does: Ctrl-C (SIGINT),
/// SIGTERM, a closed terminal or ssh session (SIGHUP) and SIGQUIT. Each
/// only sets `flag`, which the runner reads once a tick, so the motors ramp
/// to zero, the recording is closed and the summary is written.
pub const STOP_SIGNALS: [i32; 4] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
    signal_hook::consts::SIGQUIT,
];

/// Sets `flag` on any of [`STOP_SIGNALS`].
pub fn stop_on_signals(flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> anyhow::Result<()> {
    for signal in STOP_SIGNALS {
        signal_hook::flag::register(signal, flag.clone())
            .map_err(|e| anyhow::anyhow!("cannot install the handler of signal {signal}: {e}"))?;
    }
    Ok(())
}

/// Where `path` is, as the file system resolves it: the canonical path of
/// a file that exists, else its folder's canonical path and its name (a
/// file about to be created), else the path as given.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    match (parent.canonicalize(), path.file_name()) {
        (Ok(dir), Some(name)) => dir.join(name),
        _ => path.to_path_buf(),
    }
}

/// Whether the file at `path` is an MCAP recording (its magic).
fn is_recording(path: &Path) -> bool {
    use std::io::Read;
    let mut magic = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .is_ok_and(|()| &magic == b"\x89MCAP0\r\n")
}

/// Refuses an output (`flag` names its option) that would destroy what the
/// command reads or writes: one of `inputs` (the same file by any path,
/// links included), or an existing recording (an MCAP file is never
/// replaced by an output). Called before anything is read or created.
pub fn check_output(flag: &str, output: &Path, inputs: &[&Path]) -> anyhow::Result<()> {
    let out = resolved(output);
    for input in inputs {
        if resolved(input) == out {
            anyhow::bail!(
                "{flag} {}: that is also {}, which this command reads or writes; name another file",
                output.display(),
                input.display()
            );
        }
    }
    if is_recording(output) {
        anyhow::bail!(
            "{flag} {}: that file is a recording (MCAP), and an output never replaces one; name another file",
            output.display()
        );
    }
    Ok(())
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
    let loosened = profile.controller.safety.loosened();
    if !loosened.is_empty() {
        eprintln!(
            "warning: safety bounds loosened beyond their defaults (recorded with the run): {}",
            exohal_hal::run::session::describe_loosened(&loosened)
        );
    }
}
