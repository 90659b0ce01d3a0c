//! `exohal eval FILE...`: many recordings at once, evaluated in parallel
//! (each read forward once, at bounded memory), reported per file and
//! pooled over all of them.

use crate::error::AnalysisError;
use crate::eval::{Evaluation, Series, StepRow, evaluate};
use exohal_core::confusion::precision;
use exohal_hal::record::reader::{Pixels, RecordingReader};
use exohal_hal::run::report::{Transition, by_class, percent};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One recording to evaluate: the path as the command line gave it (a file
/// found in a folder: the folder joined with its path inside), and the
/// file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Input {
    /// As given.
    pub name: String,
    /// Where it is.
    pub path: PathBuf,
    /// Why it cannot be evaluated, known before reading it (a folder that
    /// cannot be listed or holds no recording).
    pub problem: Option<String>,
}

/// The recordings `args` name: files as they are, folders searched
/// (recursively, in name order) for `*.mcap` files. A folder that cannot
/// be listed or holds none is an input with a problem, which its
/// evaluation reports: the others go on.
pub fn inputs(args: &[PathBuf]) -> Vec<Input> {
    let mut out = Vec::new();
    for arg in args {
        let input = |problem: Option<String>| Input {
            name: arg.display().to_string(),
            path: arg.clone(),
            problem,
        };
        if arg.is_dir() {
            let before = out.len();
            match walk(arg, &mut out) {
                Err(e) => out.push(input(Some(format!("cannot list the folder: {e}")))),
                Ok(()) if out.len() == before => {
                    out.push(input(Some("a folder with no .mcap file in it".into())));
                }
                Ok(()) => {}
            }
        } else {
            out.push(input(None));
        }
    }
    out
}

fn walk(dir: &Path, out: &mut Vec<Input>) -> std::io::Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    entries.sort();
    for path in entries {
        if path.is_dir() {
            walk(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "mcap") {
            out.push(Input {
                name: path.display().to_string(),
                path,
                problem: None,
            });
        }
    }
    Ok(())
}

/// What the recorded profile says about a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunInfo {
    /// The profile's origin (`builtin:sim`, a path).
    pub profile: Option<String>,
    /// The run mode.
    pub mode: Option<String>,
    /// The seed.
    pub seed: Option<u64>,
}

/// One recording evaluated.
pub struct Evaluated {
    /// The recorded profile's name, mode and seed.
    pub info: RunInfo,
    /// The analysis.
    pub evaluation: Evaluation,
    /// What the plots draw.
    pub series: Series,
    /// Its scored steps.
    pub steps: Vec<StepRow>,
}

/// Evaluates the recording at `path`, read forward once.
pub fn evaluate_file(
    path: &Path,
    metabolic: Option<&crate::eval::Metabolic>,
    progress: &mut dyn FnMut(f64),
) -> Result<Evaluated, AnalysisError> {
    let mut reader = RecordingReader::open(path, Pixels::Skip)?;
    let info = run_info(reader.metadata().get(exohal_hal::record::PROFILE_METADATA));
    let (evaluation, series, steps) =
        evaluate(&mut reader, metabolic, progress).map_err(|e| e.in_file(path))?;
    Ok(Evaluated {
        info,
        evaluation,
        series,
        steps,
    })
}

fn run_info(metadata: Option<&BTreeMap<String, String>>) -> RunInfo {
    let Some(metadata) = metadata else {
        return RunInfo::default();
    };
    let table: Option<toml::Table> = metadata.get("toml").and_then(|t| t.parse().ok());
    let run = table
        .as_ref()
        .and_then(|t| t.get("run"))
        .and_then(toml::Value::as_table);
    RunInfo {
        profile: metadata.get("origin").cloned(),
        mode: run
            .and_then(|r| r.get("mode"))
            .and_then(toml::Value::as_str)
            .map(str::to_string),
        seed: run
            .and_then(|r| r.get("seed"))
            .and_then(toml::Value::as_integer)
            .and_then(|s| u64::try_from(s).ok()),
    }
}

/// Evaluates every input on `threads` threads (each file on one, the
/// next file to whichever is free); `progress` is told the share of all
/// the work done. Results come back in input order.
pub fn evaluate_all(
    inputs: &[Input],
    threads: usize,
    progress: &(dyn Fn(f64) + Sync),
) -> Vec<Result<Evaluated, AnalysisError>> {
    let next = AtomicUsize::new(0);
    let shares: Mutex<Vec<f64>> = Mutex::new(vec![0.0; inputs.len()]);
    let results: Mutex<Vec<Option<Result<Evaluated, AnalysisError>>>> =
        Mutex::new((0..inputs.len()).map(|_| None).collect());
    let report = |i: usize, share: f64| {
        let total = {
            let mut shares = shares.lock().unwrap_or_else(|p| p.into_inner());
            shares[i] = share;
            shares.iter().sum::<f64>() / inputs.len().max(1) as f64
        };
        progress(total);
    };
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, inputs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(input) = inputs.get(i) else { break };
                    let result = match &input.problem {
                        Some(problem) => Err(AnalysisError::Input {
                            name: input.name.clone(),
                            why: problem.clone(),
                        }),
                        None => evaluate_file(&input.path, None, &mut |share| report(i, share)),
                    };
                    report(i, 1.0);
                    results.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(result);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .map(|r| r.unwrap_or(Err(AnalysisError::NotEvaluated)))
        .collect()
}

