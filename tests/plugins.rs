//! Plugin libraries as users load them: the example plugin (built by
//! `cargo test` as a dev-dependency) named by path and by name, in a whole
//! simulated run; `exohal plugins inspect` on good and bad files; a plugin
//! written in C against `plugin-sdk/include/exohal_plugin.h`, whose layout
//! is checked against the Rust ABI; and every bad case a clear error.

use exohal_plugin::abi;
use std::mem::{offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common;
use common::exohal;

/// The library `name` that cargo built for this test run.
fn built_library(name: &str) -> PathBuf {
    exohal_hal::plugin::dynamic::built_beside_this_executable(name)
        .unwrap_or_else(|| panic!("lib{name}.so was not built for this test"))
}

fn example() -> String {
    built_library("exohal_example").display().to_string()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn failed(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "expected a failure, got: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_ne!(out.status.code(), None, "killed by a signal: {out:?}");
    stderr(out)
}

/// `cc` builds `source` (in tests/data/plugins) into `out` with `flags`.
fn cc(source: &str, out: &Path, flags: &[&str]) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let status = Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(root.join("plugin-sdk/include"))
        .args(flags)
        .arg(root.join("tests/data/plugins").join(source))
        .arg("-o")
        .arg(out)
        .status()
        .expect("run cc (a C compiler is needed to build the C plugins of these tests)");
    assert!(status.success(), "cc {source} failed");
}

/// The C plugin, built with `flags`, as `lib{name}.so` in a folder of
/// `suite`'s own (tests run in parallel: each builds into its own folder).
fn c_plugin(suite: &str, name: &str, flags: &[&str]) -> PathBuf {
    let path = common::temp(&format!("plugins-{suite}"), &format!("lib{name}.so"));
    let mut all = vec!["-shared", "-fPIC"];
    all.extend_from_slice(flags);
    cc("constant.c", &path, &all);
    path
}

fn run_json(args: &[&str], name: &str) -> serde_json::Value {
    let path = common::temp("plugins", name);
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--json", path.to_str().unwrap()]);
    common::succeeded(&exohal(&all));
    common::read_json(&path)
}

fn example_sets(lib: &str) -> Vec<String> {
    ["classifier", "imu.left", "imu.right"]
        .iter()
        .flat_map(|s| ["--set".to_string(), format!("{s}.plugin.path={lib}")])
        .collect()
}

#[test]
fn the_example_plugin_runs_the_sim_by_path() {
    let lib = example();
    let sets = example_sets(&lib);
    let mut args: Vec<&str> = vec![
        "--profile",
        "profiles/plugin-example.toml",
        "--duration",
        "30",
    ];
    args.extend(sets.iter().map(String::as_str));
    let json = run_json(&args, "example.json");
    let counts = &json["counts"];
    assert!(counts["classified"].as_u64().unwrap() > 800, "{counts}");
    assert_eq!(counts["classifier_errors"], 0, "{counts}");
    // The example IMUs carry the gait: both legs' steps are found.
    for leg in ["left", "right"] {
        let steps = json["steps"][leg].as_u64().unwrap();
        assert!((15..=30).contains(&steps), "{leg}: {steps} steps in 30 s");
    }
    // Its classifier reads the rendered pixels: the first stairs (from
    // 12 m on) are seen as stairs on some steps, level ground on others.
    // Rows truth, columns decided, in IS, LG, DS order.
    let confusion = &json["confusion"];
    assert!(confusion[0][0].as_u64().unwrap() > 0, "{confusion}");
    assert!(confusion[1][1].as_u64().unwrap() > 0, "{confusion}");
}

#[test]
fn a_plugin_is_found_by_name_on_the_search_path() {
    // The C plugin "c-constant" is looked for as libexohal_c_constant.so,
    // then libc_constant.so, in each folder of EXOHAL_PLUGIN_PATH.
    let lib = c_plugin("search", "c_constant", &[]);
    let dir = lib.parent().unwrap().to_path_buf();
    let json = common::temp("plugins", "by-name.json");
    let run = |name: &str| {
        Command::new(env!("CARGO_BIN_EXE_exohal"))
            .args(["run", "--profile", "sim", "--duration", "25", "--json"])
            .arg(&json)
            .args(["--set", &format!("classifier.plugin={name}")])
            .env("EXOHAL_PLUGIN_PATH", &dir)
            .output()
            .unwrap()
    };
    common::succeeded(&run("c-constant"));
    // It answers level ground, always: the first flight's steps are
    // decided LG.
    let confusion = &common::read_json(&json)["confusion"];
    assert_eq!(confusion[0][0], 0, "{confusion}");
    assert!(confusion[0][1].as_u64().unwrap() > 3, "{confusion}");
    let e = failed(&run("nosuch"));
    assert!(
        e.contains("classifier.plugin")
            && e.contains("no classifier plugin \"nosuch\"")
            && e.contains(&dir.join("libexohal_nosuch.so").display().to_string()),
        "the error lists where it looked: {e}"
    );
    std::fs::copy(&lib, dir.join("libexohal_other.so")).unwrap();
    let e = failed(&run("other"));
    assert!(
        e.contains(
            "found for plugin \"other\" on the search path, but it is plugin \"c-constant\""
        ),
        "{e}"
    );
}

#[test]
fn undeclared_and_ill_typed_parameters_name_the_key() {
    let lib = example();
    let sets = example_sets(&lib);
    let with = |extra: &[&str]| {
        let mut args: Vec<&str> = vec![
            "run",
            "--profile",
            "profiles/plugin-example.toml",
            "--duration",
            "1",
        ];
        args.extend(sets.iter().map(String::as_str));
        args.extend_from_slice(extra);
        exohal(&args)
    };
    let e = failed(&with(&["--set", "classifier.thresold=3"]));
    assert!(
        e.contains("classifier.thresold: expected one of the keys")
            && e.contains("edge_threshold")
            && e.contains("found an unknown key"),
        "{e}"
    );
    let e = failed(&with(&["--set", "imu.left.noise_deg=\"loud\""]));
    assert!(
        e.contains("imu.left.noise_deg: expected a number in [0, 10], found a string (\"loud\")"),
        "{e}"
    );
    let e = failed(&with(&["--set", "imu.right.noise_deg=50"]));
    assert!(e.contains("expected a number in [0, 10], found 50"), "{e}");
    let e = failed(&with(&["--set", "imu.left.edge_threshold=1"]));
    assert!(
        e.contains("imu.left.edge_threshold: expected one of the keys")
            && e.contains("offset_deg")
            && e.contains("noise_deg")
            && e.contains("found an unknown key"),
        "a classifier key on the IMU: {e}"
    );
    let e = failed(&with(&[
        "--set",
        "motor.left.plugin.path=".to_string().as_str(),
    ]));
    assert!(e.contains("motor.left.plugin"), "{e}");
}

#[test]
fn a_plugin_that_panics_is_an_error_not_a_crash() {
    let lib = example();
    let sets = example_sets(&lib);
    let mut args: Vec<&str> = vec![
        "--profile",
        "profiles/plugin-example.toml",
        "--duration",
        "10",
    ];
    args.extend(sets.iter().map(String::as_str));
    args.extend_from_slice(&["--set", "classifier.panic_after_frames=40"]);
    let json = run_json(&args, "panic.json");
    let counts = &json["counts"];
    assert_eq!(counts["classified"], 40, "{counts}");
    let errors = counts["classifier_errors"].as_u64().unwrap();
    assert!(
        errors > 200,
        "every frame after the panic is an error: {counts}"
    );
    // Without classifications the vote has nothing: assistance goes on at
    // the level-ground gain, as Vision Off.
    assert!(
        json["time_in_gain_s"]["left"]["LG"].as_f64().unwrap() > 5.0,
        "{json}"
    );
}

#[test]
fn inspect_prints_what_a_library_provides() {
    let lib = example();
    let out = exohal(&["plugins", "inspect", &lib]);
    let text = common::succeeded(&out);
    for expected in [
        "exohal plugin example 0.1.0 (ABI version 1)",
        "provides: classifier, imu",
        "edge_threshold (classifier, a float) = 6.0 in [0, 255]",
        "noise_deg (imu, a float) = 0.5 in [0, 10]",
    ] {
        assert!(text.contains(expected), "{expected:?} missing in:\n{text}");
    }
    let out = exohal(&["plugins", "inspect", &lib, "--json"]);
    let json: serde_json::Value = serde_json::from_str(&common::succeeded(&out)).unwrap();
    assert_eq!(json["name"], "example");
    assert_eq!(json["kinds"], serde_json::json!(["classifier", "imu"]));
    assert_eq!(json["parameters"][1]["name"], "min_edges");
    assert_eq!(json["parameters"][1]["type"], "integer");
}

/// A shared library of the system that exports no entry point: the C
/// library this test runs on.
fn system_library() -> PathBuf {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.contains("/libc.so") || p.contains("/libc-"))
        .map(PathBuf::from)
        .expect("libc is mapped")
}

