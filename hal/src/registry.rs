//! The plugin registry: named factories per device kind.
//!
//! A plugin is a value implementing [`Plugin`]; the binary registers the
//! built-in ones at start-up ([`Registry::register`]). A profile's device
//! section names a plugin (`plugin = "sim"`) and carries its parameters,
//! which the plugin deserializes into its own typed configuration: unknown
//! keys and wrong types are errors, before any device opens
//! ([`Plugin::validate`]).

use crate::clock::RunClock;
use crate::dynamic::{self, DynamicPlugin, LoadError};
use crate::profile::DeviceSection;
use exohal_core::{Camera, Classifier, DeviceError, ErrorKind, Imu, Leg, Motor};
use std::any::Any;
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The kinds of device a plugin can provide.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DeviceKind {
    /// A camera.
    Camera,
    /// A terrain classifier.
    Classifier,
    /// A thigh IMU.
    Imu,
    /// An actuator.
    Motor,
}

impl DeviceKind {
    /// Every kind.
    pub const ALL: [DeviceKind; 4] = [
        DeviceKind::Camera,
        DeviceKind::Classifier,
        DeviceKind::Imu,
        DeviceKind::Motor,
    ];

    /// Lowercase name, as in profiles.
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Camera => "camera",
            DeviceKind::Classifier => "classifier",
            DeviceKind::Imu => "imu",
            DeviceKind::Motor => "motor",
        }
    }
}

impl fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a plugin says about itself.
#[derive(Clone, Debug)]
pub struct PluginInfo {
    /// The name profiles use.
    pub name: &'static str,
    /// Its version.
    pub version: &'static str,
    /// One line on what it is.
    pub summary: &'static str,
    /// The kinds it provides.
    pub kinds: &'static [DeviceKind],
}

/// Everything a factory gets besides its parameters.
#[derive(Clone)]
pub struct BuildContext {
    /// The profile section being built (`imu.left`), for messages.
    pub section: String,
    /// The leg, for IMUs and motors.
    pub leg: Option<Leg>,
    /// The run's seed.
    pub seed: u64,
    /// The simulated world of the run, if the profile has one; plugins that
    /// need it downcast it to their own type.
    pub world: Option<Arc<dyn Any + Send + Sync>>,
    /// Whether anything downstream reads a frame's pixels (a camera may skip
    /// producing them when not).
    pub pixels_needed: bool,
    /// The run's clock: drivers of real devices stamp samples with it.
    pub clock: RunClock,
    /// The simulated body, when the profile has one: what wire-level
    /// emulators of sensors move along.
    pub body: Option<Arc<dyn BodyMotion>>,
    /// What the devices of one run share (an emulated CAN bus both motors
    /// are on), by name.
    pub shared: SharedResources,
    /// Faults to inject into this device (only kinds the plugin listed in
    /// [`Plugin::injectable_faults`] for these parameters).
    pub faults: Vec<crate::inject::Injection>,
}

/// Values the devices of one run share, by name; each run has its own.
#[derive(Clone, Default)]
pub struct SharedResources(Arc<Mutex<HashMap<String, Arc<dyn Any + Send + Sync>>>>);

impl SharedResources {
    /// The value under `key`, made by `make` if there is none yet; `None`
    /// if `key` holds a value of another type.
    pub fn get_or_insert_with<T: Any + Send + Sync>(
        &self,
        key: &str,
        make: impl FnOnce() -> T,
    ) -> Option<Arc<T>> {
        let mut map = self.0.lock().unwrap_or_else(|p| p.into_inner());
        map.entry(key.to_string())
            .or_insert_with(|| Arc::new(make()))
            .clone()
            .downcast::<T>()
            .ok()
    }
}

/// The motion of the simulated body, for emulators of real sensors: the
/// thigh's sagittal hip angle as it is now.
pub trait BodyMotion: Send + Sync {
    /// Hip flexion angle (rad, flexion positive) and its velocity (rad/s) of
    /// `leg` now.
    fn hip(&self, leg: Leg) -> (f64, f64);

    /// The body's time now, ns of run time, when it keeps its own (a
    /// simulated world in virtual time does).
    fn t_ns(&self) -> Option<u64> {
        None
    }
}

/// A backend: factories for the device kinds it provides. Each factory
/// receives the section's parameters without the `plugin` key.
pub trait Plugin: Send + Sync {
    /// Name, version, kinds.
    fn info(&self) -> PluginInfo;

    /// The parameters of `kind` with their defaults, as a TOML table (what
    /// `exohal plugins list` shows).
    fn parameters(&self, kind: DeviceKind) -> toml::Table;

    /// Checks `params` for `kind` without opening anything.
    fn validate(&self, kind: DeviceKind, params: &toml::Table) -> Result<(), String>;

