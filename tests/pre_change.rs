//! A recording made before issue 24's restructuring (the runtime moved into
//! hal, one plugin contract, the CLI split into commands) must still load,
//! replay bit for bit and evaluate the same. `tests/data/pre-change/`
//! holds it: `short-walk.mcap`, recorded with
//! `exohal run --profile tests/data/pre-change/short-walk.toml --record`
//! at the commit named in that profile, and `short-walk.eval.json`, what
//! `exohal eval --json` said of it then.

use serde_json::Value;
use std::path::Path;

use crate::common;
use common::{exohal, read_json, succeeded};

const FIXTURE: &str = "tests/data/pre-change/short-walk.mcap";
const EVAL: &str = "tests/data/pre-change/short-walk.eval.json";

fn fixture() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(FIXTURE)
        .display()
        .to_string()
}

#[test]
fn the_pre_change_recording_replays_bit_for_bit() {
    let out = exohal(&["replay", &fixture(), "--check"]);
    let text = succeeded(&out);
    assert!(text.contains("reproduced bit for bit"), "{text}");
    assert!(text.contains("1158 ticks"), "{text}");
}

#[test]
fn the_pre_change_recording_evaluates_the_same() {
    let json = common::temp("pre_change", "eval.json");
    let _ = std::fs::remove_file(&json);
    succeeded(&exohal(&[
        "eval",
        &fixture(),
        "--json",
        &json.display().to_string(),
    ]));
    let now = read_json(&json);
    let then = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join(EVAL));
    let mut differences = Vec::new();
    compare("", &then, &now, &mut differences);
    assert!(
        differences.is_empty(),
        "eval of the pre-change recording changed:\n{}",
        differences.join("\n")
    );
}

/// Counts and names exactly; reals to 1e-9 relative, since SPARC's FFT
/// (rustfft) picks its SIMD path at run time and may round differently on
/// another CPU.
fn compare(at: &str, then: &Value, now: &Value, differences: &mut Vec<String>) {
    match (then, now) {
        (Value::Object(a), Value::Object(b)) => {
            for key in a.keys().chain(b.keys().filter(|k| !a.contains_key(*k))) {
                let here = format!("{at}/{key}");
                match (a.get(key), b.get(key)) {
                    (Some(x), Some(y)) => compare(&here, x, y, differences),
                    (Some(_), None) => differences.push(format!("{here}: gone")),
                    (None, _) => differences.push(format!("{here}: new")),
                }
            }
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                compare(&format!("{at}[{i}]"), x, y, differences);
            }
        }
        (Value::Number(a), Value::Number(b)) if a.is_f64() || b.is_f64() => {
            let (x, y) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            if (x - y).abs() > 1e-9 * x.abs().max(y.abs()).max(1e-300) {
                differences.push(format!("{at}: {x} then, {y} now"));
            }
        }
        _ if then == now => {}
        _ => differences.push(format!("{at}: {then} then, {now} now")),
    }
}
