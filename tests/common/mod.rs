//! Helpers the CLI-level test files share. Each test binary compiles its
//! own copy and uses only some of them.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `exohal` binary under test with `args`. An `exohal run` in real
/// time (the emulated and images profiles, or `--realtime`) takes
/// [`one_run_at_a_time`] first.
pub fn exohal(args: &[&str]) -> Output {
    exohal_in(std::path::Path::new(env!("CARGO_MANIFEST_DIR")), args)
}

/// [`exohal`] with `cwd` as the working directory.
pub fn exohal_in(cwd: &std::path::Path, args: &[&str]) -> Output {
    let real_time = args.first() == Some(&"run")
        && args
            .iter()
            .any(|a| matches!(*a, "emulated" | "images" | "--realtime"));
    let _one = real_time.then(one_run_at_a_time);
    Command::new(env!("CARGO_BIN_EXE_exohal"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run exohal")
}

/// Held while a test runs `exohal run`: real-time runs of the emulated
/// profiles keep their deadlines and their emulators' reply times only if
/// two of them do not share this machine's cores (CI has two).
pub fn one_run_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static RUNS: std::sync::Mutex<()> = std::sync::Mutex::new(());
    RUNS.lock().unwrap_or_else(|p| p.into_inner())
}

/// A fresh path `name` in this test binary's own temporary folder (`suite`
/// keeps the binaries apart); whatever was there is removed.
pub fn temp(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exohal-{suite}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path
}

/// Asserts that `out` is a success, showing its stderr when not; returns
/// its stdout.
pub fn succeeded(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The JSON file at `path`.
pub fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The Python that runs the interop scripts: `EXOHAL_PYTHON`, else python3.
pub fn python() -> String {
    std::env::var("EXOHAL_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Whether that Python can `import modules` (e.g. `"adafruit_bno055,
/// serial"`). Without them the test says it was skipped, naming what to
/// `pip install`; with `EXOHAL_REQUIRE_PYTHON=1` (CI does) it fails
/// instead.
pub fn python_has(modules: &str, pip: &str) -> bool {
    let probe = Command::new(python())
        .args(["-c", &format!("import {modules}")])
        .output();
    if probe.is_ok_and(|o| o.status.success()) {
        return true;
    }
    assert!(
        std::env::var_os("EXOHAL_REQUIRE_PYTHON").is_none(),
        "EXOHAL_REQUIRE_PYTHON is set but {} cannot import {modules}",
        python()
    );
    eprintln!(
        "SKIPPED: {modules} not importable by {} (pip install {pip})",
        python()
    );
    false
}

/// The `[path]` section of the shipped exosuit profile (`"motor.left"`),
/// checked to name `plugin` and validated by it as a `kind` device;
/// returned without its `plugin` key.
pub fn exosuit_section(path: &str, plugin: &str, kind: exohal_hal::DeviceKind) -> toml::Table {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/exosuit.toml"
    ))
    .unwrap();
    let profile: toml::Table = toml::from_str(&text).unwrap();
    let mut section = path
        .split('.')
        .try_fold(&profile, |t, k| t.get(k)?.as_table())
        .unwrap_or_else(|| panic!("no [{path}] in the exosuit profile"))
        .clone();
    assert_eq!(
        section
            .remove("plugin")
            .and_then(|p| p.as_str().map(str::to_string)),
        Some(plugin.to_string()),
        "[{path}] plugin"
    );
    exohal::builtin::registry()
        .get(plugin)
        .unwrap()
        .validate(kind, &section)
        .unwrap_or_else(|e| panic!("[{path}]: {e}"));
    section
}

/// Asserts that `exohal run --profile emulated --set SET` fails naming
/// `needle` (the key, or what it should be), for each pair.
pub fn emulated_rejects(cases: &[(&str, &str)]) {
    for (set, needle) in cases {
        let out = exohal(&["run", "--profile", "emulated", "--set", set]);
        assert!(!out.status.success(), "{set}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{set}: {err}");
    }
}
