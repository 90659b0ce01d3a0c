//! `exohal run`: the controller on a hardware profile.

use super::{profiles_dir, warn_about};
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::{self, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

#[derive(Args)]
pub struct RunArgs {
    /// Profile name (shipped, or in ./profiles) or path to a .toml file.
    #[arg(long, default_value = "sim")]
    profile: String,
    /// Overrides a profile key, e.g. --set run.mode=vision-off (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Stops after this many seconds of run time.
    #[arg(long)]
    duration: Option<f64>,
    /// Paces the run in real time (the real-time runner: absolute deadlines,
    /// a vision thread, jitter statistics). Type `stop` and Enter to latch
    /// zero assistance as a fault does (the run goes on recorded), `arm` and
    /// Enter to re-arm once no fault is present, `end` and Enter to end the
    /// run as Ctrl-C does.
    #[arg(long)]
    realtime: bool,
    /// Also writes the summary as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Records the run to this MCAP file (same as --set run.record=PATH); an
    /// existing file is never overwritten.
    #[arg(long, value_name = "PATH")]
    record: Option<PathBuf>,
    /// Injects a fault at T_S seconds of run time, e.g.
    /// imu.left:disconnect@5 (repeatable; see --help for every kind).
    // The long help, every device's kinds, is the registry's (`main`).
    #[arg(long = "fault", value_name = "DEVICE:KIND@T_S")]
    faults: Vec<exohal_hal::FaultSpec>,
    /// Serves the run live to Foxglove on ADDR:PORT (default
    /// 127.0.0.1:8765; same as --set live.address=ADDR:PORT), in real time:
    /// every channel of the recording, and on loopback the operator's
    /// parameters (assist.gains.IS/LG/DS, run.mode) and services (/arm,
    /// /stop, /mark).
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = exohal_live::DEFAULT_ADDRESS)]
    live: Option<String>,
}

pub fn run(args: &RunArgs) -> Result<()> {
    let registry = exohal::builtin::registry();
    let mut set = args.set.clone();
    if let Some(d) = args.duration {
        // Checked here, so that a bad value is blamed on --duration, not on
        // a --set the user never typed (the range is run.duration_s's).
        if !(0.001..=86_400.0).contains(&d) {
            anyhow::bail!("--duration {d:?}: expected seconds in [0.001, 86400]");
        }
        set.push(format!("run.duration_s={d}"));
    }
    if let Some(json) = &args.json {
        let record: Vec<&std::path::Path> = args.record.iter().map(|p| p.as_path()).collect();
        super::check_output("--json", json, &record)?;
    }
    if let Some(path) = &args.record {
        let path = path
            .to_str()
            .context("the --record path is not valid UTF-8")?;
        // A TOML string, so that any path survives the override parser.
        set.push(format!("run.record={}", toml::Value::String(path.into())));
    }
    if let Some(address) = &args.live {
        set.push(format!(
            "live.address={}",
            toml::Value::String(address.clone())
        ));
    }
    let mut profile = registry.load_profile(&args.profile, &set, profiles_dir().as_deref())?;
    warn_about(&profile);
    registry.add_faults(&mut profile, &args.faults)?;
    // Ctrl-C, SIGTERM, SIGHUP and SIGQUIT end the run cleanly: the runner
    // ramps the motors to zero and releases them, and the summary is still
    // written. In real time `arm` on stdin re-arms after a fault
    // (docs/design.md §6).
    let operator = exohal_hal::Operator::new();
    super::stop_on_signals(operator.stop_flag())?;
    // Real hardware (or its wire-level emulators) and a live view run in
    // real time: hal's one rule.
    use exohal_hal::run::session::RealTimeBecause;
    let (pacing, because) = exohal_hal::Pacing::for_profile(&profile, &registry, args.realtime);
    match because {
        Some(RealTimeBecause::Hardware(section)) => {
            eprintln!("{section} drives real hardware: running in real time");
        }
        Some(RealTimeBecause::Live(address)) => {
            eprintln!("served live on {address}: running in real time");
        }
        None => {}
    }
    let realtime = matches!(pacing, exohal_hal::Pacing::RealTime(_));
    // The live view starts before the run, so that a client sees it from
    // its first tick.
    let live = match profile
        .live
        .as_ref()
        .and_then(|l| Some((l, l.address.as_deref()?)))
    {
        Some((settings, address)) => {
            let address = address
                .parse()
                .with_context(|| format!("live.address {address:?} is not IP:PORT"))?;
            let initial = exohal_core::AssistSettings {
                mode: profile.controller.mode,
                gains: profile.controller.gains,
            };
            let server = exohal_live::LiveServer::start(
                settings,
                address,
                &operator,
                initial,
                profile.controller.decision,
            )?;
            eprintln!("{}", server.startup_line());
            Some(server)
        }
        None => None,
    };
    if realtime {
        let operator = operator.clone();
        std::thread::spawn(move || {
            for line in io::stdin().lines().map_while(Result::ok) {
                operator.command(&line);
            }
        });
    }
    // The control loop only stores its progress; a thread of its own draws
    // the bar, so terminal output never runs inside a tick.
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{bar:40}] {percent:>3}% {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(profile.origin.clone());
    let done = Arc::new(AtomicU64::new(0));
    let drawing = Arc::new(AtomicBool::new(true));
    let drawer = {
        let (bar, done, drawing) = (bar.clone(), done.clone(), drawing.clone());
        std::thread::spawn(move || {
            while drawing.load(Ordering::Relaxed) {
                bar.set_position(done.load(Ordering::Relaxed));
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
        })
    };
    let summary = exohal_hal::run_session(&profile, &registry, pacing, &operator, &mut |share| {
        done.store((share * 1000.0) as u64, Ordering::Relaxed)
    });
    drawing.store(false, Ordering::Relaxed);
    let _ = drawer.join();
    bar.finish_and_clear();
    let mut summary = summary?;
    summary.live = live.map(exohal_live::LiveServer::finish);
    // The JSON before the terminal: after SIGHUP the terminal may be gone,
    // and what cannot be printed is no reason to lose the summary.
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let _ = write!(io::stdout().lock(), "{}", summary.render());
    if let Some(e) = &summary.recording_error {
        anyhow::bail!("the recording failed: {e}");
    }
    if !summary.stop_errors.is_empty() {
        anyhow::bail!(
            "a device failed at stop: {}",
            summary.stop_errors.join("; ")
        );
    }
    if summary.interrupted {
        anyhow::bail!("interrupted: motors ramped to zero and released, summary written");
    }
    if !summary.device_failures.is_empty() {
        let failed: Vec<String> = summary
            .device_failures
            .iter()
            .map(|f| format!("{} at {:.2} s: {}", f.device, f.t_s, f.error))
            .collect();
        // What the failure did: an IMU or a motor stops the assistance, a
        // camera or a classifier only the vision.
        let vision_only = summary
            .device_failures
            .iter()
            .all(|f| f.device == "camera" || f.device == "classifier");
        let consequence = if vision_only {
            "vision was lost, assistance went on at Vision Off gains"
        } else {
            "assistance was stopped"
        };
        let recorded = match &summary.recording {
            Some(r) => format!(", recorded to {}", r.path),
            None => String::new(),
        };
        anyhow::bail!(
            "a device failed during the run ({consequence}; the run went on{recorded}): {}",
            failed.join("; ")
        );
    }
    Ok(())
}
