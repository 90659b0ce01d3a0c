//! `exohal vote` on the real per-frame outputs committed in
//! `tests/data/terrain-scores-zhang2019/` (Zhang et al. 2019, MIT licence,
//! its README): the default rule meets docs/design.md §9's figures against
//! the paper's vote and Zhang et al.'s HMM fusion, and the `paper` rule
//! decides as Eq. (10) written independently (`bench/vote_real.py`, which
//! also writes the HMM).

use std::path::Path;

use crate::common;
use common::{exohal, python, python_has, read_json, succeeded, temp};

fn data(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/terrain-scores-zhang2019")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn the_default_rule_beats_the_paper_vote_at_transitions_on_real_outputs() {
    if !python_has("csv, json, struct", "(the standard library)") {
        return;
    }
    let out = std::process::Command::new(python())
        .args([
            "bench/vote_real.py",
            "--json",
            "--exohal",
            env!("CARGO_BIN_EXE_exohal"),
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run python");
    let text = succeeded(&out);
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(doc["files"], 30);
    assert_eq!(doc["paper_mismatches"], 0, "the paper rule is not Eq. (10)");
    let figure = |rule: &str, key: &str| doc["rules"][rule][key].as_f64().unwrap();
    let (filter, paper, hmm) = (
        "exohal filter (default)",
        "exohal paper",
        "HMM (Zhang 2019)",
    );
    assert!(
        figure(filter, "steady_pct") >= figure(paper, "steady_pct") - 0.5,
        "{text}"
    );
    assert!(
        figure(filter, "transition_pct") >= figure(hmm, "transition_pct"),
        "{text}"
    );
    assert!(
        figure(filter, "transition_pct") >= 1.5 * figure(paper, "transition_pct"),
        "{text}"
    );
    // The same data, the same decisions counted.
    assert_eq!(figure(filter, "transitions"), 240.0, "{text}");
}

#[test]
fn decisions_come_at_the_step_starts_asked_for_and_are_written_as_json() {
    let steps = temp("vote", "steps.csv");
    std::fs::write(
        &steps,
        "leg,t_s\nleft,1.0\nright,1.5\nleft,2.25\nright,40\n",
    )
    .unwrap();
    let json = temp("vote", "steps.json");
    let text = succeeded(&exohal(&[
        "vote",
        "--input",
        &data("indoor-subject02-trial1.csv"),
        "--steps",
        steps.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(
        text.contains("4 decisions (left 2, right 2), decided by filter"),
        "{text}"
    );
    let doc = read_json(&json);
    assert_eq!(doc["rule"], "filter");
    let decisions = doc["decisions"].as_array().unwrap();
    let at: Vec<(String, f64)> = decisions
        .iter()
        .map(|d| {
            (
                d["leg"].as_str().unwrap().to_string(),
                d["t_s"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        at,
        [
            ("left".to_string(), 1.0),
            ("right".to_string(), 1.5),
            ("left".to_string(), 2.25),
            ("right".to_string(), 40.0)
        ]
    );
    assert!(
        decisions
            .iter()
            .all(|d| ["IS", "LG", "DS"].contains(&d["decided"].as_str().unwrap()))
    );
    // Scored, with the paper's vote's figures beside.
    assert!(
        doc["steady_accuracy"].is_number() || doc["steady"] == 0,
        "{doc}"
    );
    assert!(doc["paper_vote"]["confusion"].is_array(), "{doc}");
}

#[test]
fn bad_files_and_settings_are_named() {
    let bad = temp("vote", "bad.csv");
    std::fs::write(
        &bad,
        "t_s,IS,LG,DS,truth\n0.0,0.1,0.8,0.1,LG\n0.1,0.1,high,0.1,LG\n",
    )
    .unwrap();
    for (args, expected) in [
        (
            vec!["--input", bad.to_str().unwrap()],
            "bad.csv: line 3, column LG: expected a probability in [0, 1], got \"high\"",
        ),
        (
            vec![
                "--input",
                &data("indoor-subject02-trial1.csv"),
                "--set",
                "assist.decision=best",
            ],
            "assist.decision",
        ),
        (
            vec![
                "--input",
                &data("indoor-subject02-trial1.csv"),
                "--set",
                "vote.filter.switch_per_s=-1",
            ],
            "vote.filter.switch_per_s",
        ),
        (
            vec!["--input", "/nonexistent.csv"],
            "cannot open /nonexistent.csv",
        ),
    ] {
        let mut all = vec!["vote"];
        all.extend(args.iter().copied());
        let out = exohal(&all);
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}

#[test]
fn a_run_and_its_evaluation_report_the_paper_vote_beside_the_rule_in_force() {
    let (recording, json, eval) = (
        temp("vote", "run.mcap"),
        temp("vote", "run.json"),
        temp("vote", "eval.json"),
    );
    let text = succeeded(&exohal(&[
        "run",
        "--profile",
        "sim",
        "--duration",
        "90",
        "--record",
        recording.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(
        text.contains(
            "decided by filter (assist.decision); the paper's vote (Eq. 10) on the same frames"
        ),
        "{text}"
    );
    let run = read_json(&json);
    assert_eq!(run["decision"], "filter");
    let (ours, paper) = (&run["confusion"], &run["paper_vote"]["confusion"]);
    let total = |m: &serde_json::Value| -> u64 {
        m.as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap())
            .map(|v| v.as_u64().unwrap())
            .sum()
    };
    assert!(
        total(ours) > 50 && total(ours) == total(paper),
        "{ours} {paper}"
    );
    // The recording carries both; its evaluation says the same.
    succeeded(&exohal(&[
        "eval",
        recording.to_str().unwrap(),
        "--json",
        eval.to_str().unwrap(),
    ]));
    let evaluated = read_json(&eval);
    assert_eq!(evaluated["decision"], "filter");
    for key in ["step_precision", "confusion"] {
        assert_eq!(evaluated[key], run[key], "{key}");
        assert_eq!(
            evaluated["paper_vote"][key], run["paper_vote"][key],
            "paper_vote.{key}"
        );
    }
    // It replays bit for bit, the filter's belief and the paper's decisions
    // included.
    let text = succeeded(&exohal(&["replay", recording.to_str().unwrap(), "--check"]));
    assert!(text.contains("reproduced bit for bit"), "{text}");

    // Under the paper's vote there is nothing to put beside it.
    succeeded(&exohal(&[
        "run",
        "--profile",
        "sim",
        "--duration",
        "90",
        "--set",
        "assist.decision=paper",
        "--json",
        json.to_str().unwrap(),
    ]));
    let run_paper = read_json(&json);
    assert_eq!(run_paper["decision"], "paper");
    assert!(run_paper.get("paper_vote").is_none(), "{run_paper}");
    // The same frames and step starts: what the filter's run called the
    // paper's vote is what the paper's run decided.
    assert_eq!(run_paper["confusion"], run["paper_vote"]["confusion"]);
}

/// `exohal vote --errors --fit-stub` on the development data prints its
/// figures and, as a profile section, the stub's defaults (they came from
/// it); a profile with that section runs, and its recording's errors are
/// measured by the same command.
#[test]
fn the_stub_fit_prints_its_defaults_and_a_profile_runs_with_them() {
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/terrain-scores-zhang2019");
    let mut inputs: Vec<String> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .map(|p| p.display().to_string())
        .collect();
    inputs.sort();
    let mut args = vec!["vote", "--errors", "--fit-stub"];
    for input in &inputs {
        args.extend(["--input", input.as_str()]);
    }
    let out = exohal(&args);
    let text = succeeded(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("warning"),
        "every parameter fitted: {stderr}"
    );
    assert!(
        text.starts_with("23117 frames, 120 changes of terrain\n"),
        "{text}"
    );
    assert!(
        text.contains(
            "frames wrong more than 2 s from a change of terrain                      4.4 %"
        ),
        "{text}"
    );
    assert!(text.contains("0.093 / 0.128 s"), "{text}");
    let section = &text[text.find("[classifier]").expect("a profile section")..];
    let parsed: toml::Table = section.parse().expect("the section is TOML");
    let classifier = parsed["classifier"].as_table().unwrap();
    assert_eq!(classifier["model"].as_str(), Some("correlated"));
    let defaults = toml::Value::try_from(exohal_stub::CorrelatedConfig::default()).unwrap();
    assert_eq!(
        classifier["correlated"], defaults,
        "the defaults are the fit"
    );

    // The sim profile with the printed section in place of its own.
    let sim =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/sim.toml"))
            .unwrap();
    let start = sim.find("[classifier]").unwrap();
    let end = start + sim[start..].find("\n[imu.left]").unwrap();
    let profile = temp("vote", "fitted.toml");
    std::fs::write(
        &profile,
        format!("{}{section}{}", &sim[..start], &sim[end..]),
    )
    .unwrap();
    let recording = temp("vote", "fitted.mcap");
    let _ = std::fs::remove_file(&recording);
    succeeded(&exohal(&[
        "run",
        "--profile",
        profile.to_str().unwrap(),
        "--duration",
        "60",
        "--record",
        recording.to_str().unwrap(),
    ]));
    let measured = succeeded(&exohal(&[
        "vote",
        "--errors",
        "--input",
        recording.to_str().unwrap(),
    ]));
    // 60 s at 30 frames/s, the first flight's changes among them.
    let first: Vec<&str> = measured.lines().next().unwrap().split(' ').collect();
    let (frames, changes): (usize, usize) = (first[0].parse().unwrap(), first[2].parse().unwrap());
    assert!(
        (1700..=1810).contains(&frames) && changes >= 2,
        "{measured}"
    );
    assert!(
        measured.contains("mean confidence when right / when wrong"),
        "{measured}"
    );

    // Outputs without a truth cannot be measured, and say so.
    let bare = temp("vote", "no-truth.csv");
    std::fs::write(&bare, "t_s,IS,LG,DS\n0.0,0.1,0.8,0.1\n0.1,0.1,0.8,0.1\n").unwrap();
    let out = exohal(&["vote", "--errors", "--input", bare.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no-truth.csv: no frame has a truth"),
        "{stderr}"
    );
}

/// A fit on data too thin for some parameters says which it could not fit,
/// and those keep the defaults: here one steady sequence, always right.
#[test]
fn a_fit_on_too_little_says_what_it_could_not_fit() {
    let always_right = temp("vote", "always-right.csv");
    let rows: String = (0..200)
        .map(|k| format!("{:.3},0.02,0.96,0.02,LG\n", f64::from(k) / 30.0))
        .collect();
    std::fs::write(&always_right, format!("t_s,IS,LG,DS,truth\n{rows}")).unwrap();
    let out = exohal(&[
        "vote",
        "--fit-stub",
        "--input",
        always_right.to_str().unwrap(),
    ]);
    let text = succeeded(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("200 frames and 0 changes of terrain say nothing of switch_delay_mean_s")
            && stderr.contains("confidence_wrong"),
        "{stderr}"
    );
    let section = &text[text.find("[classifier]").expect("a profile section")..];
    let parsed: toml::Table = section.parse().expect("the section is TOML");
    let fitted = &parsed["classifier"]["correlated"];
    let defaults = exohal_stub::CorrelatedConfig::default();
    assert_eq!(
        fitted["switch_delay_mean_s"].as_float(),
        Some(defaults.switch_delay_mean_s)
    );
    assert_eq!(
        fitted["confidence_wrong"]["mean"].as_float(),
        Some(defaults.confidence_wrong.mean)
    );
}
