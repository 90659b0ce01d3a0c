//! Hardware profiles: TOML files that say which plugin drives each device,
//! with its parameters, and how the controller is set.
//!
//! A profile is found by path, by name in a `profiles/` folder, or by name
//! among the shipped profiles embedded in the binary, so `exohal run
//! --profile sim` works from any directory. `--set key=value` overrides any
//! key (the value is TOML, or else a string). Everything is validated before
//! any device opens, and an error names the file, the line, the key and what
//! was expected; unknown keys are errors.
//!
//! ```toml
//! [run]
//! mode = "vision-on"          # exo-off | vision-off | vision-on
//! rate_hz = 100
//!
//! [camera]
//! plugin = "sim"
//! fps = 30
//!
//! [imu.left]
//! plugin = "sim"
//!
//! [imu.right]
//! plugin = { path = "../target/release/libmy_imu.so" }   # a plugin library
//! ```
//!
//! hal's own sections are [`SECTIONS`]; every other top-level table is a
//! world plugin's (`[world]`, `[replay]`), declared with its parameters by
//! that plugin ([`world::WorldTable`]) and checked against them when the
//! registry resolves the profile; a table no world plugin declares is an
//! error.
//!
//! A `plugin` is a built-in name, a name found on the registry's plugin
//! search path (`libexohal_NAME.so`), or `{ path = ... }`, relative to the
//! profile's folder; the library's declared parameters are checked like a
//! built-in plugin's.
//!
//! Relative paths in a profile file (a plugin library, and the parameters a
//! plugin declares as paths, [`Plugin::path_parameters`]: weights, image
//! folders, calibration files) are taken from the file's folder, so a
//! profile and what it names move together. Where nothing is there but the
//! path exists from the working directory, as profiles were once read, that
//! is used and the profile gets a warning ([`Profile::warnings`]). Paths
//! given by `--set`, and those in the shipped profiles and in a recording's
//! profile, are taken from the working directory.

pub mod registry;
pub mod resolve;
pub mod world;

use crate::plugin::DeviceKind;
use crate::plugin::params::ParamError;
use exohal_core::assist::{AssistGains, DecisionRule, VoteConfig};
use exohal_core::config::ConfigError;
use exohal_core::control::{PidConfig, SafetyConfig};
use exohal_core::gait::{OscillatorConfig, PhaseConfig};
use exohal_core::{ControllerConfig, Mode};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// Profiles an application embeds, by name: (name, TOML text). They are
/// the application's (exohal's are `exohal::builtin::SHIPPED_PROFILES`),
/// registered with [`registry::Registry::register_profile`]; hal ships
/// none.
pub type Shipped<'a> = &'a [(&'static str, &'static str)];

/// How a run is paced and seeded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSection {
    /// Exo Off, Vision Off or Vision On.
    pub mode: Mode,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Seed of every simulated device.
    pub seed: u64,
    /// Stop after this long, s; absent: when the world is finished.
    pub duration_s: Option<f64>,
    /// The classifier's latency as virtual time models it, ms (measure the
    /// classifier once with its benchmark and write the figure here).
    pub classifier_latency_ms: f64,
    /// Real time: sleep until this long before each deadline, then spin, µs
    /// (0: sleep only).
    pub spin_us: u64,
    /// Real time: SCHED_FIFO priority of the control thread, 1-99 (0: do
    /// not ask for it).
    pub fifo_priority: i32,
    /// Real time: lock memory against page faults.
    pub lock_memory: bool,
    /// Real time: pin the control thread to this CPU.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu: Option<usize>,
    /// Record the run to this MCAP file (relative paths from the working
    /// directory); it must not exist. Absent: no recording.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<std::path::PathBuf>,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            mode: Mode::VisionOn,
            rate_hz: 100.0,
            seed: 1,
            duration_s: None,
            classifier_latency_ms: 30.0,
            spin_us: 0,
            fifo_priority: 80,
            lock_memory: true,
            cpu: None,
            record: None,
        }
    }
}

/// `[live]`: a live view of the run for Foxglove (`exohal run --live`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveSection {
    /// Where the WebSocket server listens (`127.0.0.1:8765`); absent: no
    /// server unless `exohal run --live ADDR:PORT` asks for one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub address: Option<String>,
    /// Camera frames sent per second.
    pub camera_fps: f64,
    /// The gains an operator may set, rad: `[lowest, highest]`.
    pub gain_range_rad: [f64; 2],
    /// Whether clients on a non-loopback address may set parameters and
    /// call services (the protocol has no authentication): off, such a
    /// server is read-only.
    pub remote_control: bool,
    /// Messages the publisher thread's queue holds; what does not fit is
    /// dropped and counted.
    pub queue_len: usize,
    /// Messages the server holds for each client (the SDK's message
    /// backlog): a client that falls behind loses the oldest, counted per
    /// client; one whose control messages (time, parameter updates, service
    /// answers) fill as many is disconnected.
    pub client_backlog: usize,
    /// Origins of web pages that may connect, beside Foxglove's own
    /// (`https://app.foxglove.dev`, and `file://`, which pages loaded from
    /// files send, as Foxglove's desktop app does); `["*"]` allows any. A
    /// client that sends no `Origin` (a native client) is always served; a
    /// page of any other origin is refused before its handshake completes,
    /// since a browser lets every page open a WebSocket to 127.0.0.1.
    pub allowed_origins: Vec<String>,
    /// Host names, beside the bound address and `localhost`, that a
    /// client's `Host` header may name (a name that resolves to this
    /// machine, such as `exo-pc.local`); any other name is refused (DNS
    /// rebinding).
    pub allowed_hosts: Vec<String>,
    /// Connections open at once, handshakes included; more are closed at
    /// once.
    pub max_clients: usize,
    /// The largest message (and frame) a client may send, bytes; a client
    /// that sends a larger one is disconnected. What the protocol's client
    /// messages need (subscriptions, parameters, service calls) is a few kB.
    pub max_message_bytes: usize,
}