#[test]
fn inspect_says_why_a_file_is_not_a_plugin() {
    let dir = common::temp("plugins", "a-directory");
    std::fs::create_dir_all(&dir).unwrap();
    let v2 = c_plugin("inspect", "c_v2", &["-DABI_VERSION=2"]);
    let short = c_plugin("inspect", "c_short", &["-DSTRUCT_SIZE=64"]);
    let wild = c_plugin("inspect", "c_wild", &["-DWILD_NAME"]);
    // The C plugin cut to half its length, as an interrupted copy leaves it.
    let whole = c_plugin("inspect", "c_whole", &[]);
    let bytes = std::fs::read(&whole).unwrap();
    let truncated = common::temp("plugins-inspect", "libc_truncated.so");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let data_symbol = common::temp("plugins-inspect", "libc_data_symbol.so");
    cc("data_symbol.c", &data_symbol, &["-shared", "-fPIC"]);
    let cases: Vec<(String, &str)> = vec![
        ("README.md".into(), "not a loadable shared library"),
        ("/no/such/libplugin.so".into(), "no such file"),
        (dir.display().to_string(), "is a directory"),
        // A device never ends: it once filled memory until the host was
        // killed.
        ("/dev/zero".into(), "not a regular file"),
        (
            system_library().display().to_string(),
            "exports no `exohal_plugin_descriptor`: not an exohal plugin",
        ),
        (
            v2.display().to_string(),
            "plugin ABI version 2, but this exohal speaks version 1",
        ),
        (
            short.display().to_string(),
            "descriptor is 64 bytes, but ABI version 1 has",
        ),
        // Each of these once killed the host (SIGBUS, SIGSEGV) without a
        // word.
        (truncated.display().to_string(), "truncated: a segment's"),
        (
            data_symbol.display().to_string(),
            "`exohal_plugin_descriptor` is exported as Data, not as a function",
        ),
        (
            wild.display().to_string(),
            "plugin name points at 0x10, 10 bytes that are not the library's readable memory",
        ),
    ];
    for (file, expected) in cases {
        let out = exohal(&["plugins", "inspect", &file]);
        let e = failed(&out);
        assert_eq!(out.status.code(), Some(1), "{file}: {e}");
        assert!(
            e.contains(expected) && e.contains(file.trim_start_matches("./")),
            "{file}: {e}"
        );
    }
    // In a profile, the same reasons, at the key.
    let e = failed(&exohal(&[
        "run",
        "--profile",
        "sim",
        "--set",
        &format!("classifier.plugin.path={}", v2.display()),
    ]));
    assert!(
        e.contains("classifier.plugin.path") && e.contains("plugin ABI version 2"),
        "{e}"
    );
}

