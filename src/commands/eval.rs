//! `exohal eval`: the paper's analysis of one recording or a whole study.

use anyhow::{Context, Result};
use clap::Args;
use indicatif::ProgressBar;
use std::path::PathBuf;

#[derive(Args)]
pub struct EvalArgs {
    /// The MCAP recordings, and folders of them (searched for *.mcap). With
    /// several, each is evaluated on its own core and the report has a line
    /// per file and the figures pooled over all.
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Writes DIR/steps.parquet (a row per scored step) and
    /// DIR/runs.parquet (a row per recording).
    #[arg(long, value_name = "DIR")]
    table: Option<PathBuf>,
    /// Also writes the analysis as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Writes PNG plots into this folder (terrain timeline, phase and
    /// reference, confusion matrix, SPARC per segment).
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// Breath-by-breath gas-analyser CSV: columns t_s (run time), VO2 and
    /// VCO2 (mL/min). Needs --mass and --rest.
    #[arg(long, value_name = "FILE.csv", requires_all = ["mass", "rest"])]
    metabolic: Option<PathBuf>,
    /// The wearer's mass, kg.
    #[arg(long, value_name = "KG")]
    mass: Option<f64>,
    /// The standing-rest window of the gas-analyser data, s (run time).
    #[arg(long, value_name = "START:END", allow_hyphen_values = true)]
    rest: Option<String>,
}

pub fn eval(args: &EvalArgs) -> Result<()> {
    if let Some(json) = &args.json {
        let mut read: Vec<&std::path::Path> = args.files.iter().map(|p| p.as_path()).collect();
        read.extend(args.metabolic.as_deref());
        super::check_output("--json", json, &read)?;
    }
    let inputs = exohal_analysis::study::inputs(&args.files);
    let metabolic = match (&args.metabolic, args.mass, &args.rest) {
        (Some(csv), Some(mass_kg), Some(rest)) => {
            anyhow::ensure!(
                inputs.len() == 1,
                "--metabolic is one wearer's gas-analyser data for one recording; {} recordings were given",
                inputs.len()
            );
            let text =
                std::fs::read_to_string(csv).with_context(|| format!("{}", csv.display()))?;
            let samples =
                exohal_analysis::eval::parse_metabolic_csv(&text, &csv.display().to_string())
                    .map_err(anyhow::Error::msg)?;
            let (a, b) = rest
                .split_once(':')
                .and_then(|(a, b)| {
                    Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?))
                })
                .filter(|(a, b)| a < b)
                .with_context(|| {
                    format!("--rest {rest}: expected START:END in seconds, START < END")
                })?;
            anyhow::ensure!(
                mass_kg.is_finite() && mass_kg > 0.0,
                "--mass {mass_kg}: expected a positive mass in kg"
            );
            Some(exohal_analysis::eval::Metabolic {
                samples,
                mass_kg,
                rest_s: (a, b),
            })
        }
        _ => None,
    };
    let bar = ProgressBar::new(1000);
    let (results, pooled) = if let [input] = inputs.as_slice() {
        if let Some(problem) = &input.problem {
            anyhow::bail!("{}: {problem}", input.name);
        }
        bar.set_message(format!("analysing {}", input.name));
        let result =
            exohal_analysis::study::evaluate_file(&input.path, metabolic.as_ref(), &mut |share| {
                bar.set_position((share * 1000.0) as u64)
            })
            .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        print!("{}", result.evaluation.render());
        if let Some(path) = &args.json {
            let text = serde_json::to_string_pretty(&result.evaluation)?;
            std::fs::write(path, text + "\n").with_context(|| format!("{}", path.display()))?;
        }
        (vec![Ok(result)], None)
    } else {
        bar.set_message(format!("analysing {} recordings", inputs.len()));
        let threads = std::thread::available_parallelism().map_or(1, usize::from);
        let results = exohal_analysis::study::evaluate_all(&inputs, threads, &|share| {
            bar.set_position((share * 1000.0) as u64)
        });
        bar.finish_and_clear();
        let ok: Vec<&exohal_analysis::eval::Evaluation> =
            results.iter().flatten().map(|r| &r.evaluation).collect();
        let pooled = exohal_analysis::study::pool(&ok);
        print!(
            "{}",
            exohal_analysis::study::render(&inputs, &results, &pooled)
        );
        if let Some(path) = &args.json {
            let files: Vec<serde_json::Value> = inputs
                .iter()
                .zip(&results)
                .map(|(input, r)| match r {
                    Ok(r) => serde_json::json!({
                        "file": input.name,
                        "profile": r.info.profile,
                        "mode": r.info.mode,
                        "seed": r.info.seed,
                        "evaluation": r.evaluation,
                    }),
                    Err(e) => serde_json::json!({"file": input.name, "error": e.to_string()}),
                })
                .collect();
            let doc = serde_json::json!({"files": files, "pooled": pooled});
            let text = serde_json::to_string_pretty(&doc)?;
            std::fs::write(path, text + "\n").with_context(|| format!("{}", path.display()))?;
        }
        (results, Some(pooled))
    };
    if let Some(dir) = &args.plots {
        for (input, result) in inputs.iter().zip(&results) {
            let Ok(r) = result else { continue };
            // One recording: its plots in DIR; several: each in its own
            // folder, DIR/<index>-<name>.
            let into = if inputs.len() == 1 {
                dir.clone()
            } else {
                let stem = input
                    .path
                    .file_stem()
                    .map_or("run".into(), |s| s.to_string_lossy().into_owned());
                let index = inputs.iter().position(|i| i == input).unwrap_or(0);
                dir.join(format!("{index:03}-{stem}"))
            };
            let written = exohal_analysis::plots::write_plots(&into, &r.evaluation, &r.series)
                .map_err(anyhow::Error::msg)?;
            for p in written {
                println!("plot: {}", p.display());
            }
        }
    }
    if let Some(dir) = &args.table {
        let files: Vec<exohal_analysis::table::EvaluatedFile<'_>> = inputs
            .iter()
            .zip(&results)
            .filter_map(|(input, r)| {
                let r = r.as_ref().ok()?;
                Some(exohal_analysis::table::EvaluatedFile {
                    file: &input.name,
                    profile: r.info.profile.as_deref(),
                    mode: r.info.mode.as_deref(),
                    seed: r.info.seed,
                    evaluation: &r.evaluation,
                    steps: &r.steps,
                })
            })
            .collect();
        for p in exohal_analysis::table::write_tables(dir, &files).map_err(anyhow::Error::msg)? {
            println!("table: {}", p.display());
        }
    }
    let failed = results.iter().filter(|r| r.is_err()).count();
    drop(pooled);
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} recordings could not be evaluated (named above)",
        inputs.len()
    );
    Ok(())
}