impl Default for LiveSection {
    fn default() -> Self {
        Self {
            address: None,
            camera_fps: 5.0,
            gain_range_rad: [0.0, 2.0],
            remote_control: false,
            queue_len: 4096,
            client_backlog: 1024,
            allowed_origins: Vec::new(),
            allowed_hosts: Vec::new(),
            max_clients: 8,
            max_message_bytes: 64 * 1024,
        }
    }
}

/// The mid-level controller's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AssistSection {
    /// The rule each step's terrain is decided by: `filter` (the default)
    /// or `paper` (Eq. 10's vote); docs/design.md §9. A recording whose
    /// profile names none was made under `paper`
    /// ([`crate::record::reader::with_legacy_defaults`]).
    pub decision: DecisionRule,
    /// `M_IS`, `M_LG`, `M_DS`, rad.
    pub gains: AssistGains,
    /// Rate θr is sampled into the spline at, Hz.
    pub reference_rate_hz: f64,
}

impl Default for AssistSection {
    fn default() -> Self {
        Self {
            decision: DecisionRule::default(),
            gains: AssistGains::default(),
            reference_rate_hz: 100.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Legs<T> {
    left: T,
    right: T,
}

/// A profile as written: hal's own sections, and the world plugins' tables
/// (every other top-level key, which the registry checks against the
/// tables its world plugins declare; [`world::WorldTable`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Document {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    description: Option<String>,
    #[serde(default)]
    run: RunSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    live: Option<LiveSection>,
    camera: toml::Table,
    classifier: toml::Table,
    imu: Legs<toml::Table>,
    motor: Legs<toml::Table>,
    #[serde(default)]
    assist: AssistSection,
    #[serde(default)]
    oscillator: OscillatorConfig,
    #[serde(default)]
    phase: PhaseConfig,
    #[serde(default)]
    vote: VoteConfig,
    #[serde(default)]
    pid: PidConfig,
    #[serde(default)]
    safety: SafetyConfig,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    faults: Vec<crate::plugin::fault::FaultSpec>,
    /// The world plugins' tables (`[world]`, `[replay]`, `[course]`).
    #[serde(flatten)]
    world_tables: BTreeMap<String, toml::Value>,
}

/// hal's own top-level keys of a profile; every other is a world plugin's
/// table.
pub const SECTIONS: [&str; 14] = [
    "description",
    "run",
    "live",
    "camera",
    "classifier",
    "imu",
    "motor",
    "assist",
    "oscillator",
    "phase",
    "vote",
    "pid",
    "safety",
    "faults",
];

/// The hal section that has a setting `key` (`run` for `seed`), for a
/// key written at the top level by mistake.
fn section_having(key: &str) -> Option<&'static str> {
    fn keys<T: Serialize>(value: T) -> toml::Table {
        toml::Table::try_from(value).unwrap_or_default()
    }
    let sections = [
        ("run", keys(RunSection::default())),
        ("live", keys(LiveSection::default())),
        ("assist", keys(AssistSection::default())),
        ("oscillator", keys(OscillatorConfig::default())),
        ("phase", keys(PhaseConfig::default())),
        ("vote", keys(VoteConfig::default())),
        ("pid", keys(PidConfig::default())),
        ("safety", keys(SafetyConfig::default())),
    ];
    sections
        .into_iter()
        .find(|(_, table)| table.contains_key(key))
        .map(|(name, _)| name)
}

/// One device: the plugin that drives it and its parameters (every key of
/// the section but `plugin`).
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceSection {
    /// The profile path of the section (`imu.left`).
    pub section: String,
    /// The device kind.
    pub kind: DeviceKind,
    /// The plugin's name.
    pub plugin: String,
    /// The library the plugin comes from (canonical path), for plugins not
    /// built in: named by path (`plugin = { path = "..." }`) or found by
    /// name on the registry's search path.
    pub library: Option<PathBuf>,
    /// Its parameters.
    pub params: toml::Table,
}

/// A loaded, validated profile.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Where it came from (a path, or `builtin:NAME`).
    pub origin: String,
    /// What the profile is for.
    pub description: Option<String>,
    /// Pacing and seed.
    pub run: RunSection,
    /// The world plugins' tables, by name, as written: the sim plugin's
    /// `[world]` (the simulated walk) and `[course]` (the path a real walk
    /// took, for `exohal eval`'s cost of transport), the replay plugin's
    /// `[replay]`. Each has passed its schema
    /// ([`world::WorldTable::schema`]) and its plugin's checks.
    pub world_tables: BTreeMap<String, toml::Table>,
    /// The live view, when the profile asks for one.
    pub live: Option<LiveSection>,
    /// The camera.
    pub camera: DeviceSection,
    /// The classifier.
    pub classifier: DeviceSection,
    /// IMUs, left then right.
    pub imu: [DeviceSection; 2],
    /// Motors, left then right.
    pub motor: [DeviceSection; 2],
    /// The controller.
    pub controller: ControllerConfig,
    /// Faults to inject (`[[faults]]`, and `exohal run --fault`).
    pub faults: Vec<crate::plugin::fault::FaultSpec>,
    /// The whole profile after overrides, with every default filled in
    /// (and every relative path as the devices open it).
    pub resolved: toml::Table,
    /// What was accepted but should be changed, for the user (a path found
    /// only from the working directory).
    pub warnings: Vec<String>,
}

/// Where a relative path written in a profile file is found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum PathChoice {
    /// As written: absolute, empty, a `builtin:` name, or the profile is in
    /// the working directory.
    AsWritten,
    /// In the profile's folder: this path.
    InFolder(PathBuf),
    /// Not in the profile's folder (that path), but from the working
    /// directory.
    FromWorkingDirectory(PathBuf),
    /// Nowhere: this path in the profile's folder, which errors name.
    Missing(PathBuf),
}