#[test]
fn a_plugin_written_in_c_loads_and_classifies() {
    let lib = c_plugin("classify", "c_constant", &[]);
    let text = common::succeeded(&exohal(&["plugins", "inspect", lib.to_str().unwrap()]));
    assert!(text.contains("exohal plugin c-constant 1.0.0"), "{text}");
    let images = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/terrain-samples");
    let out = exohal(&[
        "classify",
        "--classifier",
        lib.to_str().unwrap(),
        "--set",
        "confidence=0.75",
        "--images",
        images.to_str().unwrap(),
        "--json",
    ]);
    let doc: serde_json::Value = serde_json::from_str(common::succeeded(&out).trim()).unwrap();
    let answers = doc["images"].as_array().unwrap();
    assert_eq!(answers.len(), 12, "{doc}");
    for a in answers {
        assert_eq!(a["class"], "LG", "{a}");
        assert_eq!(a["confidence"].as_f64().unwrap(), 0.75, "{a}");
    }
}

/// Every size and offset of `exohal_plugin.h`, as a C compiler lays it out.
fn c_layout() -> std::collections::HashMap<String, usize> {
    let exe = common::temp("plugins", "layout");
    cc("layout.c", &exe, &[]);
    let out = Command::new(&exe).output().unwrap();
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let (k, v) = l.rsplit_once(' ').unwrap();
            (k.to_string(), v.parse().unwrap())
        })
        .collect()
}

