//! `exohal vote`: the decision stage offline on a classifier's per-frame
//! outputs (`exohal_analysis::vote`).

use anyhow::{Context, Result};
use clap::Args;
use exohal::input::{LineCapped, MAX_LINE_BYTES};
use exohal_analysis::vote::{
    DEFAULT_STEP_PERIOD_S, VoteReport, VoteSettings, ZHANG2019_FRAME_RATE_HZ, decide,
    periodic_steps, read_scores, read_steps,
};
use std::fs::File;
use std::path::PathBuf;

#[derive(Args)]
pub struct VoteArgs {
    /// The per-frame outputs: CSV with `t_s,IS,LG,DS[,truth]`, or Zhang et
    /// al. 2019's `frame,p_LG,p_US,p_DS,p_UR,p_DR,label` unchanged.
    #[arg(long, value_name = "FILE.csv")]
    input: PathBuf,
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

pub fn vote(args: &VoteArgs) -> Result<()> {
    let settings = VoteSettings::with_overrides(&args.set)?;
    if let Some(json) = &args.json {
        let mut inputs = vec![args.input.as_path()];
        inputs.extend(args.steps.as_deref());
        super::check_output("--json", json, &inputs)?;
    }
    let name = args.input.display().to_string();
    let scores = read_scores(open(&args.input)?, &name, args.frame_rate)?;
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