/// Where `value`, written in a profile file in `folder`, is found (see the
/// module's docs).
pub(crate) fn choose_path(folder: Option<&Path>, value: &str) -> PathChoice {
    let written = Path::new(value);
    let Some(folder) = folder.filter(|f| !f.as_os_str().is_empty()) else {
        return PathChoice::AsWritten;
    };
    if value.is_empty() || value.starts_with("builtin:") || written.is_absolute() {
        return PathChoice::AsWritten;
    }
    let in_folder = folder.join(written);
    if in_folder.exists() {
        PathChoice::InFolder(in_folder)
    } else if written.exists() {
        PathChoice::FromWorkingDirectory(in_folder)
    } else {
        PathChoice::Missing(in_folder)
    }
}

/// What was wrong with a profile, and where.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProfileError {
    /// The file (or `builtin:NAME`).
    pub origin: String,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// The key (`imu.left.noise_deg`), when known.
    pub key: Option<String>,
    /// What the key takes and what it held, for a value of the wrong type
    /// or out of range.
    pub mismatch: Option<Box<Mismatch>>,
    /// What was wrong (and what was expected, and found).
    pub message: String,
}

/// What a key takes, and what it held.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mismatch {
    /// What the key takes (`a number in [1, 100]`).
    pub expected: String,
    /// What it held (`250`).
    pub found: String,
}

impl fmt::Display for ProfileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.origin)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, " {key}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ProfileError {}

/// The names of the `shipped` profiles and of the `*.toml` files in `dir`.
pub fn available(dir: Option<&Path>, shipped: Shipped<'_>) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = shipped
        .iter()
        .map(|(n, _)| (n.to_string(), format!("builtin:{n}")))
        .collect();
    if let Some(entries) = dir.and_then(|d| std::fs::read_dir(d).ok()) {
        let mut files: Vec<_> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        for path in files {
            if let Some(name) = path.file_stem().and_then(|s| s.to_str()) {
                let origin = path.display().to_string();
                match out.iter_mut().find(|(n, _)| n == name) {
                    Some(entry) => entry.1 = origin,
                    None => out.push((name.to_string(), origin)),
                }
            }
        }
    }
    out
}

/// The largest profile read, bytes: the shipped ones are a few kB, and
/// `--profile /dev/zero` must end in an error, not in the kernel's OOM
/// killer.
pub const MAX_PROFILE_BYTES: u64 = 1 << 20;

/// The text of the profile file at `path` (named `origin` in errors):
/// at most [`MAX_PROFILE_BYTES`], UTF-8, an error naming the line and
/// column of the first byte that is not.
fn read_profile_text(path: &Path, origin: &str) -> Result<String, ProfileError> {
    use std::io::Read;
    let err = |line: Option<usize>, message: String| ProfileError {
        origin: origin.to_string(),
        line,
        key: None,
        mismatch: None,
        message,
    };
    let file = std::fs::File::open(path)
        .map_err(|e| err(None, format!("cannot read the profile: {e}")))?;
    let mut bytes = Vec::new();
    file.take(MAX_PROFILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(None, format!("cannot read the profile: {e}")))?;
    if bytes.len() as u64 > MAX_PROFILE_BYTES {
        return Err(err(
            None,
            format!("larger than {MAX_PROFILE_BYTES} bytes: not a profile"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = valid.iter().filter(|&&b| b == b'\n').count() + 1;
        let column = valid.len() - valid.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1) + 1;
        err(
            Some(line),
            format!(
                "column {column}: byte 0x{:02X} is not UTF-8 text (a profile is TOML, UTF-8)",
                e.as_bytes()[valid.len()]
            ),
        )
    })
}

/// Finds the text of profile `spec`: a path to a file, a name in `dir`, or a
/// `shipped` name. Returns (origin, text).
pub fn find(
    spec: &str,
    dir: Option<&Path>,
    shipped: Shipped<'_>,
) -> Result<(String, String), ProfileError> {
    let err = |message: String| ProfileError {
        origin: spec.to_string(),
        line: None,
        key: None,
        mismatch: None,
        message,
    };
    let as_path = Path::new(spec);
    if spec.ends_with(".toml") || spec.contains('/') {
        let text = read_profile_text(as_path, spec)?;
        return Ok((spec.to_string(), text));
    }
    if let Some(path) = dir
        .map(|d| d.join(format!("{spec}.toml")))
        .filter(|p| p.is_file())
    {
        let origin = path.display().to_string();
        let text = read_profile_text(&path, &origin)?;
        return Ok((origin, text));
    }
    match shipped.iter().find(|(n, _)| *n == spec) {
        Some((name, text)) => Ok((format!("builtin:{name}"), text.to_string())),
        None => {
            let names: Vec<String> = available(dir, shipped)
                .into_iter()
                .map(|(n, _)| n)
                .collect();
            Err(err(format!(
                "no such profile; known profiles: {}",
                names.join(", ")
            )))
        }
    }
}

/// The 1-based line of byte offset `at` in `text`.
fn line_at(text: &str, at: usize) -> usize {
    text[..at.min(text.len())]
        .bytes()
        .filter(|&b| b == b'\n')
        .count()
        + 1
}

/// Every key of `text` with where the TOML parser found it: the dotted key
/// (`imu.left.noise_deg`; array elements by index, `faults.0.kind`), the
/// span of the key's name and the span of its value, in bytes. As much of
/// the document as parses: a syntax error ends the walk there, not the list.
fn key_spans(text: &str) -> Vec<(String, std::ops::Range<usize>, std::ops::Range<usize>)> {
    use toml::de::{DeTable, DeValue};
    fn walk(
        table: &DeTable<'_>,
        prefix: &str,
        out: &mut Vec<(String, std::ops::Range<usize>, std::ops::Range<usize>)>,
    ) {
        for (key, value) in table {
            let dotted = if prefix.is_empty() {
                key.get_ref().to_string()
            } else {
                format!("{prefix}.{}", key.get_ref())
            };
            out.push((dotted.clone(), key.span(), value.span()));
            descend(value.get_ref(), &dotted, out);
        }
    }
    fn descend(
        value: &DeValue<'_>,
        dotted: &str,
        out: &mut Vec<(String, std::ops::Range<usize>, std::ops::Range<usize>)>,
    ) {
        match value {
            DeValue::Table(t) => walk(t, dotted, out),
            DeValue::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    let at = format!("{dotted}.{i}");
                    out.push((at.clone(), item.span(), item.span()));
                    descend(item.get_ref(), &at, out);
                }
            }
            _ => {}
        }
    }
    let (document, _errors) = DeTable::parse_recoverable(text);
    let mut out = Vec::new();
    walk(document.get_ref(), "", &mut out);
    out
}

