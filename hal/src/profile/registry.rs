//! The plugin registry: the plugins of this process by name, built-in
//! and loaded from libraries, and the makers of worlds.
//!
//! A plugin is a value implementing [`Plugin`] (`crate::plugin`); the binary
//! registers the built-in ones at start-up ([`Registry::register`]). A
//! profile's device section names a plugin (`plugin = "sim"`) and carries its
//! parameters, which the host checks against the plugin's declared schema
//! ([`Plugin::schema`], [`crate::plugin::params`]) and the plugin's own checks
//! ([`Plugin::validate`]) before any device opens; the registry resolves a
//! parsed profile's sections ([`crate::profile::resolve`]).

use crate::plugin::dynamic::{self, DynamicPlugin, LoadError};
pub use crate::plugin::{
    BodyMotion, BuildContext, DeviceKind, FaultOffer, InjectableFault, ParamError, ParamSchema,
    ParamSpec, ParamType, Plugin, PluginInfo, SharedResources, check_params, config_error,
    default_params, parse_params,
};
use crate::profile::DeviceSection;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The plugins known to this process: the built-in ones, and the libraries
/// loaded so far (each once, by canonical path), with the search path that
/// finds a library by plugin name.
#[derive(Default)]
pub struct Registry {
    plugins: Vec<Arc<dyn Plugin>>,
    worlds: Vec<Arc<dyn crate::profile::world::WorldPlugin>>,
    search_path: Vec<PathBuf>,
    shipped: Vec<(&'static str, &'static str)>,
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
    pub fn register_world(&mut self, world: Box<dyn crate::profile::world::WorldPlugin>) {
        self.worlds.push(Arc::from(world));
    }

    /// Adds a profile the application embeds (`exohal run --profile
    /// NAME` finds it when no file is named so); a later one with the same
    /// name replaces the earlier.
    pub fn register_profile(&mut self, name: &'static str, text: &'static str) {
        self.shipped.retain(|(n, _)| *n != name);
        self.shipped.push((name, text));
    }

    /// The embedded profiles, in the order they were registered.
    pub fn shipped_profiles(&self) -> &[(&'static str, &'static str)] {
        &self.shipped
    }

    /// Finds the text of profile `spec` (a path, a name in `dir`, or an
    /// embedded name): (origin, text).
    pub fn find_profile(
        &self,
        spec: &str,
        dir: Option<&Path>,
    ) -> Result<(String, String), crate::ProfileError> {
        crate::profile::find(spec, dir, &self.shipped)
    }

    /// The names of the embedded profiles and of the `*.toml` files in
    /// `dir`, with where each is read from.
    pub fn available_profiles(&self, dir: Option<&Path>) -> Vec<(String, String)> {
        crate::profile::available(dir, &self.shipped)
    }

    /// Every built-in plugin's fault offer, for the device kinds whose
    /// faults are the plugins' (IMUs and motors): (kind, plugin, offer).
    pub fn fault_offers(&self) -> Vec<(DeviceKind, &'static str, crate::plugin::FaultOffer)> {
        let mut out = Vec::new();
        for kind in [DeviceKind::Imu, DeviceKind::Motor] {
            for plugin in &self.plugins {
                if let Some(offer) = plugin.fault_offer(kind) {
                    out.push((kind, plugin.info().name, offer));
                }
            }
        }
        out
    }

    /// `exohal run --fault`'s help: hal's own faults and every plugin's.
    pub fn fault_help(&self) -> String {
        crate::plugin::fault::fault_help(&self.fault_offers())
    }

    /// The world table `name` (`world`, `replay`) and the plugin that
    /// declares it: the first registered that does.
    pub fn world_table(
        &self,
        name: &str,
    ) -> Option<(
        &Arc<dyn crate::profile::world::WorldPlugin>,
        crate::profile::world::WorldTable,
    )> {
        self.worlds.iter().find_map(|w| {
            w.tables()
                .into_iter()
                .find(|t| t.name == name)
                .map(|t| (w, t))
        })
    }

    /// Every world table's name, as `[world] (sim)`, in registration order.
    pub fn world_table_names(&self) -> Vec<String> {
        self.worlds
            .iter()
            .flat_map(|w| {
                w.tables()
                    .into_iter()
                    .map(move |t| format!("[{}] ({})", t.name, w.name()))
            })
            .collect()
    }

    /// The makers of worlds, in the order they were registered.
    pub fn worlds(&self) -> &[Arc<dyn crate::profile::world::WorldPlugin>] {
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
    pub fn resolve(&self, spec: &str) -> Result<Arc<dyn Plugin>, LoadError> {
        if let Some(p) = self.get(spec) {
            return Ok(p);
        }
        if spec.contains('/') || spec.ends_with(std::env::consts::DLL_SUFFIX) {
            return self
                .load_library(Path::new(spec))
                .map(|(_, p)| p as Arc<dyn Plugin>);
        }
        match self.load_by_name(spec) {
            Ok(Some((_, p))) => Ok(p),
            Ok(None) => Err(LoadError {
                path: spec.to_string(),
                message: format!(
                    "not built in, and none of {} exists",
                    self.candidates(spec)
                        .iter()
                        .map(|c| c.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
            Err(e) => Err(e),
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