/// The per-step figures pooled over several recordings: every scored step
/// of every file counted once.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pooled {
    /// Recordings pooled.
    pub files: usize,
    /// Run time pooled, s.
    pub duration_s: f64,
    /// Scored steps per leg.
    pub steps: BTreeMap<&'static str, u64>,
    /// Per-class precision of the per-step decisions over all the steps.
    pub step_precision: BTreeMap<&'static str, Option<f64>>,
    /// `[truth][decided]` step counts.
    pub confusion: [[u64; 3]; 3],
    /// Accuracy on the step before and after each kind of change, over
    /// every change of every file.
    pub transition_accuracy: BTreeMap<String, Transition>,
    /// Per-class precision of the classifier's per-frame answers.
    pub frame_precision: BTreeMap<&'static str, Option<f64>>,
}

/// [`Pooled`] over `evaluations`.
pub fn pool(evaluations: &[&Evaluation]) -> Pooled {
    let mut confusion = [[0u64; 3]; 3];
    let mut frames = [[0u64; 3]; 3];
    let mut steps = [0u64; 2];
    let mut duration_s = 0.0;
    let mut changes: BTreeMap<String, (u64, f64, f64)> = BTreeMap::new();
    for e in evaluations {
        duration_s += e.duration_s;
        steps[0] += e.decisions.steps["left"];
        steps[1] += e.decisions.steps["right"];
        for t in 0..3 {
            for d in 0..3 {
                confusion[t][d] += e.decisions.confusion[t][d];
                frames[t][d] += e.frame_confusion[t][d];
            }
        }
        for (kind, t) in &e.decisions.transition_accuracy {
            let entry = changes.entry(kind.clone()).or_insert((0, 0.0, 0.0));
            entry.0 += t.count;
            entry.1 += t.before * t.count as f64;
            entry.2 += t.after * t.count as f64;
        }
    }
    Pooled {
        files: evaluations.len(),
        duration_s,
        steps: BTreeMap::from([("left", steps[0]), ("right", steps[1])]),
        step_precision: by_class(precision(&confusion)),
        confusion,
        transition_accuracy: changes
            .into_iter()
            .map(|(kind, (count, before, after))| {
                let n = count.max(1) as f64;
                (
                    kind,
                    Transition {
                        count,
                        before: before / n,
                        after: after / n,
                    },
                )
            })
            .collect(),
        frame_precision: by_class(precision(&frames)),
    }
}

/// The combined report: a line per file (or its error), then the pooled
/// figures.
pub fn render(
    inputs: &[Input],
    results: &[Result<Evaluated, AnalysisError>],
    pooled: &Pooled,
) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let width = inputs
        .iter()
        .map(|i| i.name.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let _ = writeln!(
        s,
        "{:<width$}  {:>8}  {:>6}  {:>8}  {:>8}  {:>8}",
        "file", "time s", "steps", "IS", "LG", "DS"
    );
    for (input, result) in inputs.iter().zip(results) {
        match result {
            Ok(r) => {
                let d = &r.evaluation.decisions;
                let p = d.precision();
                let _ = writeln!(
                    s,
                    "{:<width$}  {:>8.1}  {:>6}  {:>8}  {:>8}  {:>8}{}",
                    input.name,
                    r.evaluation.duration_s,
                    d.steps["left"] + d.steps["right"],
                    percent(p[0]),
                    percent(p[1]),
                    percent(p[2]),
                    if r.evaluation.truncated.is_some() {
                        "  (ends early)"
                    } else {
                        ""
                    }
                );
            }
            Err(e) => {
                let _ = writeln!(s, "{:<width$}  FAILED: {e}", input.name);
            }
        }
    }
    let p = &pooled.step_precision;
    let _ = writeln!(
        s,
        "pooled over {} recordings ({:.1} s; steps: left {}, right {}):",
        pooled.files, pooled.duration_s, pooled.steps["left"], pooled.steps["right"]
    );
    let _ = writeln!(
        s,
        "per-step precision: IS {}, LG {}, DS {}",
        percent(p["IS"]),
        percent(p["LG"]),
        percent(p["DS"])
    );
    exohal_core::confusion::render(&mut s, &pooled.confusion, "decided", "  ");
    if !pooled.transition_accuracy.is_empty() {
        let _ = writeln!(s, "transitions (accuracy on the step before / after):");
        for (kind, t) in &pooled.transition_accuracy {
            let _ = writeln!(
                s,
                "  {kind}  {:>5.1} % / {:>5.1} %   ({} changes)",
                100.0 * t.before,
                100.0 * t.after,
                t.count
            );
        }
    }
    let f = &pooled.frame_precision;
    let _ = writeln!(
        s,
        "per-frame precision: IS {}, LG {}, DS {}",
        percent(f["IS"]),
        percent(f["LG"]),
        percent(f["DS"])
    );
    s
}