/// The line that sets `key` (dotted: `imu.left.noise_deg`): where the TOML
/// parser found its name, whether under a `[section]` header, as a dotted
/// key or inside an inline table.
fn line_of_key(text: &str, key: &str) -> Option<usize> {
    key_spans(text)
        .into_iter()
        .find(|(dotted, _, _)| dotted == key)
        .map(|(_, name, _)| line_at(text, name.start))
}

/// The dotted key whose name or value holds byte `at` (the innermost one),
/// or the section whose header is on its line: what a parse or type error
/// at `at` is about.
fn key_at(text: &str, at: usize) -> Option<String> {
    let line = line_at(text, at);
    key_spans(text)
        .into_iter()
        .filter(|(_, name, value)| {
            (name.start <= at && at < value.end.max(name.end)) || line_at(text, name.start) == line
        })
        .max_by_key(|(dotted, name, _)| (line_at(text, name.start) == line, dotted.len()))
        .map(|(dotted, _, _)| dotted)
}

/// Why a `--set key=value` could not be applied.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum OverrideError {
    /// No `=` in it.
    #[error("--set {0:?}: expected key=value")]
    NoValue(String),
    /// An empty key or an empty part of a dotted key (`a..b`).
    #[error("--set {0:?}: expected a dotted key such as run.mode")]
    Key(String),
    /// A key that goes through a value as if it were a table
    /// (`run.mode.x` where `run.mode` is a string).
    #[error("{0} is a value, not a table")]
    NotATable(String),
    /// A value given for a whole table (`--set run=5`).
    #[error(
        "--set {spec:?}: {key} is a table of settings, not a value; set one of its keys, such as {key}.NAME=VALUE"
    )]
    IsATable {
        /// The override as given.
        spec: String,
        /// The table's dotted key.
        key: String,
    },
    /// A value with a line break: TOML would read what follows it as more
    /// keys, which an override must not set unseen.
    #[error("--set {0:?}: the value has a line break; give one value on one line")]
    LineBreak(String),
}

/// Applies `key=value` overrides (dotted keys; values parsed as TOML, a
/// bare word being a string) to `table`, as `--set` does to a profile.
///
/// A `--set SECTION.plugin=NAME` (or `SECTION.plugin.path=LIBRARY`) that
/// names another plugin than the section's starts the section afresh: its
/// other keys were the old plugin's parameters, which the new one does not
/// take (`--set classifier.plugin=candle` on the `sim` profile, whose stub
/// has a `model`). Those overrides go first, so `--set` keys given for the
/// new plugin stay whatever their order.
pub fn apply_overrides(table: &mut toml::Table, overrides: &[String]) -> Result<(), OverrideError> {
    for (spec, path, value) in in_order(table, overrides)? {
        set_path(table, &path, value).map_err(|e| match e {
            OverrideError::IsATable { key, .. } => OverrideError::IsATable {
                spec: spec.clone(),
                key,
            },
            e => e,
        })?;
    }
    Ok(())
}

/// One override: the spec as given, its dotted key, its value.
type Override<'a> = (&'a String, Vec<String>, toml::Value);

/// Parses `overrides` and puts the ones that set a section's `plugin` first,
/// clearing the section where they name another plugin than it has (see
/// [`apply_overrides`]); the rest follow in the order given.
fn in_order<'a>(
    table: &mut toml::Table,
    overrides: &'a [String],
) -> Result<Vec<Override<'a>>, OverrideError> {
    let parsed: Vec<Override<'a>> = overrides
        .iter()
        .map(|spec| parse_override(spec).map(|(path, value)| (spec, path, value)))
        .collect::<Result<_, _>>()?;
    let (plugins, rest): (Vec<_>, Vec<_>) = parsed
        .into_iter()
        .partition(|(_, path, value)| value.is_str() && plugin_section(path).is_some());
    for (_, path, value) in &plugins {
        let Some(section) = plugin_section(path) else {
            continue;
        };
        let mut at = Some(&mut *table);
        for part in section {
            at = at
                .and_then(|t| t.get_mut(part))
                .and_then(toml::Value::as_table_mut);
        }
        let Some(device) = at else { continue };
        let Some(old) = device.get("plugin") else {
            continue;
        };
        let same = if path.len() == section.len() + 1 {
            old == value
        } else {
            old.get("path") == Some(value)
        };
        if !same {
            device.clear();
        }
    }
    Ok(plugins.into_iter().chain(rest).collect())
}

/// The section whose plugin a dotted key names: `SECTION.plugin` or
/// `SECTION.plugin.path`.
fn plugin_section(path: &[String]) -> Option<&[String]> {
    match path {
        [section @ .., plugin] if !section.is_empty() && plugin == "plugin" => Some(section),
        [section @ .., plugin, library]
            if !section.is_empty() && plugin == "plugin" && library == "path" =>
        {
            Some(section)
        }
        _ => None,
    }
}