#[test]
fn the_c_header_lays_out_every_type_as_rust_does() {
    let c = c_layout();
    let mut checked = 0;
    let mut check = |key: &str, rust: usize| {
        assert_eq!(
            c.get(key),
            Some(&rust),
            "{key}: C says {:?}, Rust {rust}",
            c.get(key)
        );
        checked += 1;
    };
    macro_rules! size {
        ($c:literal, $t:ty) => {
            check(concat!($c, " size"), size_of::<$t>())
        };
    }
    macro_rules! at {
        ($c:literal, $t:ty, $f:ident, $cf:literal) => {
            check(concat!($c, ".", $cf), offset_of!($t, $f))
        };
        ($c:literal, $t:ty, $f:ident) => {
            check(concat!($c, ".", stringify!($f)), offset_of!($t, $f))
        };
    }
    size!("exohal_str", abi::StrRef);
    size!("exohal_param_value", abi::ParamValue);
    at!("exohal_param_value", abi::ParamValue, integer);
    at!("exohal_param_value", abi::ParamValue, float, "float_");
    at!("exohal_param_value", abi::ParamValue, string);
    at!("exohal_param_value", abi::ParamValue, floats);
    at!("exohal_param_value", abi::ParamValue, float_count);
    size!("exohal_param_spec", abi::ParamSpec);
    at!("exohal_param_spec", abi::ParamSpec, doc);
    at!("exohal_param_spec", abi::ParamSpec, kinds);
    at!("exohal_param_spec", abi::ParamSpec, default, "default_");
    at!("exohal_param_spec", abi::ParamSpec, min);
    at!("exohal_param_spec", abi::ParamSpec, max);
    size!("exohal_param", abi::Param);
    at!("exohal_param", abi::Param, value);
    size!("exohal_error_buf", abi::ErrorBuf);
    at!("exohal_error_buf", abi::ErrorBuf, len);
    at!("exohal_error_buf", abi::ErrorBuf, cap);
    at!("exohal_error_buf", abi::ErrorBuf, ptr);
    size!("exohal_host_services", abi::HostServices);
    at!("exohal_host_services", abi::HostServices, now_ns);
    at!("exohal_host_services", abi::HostServices, body_hip);
    size!("exohal_build_info", abi::BuildInfo);
    at!("exohal_build_info", abi::BuildInfo, leg);
    at!("exohal_build_info", abi::BuildInfo, pixels_needed);
    at!("exohal_build_info", abi::BuildInfo, seed);
    at!("exohal_build_info", abi::BuildInfo, host);
    size!("exohal_frame_view", abi::FrameView);
    at!("exohal_frame_view", abi::FrameView, width);
    at!("exohal_frame_view", abi::FrameView, height);
    at!("exohal_frame_view", abi::FrameView, format);
    at!("exohal_frame_view", abi::FrameView, truth);
    at!("exohal_frame_view", abi::FrameView, data);
    at!("exohal_frame_view", abi::FrameView, len);
    size!("exohal_classification", abi::ClassificationOut);
    at!("exohal_classification", abi::ClassificationOut, terrain);
    at!("exohal_classification", abi::ClassificationOut, confidence);
    at!(
        "exohal_classification",
        abi::ClassificationOut,
        probabilities
    );
    size!("exohal_imu_sample", abi::ImuSampleOut);
    at!("exohal_imu_sample", abi::ImuSampleOut, hip_flexion_rad);
    at!("exohal_imu_sample", abi::ImuSampleOut, hip_velocity_rad_s);
    at!("exohal_imu_sample", abi::ImuSampleOut, calibration);
    size!("exohal_motor_command", abi::MotorCommandIn);
    at!("exohal_motor_command", abi::MotorCommandIn, velocity_rad_s);
    size!("exohal_motor_state", abi::MotorStateOut);
    at!("exohal_motor_state", abi::MotorStateOut, position_rad);
    at!("exohal_motor_state", abi::MotorStateOut, velocity_rad_s);
    at!("exohal_motor_state", abi::MotorStateOut, current_a);
    at!("exohal_motor_state", abi::MotorStateOut, temperature_c);
    at!("exohal_motor_state", abi::MotorStateOut, fault);
    size!("exohal_camera_table", abi::CameraTable);
    at!("exohal_camera_table", abi::CameraTable, read);
    at!("exohal_camera_table", abi::CameraTable, destroy);
    size!("exohal_classifier_table", abi::ClassifierTable);
    at!("exohal_classifier_table", abi::ClassifierTable, classify);
    at!("exohal_classifier_table", abi::ClassifierTable, destroy);
    size!("exohal_imu_table", abi::ImuTable);
    at!("exohal_imu_table", abi::ImuTable, read);
    at!("exohal_imu_table", abi::ImuTable, destroy);
    size!("exohal_motor_table", abi::MotorTable);
    at!("exohal_motor_table", abi::MotorTable, write);
    at!("exohal_motor_table", abi::MotorTable, read);
    at!("exohal_motor_table", abi::MotorTable, destroy);
    size!("exohal_descriptor", abi::PluginDescriptor);
    at!("exohal_descriptor", abi::PluginDescriptor, struct_size);
    at!("exohal_descriptor", abi::PluginDescriptor, name);
    at!("exohal_descriptor", abi::PluginDescriptor, version);
    at!("exohal_descriptor", abi::PluginDescriptor, summary);
    at!("exohal_descriptor", abi::PluginDescriptor, kinds);
    at!("exohal_descriptor", abi::PluginDescriptor, flags);
    at!("exohal_descriptor", abi::PluginDescriptor, params);
    at!("exohal_descriptor", abi::PluginDescriptor, param_count);
    at!("exohal_descriptor", abi::PluginDescriptor, camera);
    at!("exohal_descriptor", abi::PluginDescriptor, classifier);
    at!("exohal_descriptor", abi::PluginDescriptor, imu);
    at!("exohal_descriptor", abi::PluginDescriptor, motor);
    assert_eq!(
        checked,
        c.len(),
        "every line the C side printed was compared"
    );
}