    /// The parameters of `kind` that name a file or a folder. In a profile
    /// file, a relative path there is taken from the profile's folder (the
    /// host rewrites it before [`Plugin::validate`] sees it); from `--set`,
    /// from the working directory.
    fn path_parameters(&self, kind: DeviceKind) -> &'static [&'static str] {
        let _ = kind;
        &[]
    }

    /// Warnings about valid `params` of `kind` written in a way that is on
    /// its way out (an old spelling still read), each as the parameter's key
    /// in the section (`emulator.faults`) and what to write instead: the
    /// host shows them, with file and line, among the profile's warnings.
    fn warnings(&self, kind: DeviceKind, params: &toml::Table) -> Vec<(String, String)> {
        let _ = (kind, params);
        Vec::new()
    }

    /// For a classifier: whether it reads a frame's pixels (a stub that reads
    /// only the truth does not, and the camera may then skip rendering).
    fn reads_pixels(&self) -> bool {
        true
    }

    /// The fault kinds ([`crate::inject`]) this plugin injects into a
    /// device of `kind` built from `params`, for `exohal run --fault`: a
    /// wire-level emulator names those it can produce on the wire. Camera and
    /// classifier faults need nothing from the plugin.
    fn injectable_faults(&self, kind: DeviceKind, params: &toml::Table) -> &'static [&'static str] {
        let _ = (kind, params);
        &[]
    }

    /// Whether its devices are real hardware (or wire-level emulators of
    /// it), which only the real-time runner can drive.
    fn is_hardware(&self) -> bool {
        false
    }

    /// A camera.
    fn camera(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Camera + Send>, DeviceError> {
        Err(unsupported(self.info().name, DeviceKind::Camera, ctx))
    }
    /// A classifier.
    fn classifier(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        Err(unsupported(self.info().name, DeviceKind::Classifier, ctx))
    }
    /// An IMU.
    fn imu(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Imu + Send>, DeviceError> {
        Err(unsupported(self.info().name, DeviceKind::Imu, ctx))
    }
    /// A motor.
    fn motor(
        &self,
        _params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Motor + Send>, DeviceError> {
        Err(unsupported(self.info().name, DeviceKind::Motor, ctx))
    }
}

fn unsupported(name: &str, kind: DeviceKind, ctx: &BuildContext) -> DeviceError {
    DeviceError::new(
        ErrorKind::Unsupported,
        format!("[{}]: plugin {name:?} provides no {kind}", ctx.section),
    )
}

/// Deserializes a plugin's parameters into its typed configuration; the
/// error names the offending key as serde reports it.
pub fn parse_params<T: serde::de::DeserializeOwned>(params: &toml::Table) -> Result<T, String> {
    params
        .clone()
        .try_into::<T>()
        .map_err(|e| e.message().trim().to_string())
}

/// Serializes a default configuration into the parameter table.
pub fn default_params<T: serde::Serialize>(value: &T) -> toml::Table {
    toml::Table::try_from(value).unwrap_or_default()
}

/// The plugins known to this process: the built-in ones, and the libraries
/// loaded so far (each once, by canonical path), with the search path that
/// finds a library by plugin name.
#[derive(Default)]
pub struct Registry {
    plugins: Vec<Arc<dyn Plugin>>,
    worlds: Vec<Arc<dyn crate::session::WorldPlugin>>,
    search_path: Vec<PathBuf>,
    libraries: Mutex<Vec<(PathBuf, Arc<DynamicPlugin>)>>,
    no_libraries: bool,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `plugin`; a later plugin with the same name replaces the earlier.
    pub fn register(&mut self, plugin: Box<dyn Plugin>) {
        let name = plugin.info().name;
        self.plugins.retain(|p| p.info().name != name);
        self.plugins.push(Arc::from(plugin));
    }

    /// Adds a maker of worlds (a simulated walk, a recording played back):
    /// what a run whose profile it serves runs in.
    pub fn register_world(&mut self, world: Box<dyn crate::session::WorldPlugin>) {
        self.worlds.push(Arc::from(world));
    }

    /// The makers of worlds, in the order they were registered.
    pub fn worlds(&self) -> &[Arc<dyn crate::session::WorldPlugin>] {
        &self.worlds
    }

    /// The built-in plugin called `name`.
    pub fn get(&self, name: &str) -> Option<Arc<dyn Plugin>> {
        self.plugins.iter().find(|p| p.info().name == name).cloned()
    }

    /// The plugin a profile section names: its library when it has one
    /// (named by path, or found by name on the search path when loading the
    /// profile), else the built-in plugin.
    pub fn for_section(&self, section: &DeviceSection) -> Option<Arc<dyn Plugin>> {
        let libraries = self.libraries.lock().unwrap_or_else(|p| p.into_inner());
        match &section.library {
            Some(path) => libraries
                .iter()
                .find(|(p, _)| p == path)
                .map(|(_, l)| l.clone() as Arc<dyn Plugin>),
            None => self.get(&section.plugin),
        }
    }

    /// The plugin `spec` names on a command line: a built-in name, a
    /// library path (with a `/` or ending in the platform's library suffix),
    /// or a name found on the search path.
    pub fn resolve(&self, spec: &str) -> Result<Arc<dyn Plugin>, String> {
        if let Some(p) = self.get(spec) {
            return Ok(p);
        }
        if spec.contains('/') || spec.ends_with(std::env::consts::DLL_SUFFIX) {
            return self
                .load_library(Path::new(spec))
                .map(|(_, p)| p as Arc<dyn Plugin>)
                .map_err(|e| e.to_string());
        }
        match self.load_by_name(spec) {
            Ok(Some((_, p))) => Ok(p),
            Ok(None) => Err(format!(
                "no plugin {spec:?}: not built in, and none of {} exists",
                self.candidates(spec)
                    .iter()
                    .map(|c| c.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
            Err(e) => Err(e.to_string()),
        }
    }

    /// Every built-in plugin, in registration order.
    pub fn plugins(&self) -> impl Iterator<Item = &dyn Plugin> {
        self.plugins.iter().map(|p| p.as_ref())
    }

    /// The names of the built-in plugins that provide `kind`.
    pub fn names_for(&self, kind: DeviceKind) -> Vec<&'static str> {
        self.plugins()
            .filter(|p| p.info().kinds.contains(&kind))
            .map(|p| p.info().name)
            .collect()
    }

    /// Sets the directories searched for a plugin named in a profile that
    /// is not built in, in order.
    pub fn set_search_path(&mut self, dirs: Vec<PathBuf>) {
        self.search_path = dirs;
    }

    /// Refuses to load any library from now on (for parsers fed untrusted
    /// profiles, such as the fuzz targets: loading runs a library's code).
    pub fn forbid_libraries(&mut self) {
        self.no_libraries = true;
    }

    /// The directories searched for plugin libraries.
    pub fn search_path(&self) -> &[PathBuf] {
        &self.search_path
    }

    /// The library files plugin `name` may be in, for each directory of the
    /// search path: `libexohal_NAME.so`, then `libNAME.so` (`-` becomes `_`).
    pub fn candidates(&self, name: &str) -> Vec<PathBuf> {
        let stem = name.replace('-', "_");
        self.search_path
            .iter()
            .flat_map(|dir| {
                [
                    dir.join(dynamic::library_file_name(&format!("exohal_{stem}"))),
                    dir.join(dynamic::library_file_name(&stem)),
                ]
            })
            .collect()
    }

    /// Loads the library at `path`, or returns it if it is loaded already.
    pub fn load_library(&self, path: &Path) -> Result<(PathBuf, Arc<DynamicPlugin>), LoadError> {
        if self.no_libraries {
            return Err(LoadError {
                path: path.display().to_string(),
                message: "loading plugin libraries is disabled here".into(),
            });
        }
        let canonical = std::fs::canonicalize(path).map_err(|e| LoadError {
            path: path.display().to_string(),
            message: if e.kind() == std::io::ErrorKind::NotFound {
                "no such file (a plugin library: is it built, and is the path right?)".into()
            } else {
                format!("cannot open: {e}")
            },
        })?;
        let mut libraries = self.libraries.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, l)) = libraries.iter().find(|(p, _)| *p == canonical) {
            return Ok((canonical, l.clone()));
        }
        let plugin = Arc::new(dynamic::load(&canonical)?);
        libraries.push((canonical.clone(), plugin.clone()));
        Ok((canonical, plugin))
    }

    /// Finds plugin `name` on the search path and loads it. `Ok(None)` when
    /// no candidate file exists; a file that is there but is not plugin
    /// `name` is an error.
    pub fn load_by_name(
        &self,
        name: &str,
    ) -> Result<Option<(PathBuf, Arc<DynamicPlugin>)>, LoadError> {
        let Some(file) = self.candidates(name).into_iter().find(|p| p.is_file()) else {
            return Ok(None);
        };
        let (path, plugin) = self.load_library(&file)?;
        if plugin.manifest().name != name {
            return Err(LoadError {
                path: path.display().to_string(),
                message: format!(
                    "found for plugin {name:?} on the search path, but it is plugin {:?}",
                    plugin.manifest().name
                ),
            });
        }
        Ok(Some((path, plugin)))
    }
}
