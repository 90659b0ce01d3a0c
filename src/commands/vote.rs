//! `exohal vote`: the decision stage offline on a classifier's per-frame
//! outputs (`exohal_analysis::vote`).

use anyhow::{Context, Result};
use clap::Args;
use exohal_analysis::error_model::{ErrorTable, Sequence, fit, profile_section, read_recording};
use exohal_analysis::vote::{
    DEFAULT_STEP_PERIOD_S, VoteReport, VoteSettings, ZHANG2019_FRAME_RATE_HZ, decide,
    periodic_steps, read_scores, read_steps,
};
use exohal_hal::transport::input::{LineCapped, MAX_LINE_BYTES};
use std::fs::File;
use std::path::PathBuf;

#[derive(Args)]
pub struct VoteArgs {
    /// The per-frame outputs: CSV with `t_s,IS,LG,DS[,truth]`, or Zhang et
    /// al. 2019's `frame,p_LG,p_US,p_DS,p_UR,p_DR,label` unchanged. With
    /// --errors or --fit-stub: repeatable, each a sequence, and an exohal
    /// recording (.mcap: /classification against /camera/truth) too.
    #[arg(long, value_name = "FILE.csv", required = true)]
    input: Vec<PathBuf>,
    /// Prints how the classifier errs in time (error runs, changes of
    /// terrain, confidences), pooled over the inputs, which need a truth.
    #[arg(long, conflicts_with_all = ["steps", "set", "json"])]
    errors: bool,
    /// Fits the stub classifier's correlated model to the inputs (which
    /// need a truth) and prints its profile section.
    #[arg(long, conflicts_with_all = ["steps", "set", "json"])]
    fit_stub: bool,
    /// With --errors or --fit-stub: keeps every Nth frame of each input,
    /// to compare outputs at one frame rate (a run's length in time
    /// depends on how often frames sample it).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1000))]
    every_nth: u32,
    /// Step starts every S seconds: the left leg's at t0 + k·S, the right
    /// leg's half a period later.
    #[arg(long, value_name = "S", default_value_t = DEFAULT_STEP_PERIOD_S, conflicts_with = "steps")]
    step_period: f64,
    /// Real step starts instead: CSV rows `leg,t_s` (left or right, seconds
    /// on the input's clock).
    #[arg(long, value_name = "FILE.csv")]
    steps: Option<PathBuf>,
    /// Frames per second of a file in Zhang et al.'s layout, which has
    /// frame indices, not times.
    #[arg(long, value_name = "HZ", default_value_t = ZHANG2019_FRAME_RATE_HZ)]
    frame_rate: f64,
    /// Sets a key as a profile would (repeatable): assist.decision=paper,
    /// vote.filter.switch_per_s=0.5, vote.staleness_ms=...
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Writes the decisions and figures as JSON.
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
}

fn open(path: &PathBuf) -> Result<LineCapped<File>> {
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    // A line longer than any row ends the read (`--input /dev/zero`).
    Ok(LineCapped::new(file, MAX_LINE_BYTES))
}

/// The inputs as sequences of outcomes against their truth.
fn sequences(args: &VoteArgs) -> Result<Vec<Sequence>> {
    let mut sequences = Vec::new();
    for path in &args.input {
        let name = path.display().to_string();
        let sequence = if path.extension().is_some_and(|e| e == "mcap") {
            read_recording(path)?
        } else {
            let scores = read_scores(open(path)?, &name, args.frame_rate)?;
            Sequence::from_scores(&name, &scores.frames)
        };
        let sequence = sequence.every_nth(args.every_nth as usize);
        if sequence.frames.is_empty() {
            anyhow::bail!(
                "{name}: no frame has a truth (a `truth` column, a `label`, or /camera/truth)"
            );
        }
        sequences.push(sequence);
    }
    Ok(sequences)
}

pub fn vote(args: &VoteArgs) -> Result<()> {
    if args.errors || args.fit_stub {
        let sequences = sequences(args)?;
        let table = ErrorTable::measure(&sequences);
        if args.errors {
            print!("{}", table.render());
        }
        if args.fit_stub
            && let Some(fitted) = fit(&sequences)
        {
            let unfitted = table.unfitted();
            if !unfitted.is_empty() {
                eprintln!(
                    "exohal: warning: {} frames and {} changes of terrain say nothing of {}: \
                     those are not fitted (defaults, or no rate)",
                    table.frames,
                    table.changes,
                    unfitted.join(", ")
                );
            }
            print!("{}", profile_section(&fitted));
        }
        return Ok(());
    }
    let [input] = args.input.as_slice() else {
        anyhow::bail!(
            "--input: one file decides ({} given); several are for --errors and --fit-stub",
            args.input.len()
        );
    };
    let settings = VoteSettings::with_overrides(&args.set)?;
    if let Some(json) = &args.json {
        let mut inputs = vec![input.as_path()];
        inputs.extend(args.steps.as_deref());
        super::check_output("--json", json, &inputs)?;
    }
    let name = input.display().to_string();
    let scores = read_scores(open(input)?, &name, args.frame_rate)?;
    let steps = match &args.steps {
        Some(path) => read_steps(open(path)?, &path.display().to_string(), scores.origin_s)?,
        None => periodic_steps(&scores.frames, args.step_period)?,
    };
    let decisions = decide(&scores.frames, &steps, &settings, scores.origin_s)?;
    let report = VoteReport::new(settings.rule(), decisions);
    print!("{}", report.render());
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
