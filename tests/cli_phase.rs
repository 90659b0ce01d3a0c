//! `exohal phase` as users run it: the real binary on a CSV file.

use std::path::Path;
use std::process::Command;

fn exohal(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args(args)
        .output()
        .expect("run exohal")
}

fn sample() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/sample-walk.csv")
        .display()
        .to_string()
}

#[test]
fn phase_on_the_sample_walk() {
    let out = exohal(&["phase", "--input", &sample()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let input = std::fs::read_to_string(sample()).unwrap();
    let mut lines = stdout.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,hip_deg,theta_hat_deg,omega_rad_s,phase1_rad,psi_rad,phase_rad,step_start")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let inputs: Vec<&str> = input.lines().skip(1).collect();
    assert_eq!(rows.len(), inputs.len());
    for (row, line) in rows.iter().zip(&inputs) {
        assert_eq!(row.len(), 8);
        // t_s and hip_deg are echoed as text, unchanged.
        assert_eq!(format!("{},{}", row[0], row[1]), *line);
        let phase: f64 = row[6].parse().unwrap();
        assert!((0.0..std::f64::consts::TAU).contains(&phase));
        assert!(row[7] == "0" || row[7] == "1");
    }
    // 54 s of walking at a 1.05 s stride, a 6 s stop in the middle.
    let steps = rows.iter().filter(|r| r[7] == "1").count();
    assert!((45..=56).contains(&steps), "{steps} step starts");
    let stopped: Vec<_> = rows
        .iter()
        .filter(|r| r[0].parse::<f64>().unwrap() > 32.0 && r[0].parse::<f64>().unwrap() < 36.0)
        .collect();
    assert!(
        stopped.iter().all(|r| r[7] == "0"),
        "a step start while standing"
    );
    // Once locked, ω is the stride frequency.
    let late: Vec<f64> = rows
        .iter()
        .filter(|r| r[0].parse::<f64>().unwrap() > 50.0)
        .map(|r| r[3].parse().unwrap())
        .collect();
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    assert!(
        (mean - std::f64::consts::TAU / 1.05).abs() < 0.3,
        "omega {mean}"
    );
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("step starts"), "{stderr}");
}

#[test]
fn output_file_nan_rows_and_overrides() {
    let dir = std::env::temp_dir().join(format!("exohal-phase-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("in.csv");
    std::fs::write(
        &input,
        "t_s,hip_deg\n0.00,10\n0.01,NaN\n0.02,11\n0.03,\n0.04,12\n",
    )
    .unwrap();
    let output = dir.join("out.csv");
    let out = exohal(&[
        "phase",
        "--input",
        input.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
        "--psi",
        "paper",
        "--eta",
        "4",
        "--harmonics",
        "2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stdout.is_empty(),
        "stdout must stay empty with --output"
    );
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("line 3") && stderr.contains("line 5"),
        "{stderr}"
    );
    let written = std::fs::read_to_string(&output).unwrap();
    assert_eq!(written.lines().count(), 4);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn malformed_input_fails_with_the_line_number() {
    let dir = std::env::temp_dir().join(format!("exohal-phase-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("bad.csv");
    std::fs::write(&input, "t_s,hip_deg\n0.00,10\n0.01,ten\n").unwrap();
    let out = exohal(&["phase", "--input", input.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("line 3: hip_deg: expected a number of degrees, got \"ten\""),
        "{stderr}"
    );
    let out = exohal(&[
        "phase",
        "--input",
        input.to_str().unwrap(),
        "--harmonics",
        "0",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("oscillator.harmonics"));
    std::fs::remove_dir_all(&dir).unwrap();
}
