//! A new world plugin declares its own profile table through the
//! parameter contract: hal knows no world's table (not `[world]`, not
//! `[replay]`), checks a declared one against its schema with file, line
//! and key, refuses one no plugin declares, and runs in the world the
//! plugin opens.
//!
//! The plugin here, `treadmill`, reads `[treadmill] length_m` and walks
//! the sim plugin's world along level ground that long.

use exohal_hal::{
    Operator, Pacing, ParamSchema, ParamSpec, ParamType, Profile, Registry, RunWorld, WorldError,
    WorldPlugin, WorldTable, run_session,
};

struct Treadmill;

impl WorldPlugin for Treadmill {
    fn name(&self) -> &'static str {
        "treadmill"
    }

    fn tables(&self) -> Vec<WorldTable> {
        vec![WorldTable {
            name: "treadmill",
            doc: "level ground on a treadmill",
            schema: ParamSchema::new()
                .with(ParamSpec::new(
                    "length_m",
                    ParamType::Float,
                    Some(toml::Value::Float(10.0)),
                ))
                .range("length_m", 1.0, 1000.0)
                .doc("length_m", "how far the belt turns, m"),
            opens_world: true,
        }]
    }

    fn open(&self, profile: &Profile) -> Result<RunWorld, WorldError> {
        let table = profile
            .world_table("treadmill")
            .ok_or(WorldError::NoTable("treadmill"))?;
        // The schema let only a number through.
        let length_m = table
            .get("length_m")
            .and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
            .unwrap_or(10.0);
        let mut walk = profile.clone();
        walk.world_tables = [("world".to_string(), level_ground(length_m))].into();
        exohal_sim::SimWorldPlugin.open(&walk)
    }
}

fn level_ground(length_m: f64) -> toml::Table {
    format!("segments = [{{ kind = \"level\", length_m = {length_m} }}]")
        .parse()
        .unwrap()
}

fn with_treadmill() -> Registry {
    let mut registry = exohal::builtin::registry();
    registry.register_world(Box::new(Treadmill));
    registry
}

/// The shipped `sim` profile with its `[world]` replaced by `table`.
fn sim_with(table: &str) -> String {
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/sim.toml")).unwrap();
    let start = sim.find("[world]").expect("sim has a [world]");
    let end = start + sim[start..].find("\n\n").expect("a blank line after it");
    format!("{}{table}{}", &sim[..start], &sim[end..])
}

fn run(registry: &Registry, text: &str) -> exohal_hal::RunReport {
    let profile = registry
        .parse_profile("treadmill.toml", text, &[])
        .unwrap_or_else(|e| panic!("{e}"));
    run_session(
        &profile,
        registry,
        Pacing::Virtual,
        &Operator::new(),
        &mut |_| {},
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_world_plugin_s_own_table_opens_its_world() {
    let registry = with_treadmill();
    let on_treadmill = run(&registry, &sim_with("[treadmill]\nlength_m = 12"));
    // The same walk through the sim plugin's own table: the same run.
    let on_ground = run(
        &registry,
        &sim_with("[world]\nsegments = [{ kind = \"level\", length_m = 12.0 }]"),
    );
    assert!(
        (8.0..30.0).contains(&on_treadmill.duration_s),
        "12 m of level ground: {} s",
        on_treadmill.duration_s
    );
    assert_eq!(on_treadmill.duration_s, on_ground.duration_s);
    assert_eq!(on_treadmill.counts, on_ground.counts);
    assert_eq!(
        format!("{:?}", on_treadmill.decisions),
        format!("{:?}", on_ground.decisions)
    );
}

#[test]
fn a_world_table_is_checked_against_its_plugin_s_schema_at_its_line() {
    let text = sim_with("[treadmill]\nlength_m = -4");
    let line = text.lines().position(|l| l == "length_m = -4").unwrap() + 1;
    let e = with_treadmill()
        .parse_profile("treadmill.toml", &text, &[])
        .unwrap_err();
    assert_eq!(e.line, Some(line), "{e}");
    assert_eq!(e.key.as_deref(), Some("treadmill.length_m"), "{e}");
    let mismatch = e.mismatch.as_deref().expect("expected and found");
    assert_eq!(mismatch.expected, "a number in [1, 1000]");
    assert_eq!(mismatch.found, "-4");
    let e = with_treadmill()
        .parse_profile("treadmill.toml", &sim_with("[treadmill]\nspeed = 3"), &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("treadmill.speed: expected one of the keys length_m, found an unknown key"),
        "{e}"
    );
}

#[test]
fn a_table_no_world_plugin_declares_is_refused_naming_those_that_are() {
    // Without the treadmill registered, its table is nobody's.
    let text = sim_with("[treadmill]\nlength_m = 12");
    let line = text.lines().position(|l| l == "[treadmill]").unwrap() + 1;
    let e = exohal::builtin::registry()
        .parse_profile("treadmill.toml", &text, &[])
        .unwrap_err();
    assert_eq!(e.line, Some(line), "{e}");
    let e = e.to_string();
    assert!(e.contains("unknown section [treadmill]"), "{e}");
    assert!(
        e.contains("[world] (sim), [course] (sim), [replay] (replay)"),
        "{e}"
    );
    // With it, the message names it among the others.
    let e = with_treadmill()
        .parse_profile("x.toml", &sim_with("[treadmil]\nlength_m = 12"), &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("[treadmill] (treadmill)"), "{e}");
    // A top-level key that is no table is a slip, refused at once.
    let e = exohal::builtin::registry()
        .parse_profile("x.toml", &format!("seed = 4\n{}", sim_with("")), &[])
        .unwrap_err();
    assert_eq!(e.line, Some(1), "{e}");
    let e = e.to_string();
    assert!(
        e.contains("seed: expected one of hal's sections description, run,"),
        "{e}"
    );
    assert!(
        e.contains("found 4 at the top level; run.seed is a setting"),
        "{e}"
    );
}