/// Splits `key=value` and parses the value as TOML (a bare word is a string).
fn parse_override(spec: &str) -> Result<(Vec<String>, toml::Value), OverrideError> {
    let (key, value) = spec
        .split_once('=')
        .ok_or_else(|| OverrideError::NoValue(spec.to_string()))?;
    let key = key.trim();
    let path: Vec<String> = key.split('.').map(|s| s.trim().to_string()).collect();
    if key.is_empty() || path.iter().any(|p| p.is_empty()) {
        return Err(OverrideError::Key(spec.to_string()));
    }
    let value = value.trim();
    if value.contains(['\n', '\r']) {
        return Err(OverrideError::LineBreak(spec.to_string()));
    }
    let parsed = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    Ok((path, parsed))
}

fn set_path(
    table: &mut toml::Table,
    path: &[String],
    value: toml::Value,
) -> Result<(), OverrideError> {
    let (last, parents) = path
        .split_last()
        .ok_or_else(|| OverrideError::Key(String::new()))?;
    let mut at = table;
    for (i, part) in parents.iter().enumerate() {
        let entry = at
            .entry(part.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        // `plugin` is a name or a table: `--set camera.plugin.path=...`
        // turns a named plugin into one from a library.
        if part == "plugin" && entry.is_str() {
            *entry = toml::Value::Table(toml::Table::new());
        }
        at = entry
            .as_table_mut()
            .ok_or_else(|| OverrideError::NotATable(path[..=i].join(".")))?;
    }
    if at.get(last).is_some_and(toml::Value::is_table) && !value.is_table() {
        return Err(OverrideError::IsATable {
            spec: String::new(),
            key: path.join("."),
        });
    }
    at.insert(last.clone(), value);
    Ok(())
}

/// A profile read and checked on its own: the TOML, the overrides, the run
/// and the controller settings, with its device sections as written. It
/// loads nothing and knows no plugin: the registry resolves its device
/// sections into a [`Profile`] (`Registry::resolve_profile`, in
/// `crate::profile::resolve`).
#[derive(Clone, Debug)]
pub struct ProfileDocument {
    origin: String,
    text: String,
    folder: Option<PathBuf>,
    overridden: Vec<(String, String)>,
    doc: Document,
    controller: ControllerConfig,
}

impl ProfileDocument {
    /// Finds profile `spec` ([`find`]) and parses it with `overrides`
    /// (`key=value`); relative paths in a profile file are taken from its
    /// folder.
    pub fn read(
        spec: &str,
        overrides: &[String],
        dir: Option<&Path>,
        shipped: Shipped<'_>,
    ) -> Result<Self, ProfileError> {
        let (origin, text) = find(spec, dir, shipped)?;
        let folder = (!origin.starts_with("builtin:"))
            .then(|| Path::new(&origin).parent())
            .flatten()
            .map(Path::to_path_buf);
        Self::parse(&origin, &text, overrides, folder.as_deref())
    }

    /// Parses profile `text` from `origin` with `overrides`. Relative paths
    /// written in it are taken from `folder` (none: from the working
    /// directory, as for a shipped profile or one a recording holds).
    pub fn parse(
        origin: &str,
        text: &str,
        overrides: &[String],
        folder: Option<&Path>,
    ) -> Result<Self, ProfileError> {
        let error = |line: Option<usize>, key: Option<String>, message: String| ProfileError {
            origin: origin.to_string(),
            line,
            key,
            mismatch: None,
            message,
        };
        // The file on its own, so every error in it gets its line and key.
        let located = |e: toml::de::Error| {
            let line = e.span().map(|s| line_at(text, s.start));
            let key = e
                .span()
                .and_then(|s| key_at(text, s.start))
                .filter(|k| !k.is_empty());
            error(line, key, e.message().trim().to_string())
        };
        let mut table: toml::Table = text.parse().map_err(located)?;
        toml::from_str::<Document>(text).map_err(located)?;
        let mut overridden: Vec<(String, String)> = Vec::new();
        let ordered =
            in_order(&mut table, overrides).map_err(|e| error(None, None, e.to_string()))?;
        for (spec, path, value) in ordered {
            set_path(&mut table, &path, value)
                .map_err(|m| error(None, Some(path.join(".")), format!("--set {spec}: {m}")))?;
            overridden.push((path.join("."), spec.clone()));
        }
        let doc: Document = table.clone().try_into().map_err(|e: toml::de::Error| {
            let sets: Vec<&str> = overridden.iter().map(|(_, s)| s.as_str()).collect();
            error(
                None,
                None,
                format!(
                    "{} (after --set {})",
                    e.message().trim(),
                    sets.join(" --set ")
                ),
            )
        })?;
        let mut parsed = Self {
            origin: origin.to_string(),
            text: text.to_string(),
            folder: folder.map(Path::to_path_buf),
            overridden,
            controller: ControllerConfig {
                mode: doc.run.mode,
                decision: doc.assist.decision,
                oscillator: doc.oscillator,
                phase: doc.phase,
                vote: doc.vote,
                gains: doc.assist.gains,
                reference_rate_hz: doc.assist.reference_rate_hz,
                pid: doc.pid,
                safety: doc.safety,
            },
            doc,
        };
        // Every key that is not hal's is a world plugin's table (which the
        // registry checks); a value that is no table is a slip.
        if let Some((key, value)) = parsed.doc.world_tables.iter().find(|(_, v)| !v.is_table()) {
            let mut error = parsed.expected_error(
                key,
                &format!(
                    "one of hal's sections {}, or a world plugin's table",
                    SECTIONS.join(", ")
                ),
                &format!(
                    "{} at the top level",
                    crate::plugin::params::describe_value(value)
                ),
            );
            if let Some(section) = section_having(key) {
                error
                    .message
                    .push_str(&format!("; {section}.{key} is a setting"));
            }
            return Err(error);
        }
        parsed
            .controller
            .validate()
            .map_err(|ConfigError { key, expected, got }| {
                parsed.expected_error(&key, &expected, &got)
            })?;
        parsed.controller.mode = parsed.doc.run.mode;
        let run = &parsed.doc.run;
        // Every number of [run] and [live] with its range, checked alike.
        let mut ranges = vec![
            ("run.rate_hz", run.rate_hz, 1.0, 10_000.0),
            (
                "run.classifier_latency_ms",
                run.classifier_latency_ms,
                0.0,
                10_000.0,
            ),
            (
                "run.duration_s",
                run.duration_s.unwrap_or(1.0),
                0.001,
                86_400.0,
            ),
            ("run.spin_us", run.spin_us as f64, 0.0, 100_000.0),
            ("run.fifo_priority", f64::from(run.fifo_priority), 0.0, 99.0),
        ];
        if let Some(live) = &parsed.doc.live {
            if let Some(address) = &live.address
                && address.parse::<std::net::SocketAddr>().is_err()
            {
                return Err(parsed.expected_error(
                    "live.address",
                    "an IP address and a port, such as 127.0.0.1:8765",
                    &format!("{address:?}"),
                ));
            }
            let [low, high] = live.gain_range_rad;
            let max_gain = exohal_core::assist::MAX_GAIN_RAD;
            ranges.extend([
                ("live.camera_fps", live.camera_fps, 0.0, 1000.0),
                ("live.gain_range_rad", low, 0.0, max_gain),
                ("live.gain_range_rad", high, low.max(0.0), max_gain),
                ("live.queue_len", live.queue_len as f64, 1.0, 1_000_000.0),
                (
                    "live.client_backlog",
                    live.client_backlog as f64,
                    16.0,
                    1_000_000.0,
                ),
                ("live.max_clients", live.max_clients as f64, 1.0, 256.0),
                (
                    "live.max_message_bytes",
                    live.max_message_bytes as f64,
                    1024.0,
                    16.0 * 1024.0 * 1024.0,
                ),
            ]);
        }
        for (key, value, lo, hi) in ranges {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(parsed.expected_error(
                    key,
                    &format!("a number in [{lo}, {hi}]"),
                    &value.to_string(),
                ));
            }
        }
        Ok(parsed)
    }

    /// Where it came from (a path, or `builtin:NAME`).
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// The folder relative paths written in it are taken from.
    pub fn folder(&self) -> Option<&Path> {
        self.folder.as_deref()
    }

    /// The device sections as written (with `plugin`): camera,
    /// classifier, IMUs left and right, motors left and right.
    pub fn device_sections(&self) -> [(&'static str, DeviceKind, &toml::Table); 6] {
        let d = &self.doc;
        [
            ("camera", DeviceKind::Camera, &d.camera),
            ("classifier", DeviceKind::Classifier, &d.classifier),
            ("imu.left", DeviceKind::Imu, &d.imu.left),
            ("imu.right", DeviceKind::Imu, &d.imu.right),
            ("motor.left", DeviceKind::Motor, &d.motor.left),
            ("motor.right", DeviceKind::Motor, &d.motor.right),
        ]
    }

    /// The `--set` that gave `key` (or a table above or below it), if one
    /// did.
    pub fn set_by(&self, key: &str) -> Option<&str> {
        self.overridden
            .iter()
            .rev()
            .find(|(k, _)| {
                k == key || key.starts_with(&format!("{k}.")) || k.starts_with(&format!("{key}."))
            })
            .map(|(_, spec)| spec.as_str())
    }

    /// The line that sets `key` in the file (none when a `--set` gave it).
    pub fn line_of(&self, key: &str) -> Option<usize> {
        match self.set_by(key) {
            Some(_) => None,
            None => line_of_key(&self.text, key),
        }
    }

    /// An error about `key`, at its line, or naming the `--set` that gave
    /// it.
    pub fn error(&self, key: &str, message: &str) -> ProfileError {
        let note = self
            .set_by(key)
            .map(|spec| format!(" (set by --set {spec})"))
            .unwrap_or_default();
        ProfileError {
            origin: self.origin.clone(),
            line: self.line_of(key),
            key: (!key.is_empty()).then(|| key.to_string()),
            mismatch: None,
            message: format!("{message}{note}"),
        }
    }

    /// `key` expected `expected` and found `found`.
    pub fn expected_error(&self, key: &str, expected: &str, found: &str) -> ProfileError {
        ProfileError {
            mismatch: Some(Box::new(Mismatch {
                expected: expected.to_string(),
                found: found.to_string(),
            })),
            ..self.error(key, &format!("expected {expected}, found {found}"))
        }
    }

    /// A plugin's parameter error in device section `section`, at the
    /// parameter's line (the section's, for the section as a whole).
    pub fn param_error(&self, section: &str, e: &ParamError) -> ProfileError {
        let key = match (section.is_empty(), e.key.is_empty()) {
            (true, _) => e.key.clone(),
            (false, true) => section.to_string(),
            (false, false) => format!("{section}.{}", e.key),
        };
        // An element of an array or a key of a table that is not on a line
        // of its own: the nearest key above it that is.
        let mut at = key.as_str();
        let mut error = self.expected_error(&key, &e.expected, &e.found);
        while error.line.is_none() && self.set_by(&key).is_none() {
            match at.rsplit_once('.') {
                Some((up, _)) => {
                    at = up;
                    error.line = self.line_of(at);
                }
                None => break,
            }
        }
        error
    }

    /// The profile with its device sections resolved (by the registry):
    /// `fill` gives a section's parameters with every default, for the
    /// resolved table a recording keeps.
    pub fn to_profile(
        &self,
        sections: [DeviceSection; 6],
        fill: impl Fn(&DeviceSection) -> toml::Table,
        warnings: Vec<String>,
    ) -> Profile {
        let [
            camera,
            classifier,
            imu_left,
            imu_right,
            motor_left,
            motor_right,
        ] = sections;
        let mut resolved_doc = self.doc.clone();
        resolved_doc.camera = fill(&camera);
        resolved_doc.classifier = fill(&classifier);
        resolved_doc.imu = Legs {
            left: fill(&imu_left),
            right: fill(&imu_right),
        };
        resolved_doc.motor = Legs {
            left: fill(&motor_left),
            right: fill(&motor_right),
        };
        let resolved = toml::Table::try_from(&resolved_doc).unwrap_or_default();
        let doc = self.doc.clone();
        Profile {
            origin: self.origin.clone(),
            description: doc.description,
            run: doc.run,
            world_tables: doc
                .world_tables
                .into_iter()
                .filter_map(|(name, value)| match value {
                    toml::Value::Table(t) => Some((name, t)),
                    // Refused when the document was parsed.
                    _ => None,
                })
                .collect(),
            live: doc.live,
            camera,
            classifier,
            imu: [imu_left, imu_right],
            motor: [motor_left, motor_right],
            controller: self.controller,
            faults: doc.faults,
            resolved,
            warnings,
        }
    }
}

impl Profile {
    /// The world plugin's table `name` (`world`, `replay`), if the profile
    /// has it.
    pub fn world_table(&self, name: &str) -> Option<&toml::Table> {
        self.world_tables.get(name)
    }

    /// The device section a fault target names (none for the recorder).
    pub fn section_of(&self, target: crate::plugin::fault::FaultTarget) -> Option<&DeviceSection> {
        use crate::plugin::fault::FaultTarget;
        match target {
            FaultTarget::Camera => Some(&self.camera),
            FaultTarget::Classifier => Some(&self.classifier),
            FaultTarget::Imu(leg) => Some(&self.imu[leg.index()]),
            FaultTarget::Motor(leg) => Some(&self.motor[leg.index()]),
            FaultTarget::Recorder => None,
        }
    }

    /// The faults of `section`, as its plugin receives them.
    pub fn injections_for(&self, section: &str) -> Vec<crate::plugin::fault::Injection> {
        self.faults
            .iter()
            .filter(|f| f.target.path() == section)
            .map(|f| crate::plugin::fault::Injection {
                kind: f.kind.clone(),
                at_ns: f.at_ns(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hal_s_sections_are_the_document_s_and_every_other_table_a_world_s() {
        // Every name of SECTIONS, given, is read by hal (none lands among
        // the world tables), and the document has no section SECTIONS
        // lacks: what serializes is SECTIONS and the world tables.
        let device = "plugin = \"sim\"";
        let text = format!(
            "description = \"x\"\nfaults = []\n[run]\n[live]\n[camera]\n{device}\n[classifier]\n{device}\n\
             [imu.left]\n{device}\n[imu.right]\n{device}\n[motor.left]\n{device}\n[motor.right]\n{device}\n\
             [assist]\n[oscillator]\n[phase]\n[vote]\n[pid]\n[safety]\n[treadmill]\nlength_m = 3\n"
        );
        let doc = ProfileDocument::parse("all.toml", &text, &[], None).unwrap();
        let worlds: Vec<&String> = doc.doc.world_tables.keys().collect();
        assert_eq!(worlds, ["treadmill"]);
        let given: toml::Table = text.parse().unwrap();
        for name in SECTIONS {
            assert!(given.contains_key(name), "the text gives {name}");
        }
        let written = toml::Table::try_from(&doc.doc).unwrap();
        for key in written.keys() {
            assert!(
                SECTIONS.contains(&key.as_str()) || key == "treadmill",
                "{key} is a section SECTIONS lacks"
            );
        }
        // A top-level key that is no table is a slip, at its line.
        let e = ProfileDocument::parse("all.toml", &format!("rate = 3\n{text}"), &[], None)
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("rate"));
        assert_eq!(e.line, Some(1));
    }

    #[test]
    fn keys_are_found_under_headers_dotted_and_inline() {
        let text = "[run]\nmode = \"x\"\n\n[imu.left]\nplugin = \"sim\"\nnoise_deg = 1\n[assist]\ngains = { IS = 1.4, LG = 1 }\nsafety.ramp_time_ms = 3\n";
        assert_eq!(line_of_key(text, "run.mode"), Some(2));
        assert_eq!(line_of_key(text, "imu.left.noise_deg"), Some(6));
        assert_eq!(line_of_key(text, "imu.left"), Some(4));
        assert_eq!(line_of_key(text, "assist.gains.LG"), Some(8));
        assert_eq!(line_of_key(text, "assist.safety.ramp_time_ms"), Some(9));
        assert_eq!(line_of_key(text, "run.rate_hz"), None);
        // What an error at a byte is about: the innermost key there.
        let at = |needle: &str| text.find(needle).unwrap();
        assert_eq!(
            key_at(text, at("1\n[assist]")).as_deref(),
            Some("imu.left.noise_deg")
        );
        assert_eq!(
            key_at(text, at("LG = 1")).as_deref(),
            Some("assist.gains.LG")
        );
        let faults = "[[faults]]\ndevice = \"camera\"\nkind = \"stall\"\n";
        assert_eq!(line_of_key(faults, "faults.0.kind"), Some(3));
    }

    #[test]
    fn paths_in_a_profile_file_are_taken_from_its_folder_first() {
        let root = std::env::temp_dir().join(format!("exohal-paths-{}", std::process::id()));
        let folder = root.join("profiles");
        std::fs::create_dir_all(&folder).unwrap();
        std::fs::write(folder.join("here.bin"), b"x").unwrap();
        let in_folder = |v: &str| folder.join(v);
        assert_eq!(
            choose_path(Some(&folder), "here.bin"),
            PathChoice::InFolder(in_folder("here.bin"))
        );
        // Not in the folder, but from the working directory (the crate's
        // root while tests run): an older profile's path.
        assert_eq!(
            choose_path(Some(&folder), "Cargo.toml"),
            PathChoice::FromWorkingDirectory(in_folder("Cargo.toml"))
        );
        assert_eq!(
            choose_path(Some(&folder), "nowhere.bin"),
            PathChoice::Missing(in_folder("nowhere.bin"))
        );
        for as_written in ["", "builtin:sim-terrain", "/abs/olute.bin"] {
            assert_eq!(
                choose_path(Some(&folder), as_written),
                PathChoice::AsWritten,
                "{as_written:?}"
            );
        }
        // Shipped and recorded profiles, and one in the working directory.
        assert_eq!(choose_path(None, "here.bin"), PathChoice::AsWritten);
        assert_eq!(
            choose_path(Some(Path::new("")), "here.bin"),
            PathChoice::AsWritten
        );
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn overrides_parse_as_toml_or_string() {
        assert_eq!(
            parse_override("run.rate_hz=1000").unwrap(),
            (
                vec!["run".into(), "rate_hz".into()],
                toml::Value::Integer(1000)
            )
        );
        assert_eq!(
            parse_override("run.mode = vision-off").unwrap().1,
            toml::Value::String("vision-off".into())
        );
        assert_eq!(
            parse_override("no-equals"),
            Err(OverrideError::NoValue("no-equals".into()))
        );
        assert_eq!(
            parse_override("a..b=1"),
            Err(OverrideError::Key("a..b=1".into()))
        );
        let mut table: toml::Table = "[run]\nmode = \"vision-on\"".parse().unwrap();
        assert_eq!(
            apply_overrides(&mut table, &["run.mode.x=1".into()]),
            Err(OverrideError::NotATable("run.mode".into()))
        );
        // A value for a whole table is refused, naming the table; a table
        // for it is taken.
        let e = apply_overrides(&mut table, &["run=5".into()]).unwrap_err();
        assert_eq!(
            e,
            OverrideError::IsATable {
                spec: "run=5".into(),
                key: "run".into()
            }
        );
        assert!(e.to_string().contains("run is a table of settings"), "{e}");
        apply_overrides(&mut table, &["run={ mode = \"exo-off\" }".into()]).unwrap();
        // A line break would have set what follows it unseen.
        assert_eq!(
            parse_override("run.rate_hz=100\nsafety.imu_timeout_ms=10000"),
            Err(OverrideError::LineBreak(
                "run.rate_hz=100\nsafety.imu_timeout_ms=10000".into()
            ))
        );
    }

    #[test]
    fn a_profile_read_with_another_plugin_set_has_none_of_the_old_plugins_keys() {
        let text = "[run]\nmode = \"vision-on\"\n\n[camera]\nplugin = \"sim\"\n\n[classifier]\nplugin = \"stub\"\nmodel = \"correlated\"\n\n[imu.left]\nplugin = \"sim\"\n\n[imu.right]\nplugin = \"sim\"\n\n[motor.left]\nplugin = \"sim\"\n\n[motor.right]\nplugin = \"sim\"\n";
        let sets = [
            "classifier.plugin=candle".to_string(),
            "classifier.weights=w.pth".into(),
        ];
        let doc = ProfileDocument::parse("sim", text, &sets, None).unwrap();
        let (_, _, classifier) = doc
            .device_sections()
            .into_iter()
            .find(|(name, ..)| *name == "classifier")
            .unwrap();
        assert_eq!(
            classifier.get("plugin").and_then(|v| v.as_str()),
            Some("candle")
        );
        assert_eq!(
            classifier.get("weights").and_then(|v| v.as_str()),
            Some("w.pth")
        );
        assert!(classifier.get("model").is_none(), "{classifier:?}");
        assert_eq!(
            doc.set_by("classifier.plugin"),
            Some("classifier.plugin=candle")
        );
    }

    #[test]
    fn setting_another_plugin_starts_its_section_afresh_whatever_the_order() {
        let profile = "[classifier]\nplugin = \"stub\"\nmodel = \"correlated\"\n\
                       [camera]\nplugin = \"sim\"\nfps = 30";
        let mut table: toml::Table = profile.parse().unwrap();
        // The new plugin's own key given before the plugin stays set; the
        // stub's `model` goes.
        apply_overrides(
            &mut table,
            &[
                "classifier.weights=w.safetensors".into(),
                "classifier.plugin=candle".into(),
            ],
        )
        .unwrap();
        let classifier = table["classifier"].as_table().unwrap();
        assert_eq!(
            classifier.get("plugin").and_then(|v| v.as_str()),
            Some("candle")
        );
        assert_eq!(
            classifier.get("weights").and_then(|v| v.as_str()),
            Some("w.safetensors")
        );
        assert!(classifier.get("model").is_none(), "{classifier:?}");
        // Naming the plugin a section already has keeps its keys.
        apply_overrides(&mut table, &["camera.plugin=sim".into()]).unwrap();
        assert_eq!(
            table["camera"].get("fps").and_then(|v| v.as_integer()),
            Some(30)
        );
        // A library swapped in is another plugin too.
        apply_overrides(&mut table, &["camera.plugin.path=libcam.so".into()]).unwrap();
        assert!(
            table["camera"].get("fps").is_none(),
            "{:?}",
            table["camera"]
        );
        assert_eq!(
            table["camera"]["plugin"]
                .get("path")
                .and_then(|v| v.as_str()),
            Some("libcam.so")
        );
    }

    #[test]
    fn a_profile_that_is_no_text_is_refused_naming_the_line_or_the_size() {
        let dir = std::env::temp_dir().join(format!("exohal-profile-bytes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let latin1 = dir.join("latin1.toml");
        std::fs::write(&latin1, b"[run]\nmode = \"vision-on\"\n# caf\xe9\n").unwrap();
        let e = find(latin1.to_str().unwrap(), None, &[]).unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert!(
            e.to_string().contains("column 6: byte 0xE9 is not UTF-8"),
            "{e}"
        );
        // /dev/zero (endless) and a file past the cap end in an error.
        let e = find("/dev/zero", None, &[]).unwrap_err();
        assert!(e.to_string().contains("not a profile"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
