//! `exohal replay`: a recording re-run, checked bit for bit or
//! re-classified counterfactually.

use anyhow::Result;
use clap::Args;
use indicatif::ProgressBar;
use std::path::PathBuf;

#[derive(Args)]
pub struct ReplayArgs {
    /// The MCAP recording.
    file: PathBuf,
    /// Confirms that the controller reproduces the recording bit for bit.
    #[arg(long)]
    check: bool,
    /// Counterfactual replay: re-classifies the recorded frames with this
    /// classifier plugin, re-runs the controller on the recorded IMU samples
    /// and motor feedback, and reports the steps whose gain changed and the
    /// precision of both runs. Needs --out.
    #[arg(long, value_name = "PLUGIN", requires = "out")]
    classifier: Option<String>,
    /// Overrides a key of the re-run's profile (repeatable), e.g.
    /// --set classifier.seed=7 or --set assist.gains.IS=1.6.
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "classifier")]
    set: Vec<String>,
    /// Where the counterfactual re-run is recorded (never overwritten).
    #[arg(long, value_name = "FILE.mcap")]
    out: Option<PathBuf>,
}

pub fn replay(args: &ReplayArgs) -> Result<()> {
    let registry = exohal::builtin::registry();
    if let (Some(classifier), Some(out)) = (&args.classifier, &args.out) {
        let operator = exohal_hal::Operator::new();
        super::stop_on_signals(operator.stop_flag())?;
        let bar = ProgressBar::new(1000);
        bar.set_message(format!(
            "re-running {} with {classifier}",
            args.file.display()
        ));
        let report = exohal_analysis::replay::counterfactual(
            &args.file,
            classifier,
            &args.set,
            out,
            &registry,
            &operator,
            &mut |share| bar.set_position((share * 1000.0) as u64),
        )
        .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        print!("{}", report.render());
        println!("re-run recorded to {}", out.display());
        if !args.check {
            return Ok(());
        }
    }
    if !args.check {
        anyhow::bail!(
            "say what to do with {}: --check, or --classifier PLUGIN --out FILE",
            args.file.display()
        );
    }
    let report = exohal_analysis::replay::check(&args.file, &registry)?;
    if let Some(why) = &report.truncated {
        eprintln!(
            "exohal: {}: the file ends early ({why}); checked what it holds",
            args.file.display()
        );
    }
    match &report.divergence {
        None => {
            println!(
                "{}: reproduced bit for bit: {} ticks, {} recorded outputs compared",
                args.file.display(),
                report.ticks,
                report.compared
            );
            Ok(())
        }
        Some(d) => anyhow::bail!("{}: {d}", args.file.display()),
    }
}