#[test]
fn a_device_keeps_its_library_loaded() {
    use exohal_core::{Frame, PixelFormat};
    use exohal_hal::{BuildContext, RunClock, SharedResources};
    let registry = exohal::builtin::registry();
    let (_, plugin) = registry.load_library(Path::new(&example())).unwrap();
    let ctx = BuildContext {
        section: "classifier".into(),
        leg: None,
        seed: 1,
        world: None,
        pixels_needed: true,
        clock: RunClock::new(),
        body: None,
        shared: SharedResources::default(),
        faults: Vec::new(),
    };
    let mut classifier =
        exohal_hal::Plugin::classifier(&*plugin, &toml::Table::new(), &ctx).unwrap();
    // Nothing but the device refers to the library now; were it unloaded,
    // the call below would jump into unmapped code.
    drop(plugin);
    drop(registry);
    classifier.start().unwrap();
    let striped: Vec<u8> = (0..32 * 32)
        .flat_map(|i| {
            if (i / 32) % 4 < 2 {
                [250u8; 3]
            } else {
                [10u8; 3]
            }
        })
        .collect();
    let frame = Frame {
        t_ns: 5,
        width: 32,
        height: 32,
        format: PixelFormat::Rgb8,
        data: striped,
        truth: None,
        truth_changes: None,
    };
    let c = classifier.classify(&frame).unwrap();
    assert_ne!(
        c.terrain,
        exohal_core::Terrain::LevelGround,
        "16 edges: stairs"
    );
    let flat = Frame {
        data: vec![128; 32 * 32 * 3],
        ..frame
    };
    assert_eq!(
        classifier.classify(&flat).unwrap().terrain,
        exohal_core::Terrain::LevelGround
    );
}
