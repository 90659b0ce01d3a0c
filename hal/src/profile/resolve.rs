//! The registry's half of loading a profile: a [`ProfileDocument`] (parsed,
//! its controller checked, its device sections as written) becomes a
//! [`Profile`] by resolving each device section to its plugin (built in,
//! found on the search path, or a library by path), taking the relative
//! paths it names from the profile's folder, and checking its parameters
//! against the plugin's schema ([`crate::plugin::params`]) and then the plugin's
//! own checks ([`Plugin::validate`]). Faults to inject are checked against
//! what each device's plugin can inject; each world table must be one a
//! world plugin declares ([`crate::profile::world::WorldTable`]), is
//! checked against its schema, and then by its plugin
//! ([`crate::profile::world::WorldPlugin::check`]). Every error is a
//! [`ProfileError`] with file, line, key, and, for a parameter, what was
//! expected and what was found.

use crate::plugin::fault::FaultSpec;
use crate::plugin::{DeviceKind, Plugin};
use crate::profile::registry::Registry;
use crate::profile::{
    DeviceSection, PathChoice, Profile, ProfileDocument, ProfileError, choose_path,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;

impl Registry {
    /// Finds profile `spec` (a path, a name in `dir`, or a shipped name),
    /// parses it with `overrides` (`key=value`) and resolves it against
    /// this registry's plugins.
    pub fn load_profile(
        &self,
        spec: &str,
        overrides: &[String],
        dir: Option<&Path>,
    ) -> Result<Profile, ProfileError> {
        self.resolve_profile(ProfileDocument::read(
            spec,
            overrides,
            dir,
            self.shipped_profiles(),
        )?)
    }

    /// Parses profile `text` from `origin` and resolves it; relative paths
    /// are taken from the working directory (a shipped profile, or one a
    /// recording holds).
    pub fn parse_profile(
        &self,
        origin: &str,
        text: &str,
        overrides: &[String],
    ) -> Result<Profile, ProfileError> {
        self.resolve_profile(ProfileDocument::parse(origin, text, overrides, None)?)
    }

    /// Resolves every device section of `document` (see the module's docs).
    pub fn resolve_profile(&self, document: ProfileDocument) -> Result<Profile, ProfileError> {
        let mut warnings = Vec::new();
        let mut sections = Vec::with_capacity(6);
        for (name, kind, raw) in document.device_sections() {
            sections.push(self.resolve_section(&document, name, kind, raw, &mut warnings)?);
        }
        let sections: [DeviceSection; 6] = sections
            .try_into()
            .unwrap_or_else(|_| unreachable!("six device sections"));
        let fill = |s: &DeviceSection| {
            let mut t = self
                .for_section(s)
                .map(|p| p.parameters(s.kind))
                .unwrap_or_default();
            for (k, v) in &s.params {
                t.insert(k.clone(), v.clone());
            }
            let plugin = match &s.library {
                Some(path) => {
                    let mut lib = toml::Table::new();
                    lib.insert("path".into(), path.display().to_string().into());
                    toml::Value::Table(lib)
                }
                None => toml::Value::String(s.plugin.clone()),
            };
            t.insert("plugin".into(), plugin);
            t
        };
        let profile = document.to_profile(sections, fill, warnings);
        self.check_faults(&profile)?;
        self.check_world_tables(&document, &profile)?;
        Ok(profile)
    }

    /// Every world table of `profile` is one a world plugin declares and
    /// passes its schema; then each world plugin checks what it reads
    /// (`[world]`, `[course]`), all before anything opens.
    fn check_world_tables(
        &self,
        document: &ProfileDocument,
        profile: &Profile,
    ) -> Result<(), ProfileError> {
        for (name, table) in &profile.world_tables {
            let Some((_, declared)) = self.world_table(name) else {
                let tables = self.world_table_names();
                return Err(document.error(
                    name,
                    &format!(
                        "unknown section [{name}]: expected one of hal's sections {}, or a world plugin's table{}",
                        crate::profile::SECTIONS.join(", "),
                        if tables.is_empty() {
                            " (none is registered)".to_string()
                        } else {
                            format!(": {}", tables.join(", "))
                        }
                    ),
                ));
            };
            declared
                .schema
                .check(table)
                .map_err(|e| document.param_error(name, &e))?;
        }
        for world in self.worlds() {
            world
                .check(profile)
                .map_err(|e| document.param_error("", &e))?;
        }
        Ok(())
    }

    /// The plugin device section `name` names, loading its library if it
    /// comes from one.
    fn section_plugin(
        &self,
        document: &ProfileDocument,
        name: &str,
        kind: DeviceKind,
        raw: &toml::Table,
    ) -> Result<(Arc<dyn Plugin>, Option<PathBuf>), ProfileError> {
        let key = format!("{name}.plugin");
        let builtins = self.names_for(kind).join(", ");
        let load_error =
            |key: &str, e: crate::plugin::dynamic::LoadError| document.error(key, &e.to_string());
        let (plugin, library): (Arc<dyn Plugin>, Option<PathBuf>) = match raw.get("plugin") {
            Some(toml::Value::String(p)) => match self.get(p) {
                Some(builtin) => (builtin, None),
                None => match self.load_by_name(p) {
                    Ok(Some((path, lib))) => (lib, Some(path)),
                    Ok(None) => {
                        let searched: Vec<String> = self
                            .candidates(p)
                            .iter()
                            .map(|c| c.display().to_string())
                            .collect();
                        return Err(document.error(
                            &key,
                            &format!(
                                "no {kind} plugin {p:?}; expected one of {builtins}, or a plugin library ({})",
                                if searched.is_empty() {
                                    "the plugin search path is empty; set EXOHAL_PLUGIN_PATH, or name the library with plugin = { path = \"...\" }".to_string()
                                } else {
                                    format!("none of {} exists", searched.join(", "))
                                }
                            ),
                        ));
                    }
                    Err(e) => return Err(load_error(&key, e)),
                },
            },
            Some(toml::Value::Table(t)) => {
                if let Some(other) = t.keys().find(|k| *k != "path") {
                    return Err(document.error(
                        &format!("{key}.{other}"),
                        "unknown key; a plugin table has only `path` (the library)",
                    ));
                }
                let path_key = format!("{key}.path");
                let Some(toml::Value::String(path)) = t.get("path") else {
                    return Err(document.error(
                        &path_key,
                        "expected the path of a plugin library (a string)",
                    ));
                };
                // Relative to the profile's folder (the working directory
                // for shipped and recorded profiles, and for --set).
                let base = document
                    .folder()
                    .filter(|_| document.set_by(&path_key).is_none())
                    .unwrap_or(Path::new(""));
                match self.load_library(&base.join(path)) {
                    Ok((path, lib)) => (lib, Some(path)),
                    Err(e) => return Err(load_error(&path_key, e)),
                }
            }
            Some(other) => {
                return Err(document.error(
                    &key,
                    &format!(
                        "expected a plugin name (a string) or {{ path = \"...\" }}, got {other}"
                    ),
                ));
            }
            None => {
                let mut error =
                    document.error(&key, &format!("missing; expected one of {builtins}"));
                error.line = document.line_of(name);
                return Err(error);
            }
        };
        if !plugin.info().kinds.contains(&kind) {
            let kinds: Vec<&str> = plugin.info().kinds.iter().map(|k| k.name()).collect();
            return Err(document.error(
                &key,
                &format!(
                    "plugin {:?} provides {}, not a {kind}; {kind} plugins: {builtins}",
                    plugin.info().name,
                    kinds.join(", ")
                ),
            ));
        }
        Ok((plugin, library))
    }

    fn resolve_section(
        &self,
        document: &ProfileDocument,
        name: &str,
        kind: DeviceKind,
        raw: &toml::Table,
        warnings: &mut Vec<String>,
    ) -> Result<DeviceSection, ProfileError> {
        let (plugin, library) = self.section_plugin(document, name, kind, raw)?;
        let mut params = raw.clone();
        params.remove("plugin");
        // Paths the plugin names, from the profile's folder.
        let mut looked_for = Vec::new();
        for &param in plugin.path_parameters(kind) {
            let key = format!("{name}.{param}");
            let Some(toml::Value::String(value)) = params.get(param) else {
                continue;
            };
            if document.set_by(&key).is_some() {
                continue;
            }
            let value = value.clone();
            let found = match choose_path(document.folder(), &value) {
                PathChoice::AsWritten => continue,
                PathChoice::InFolder(path) => path,
                PathChoice::FromWorkingDirectory(in_folder) => {
                    let at = document
                        .line_of(&key)
                        .map(|l| format!(":{l}"))
                        .unwrap_or_default();
                    warnings.push(format!(
                        "{}{at} {key}: {value:?} is not in the profile's folder (no {}); using {value:?} from the working directory, as profiles were once read. Write the path relative to the profile's folder, or absolute",
                        document.origin(),
                        in_folder.display()
                    ));
                    continue;
                }
                PathChoice::Missing(in_folder) => {
                    looked_for.push(format!(
                        "{param} = {value:?} was looked for relative to the profile's folder, as {}, and to the working directory, as {value}",
                        in_folder.display()
                    ));
                    in_folder
                }
            };
            params.insert(param.into(), found.display().to_string().into());
        }
        crate::plugin::check_params(plugin.as_ref(), kind, &params).map_err(|e| {
            let mut error = document.param_error(name, &e);
            if !looked_for.is_empty() {
                error.message = format!("{} ({})", error.message, looked_for.join("; "));
            }
            error
        })?;
        for (param, warning) in plugin.warnings(kind, &params) {
            let key = format!("{name}.{param}");
            let error = document.error(&key, &warning);
            let at = error.line.map(|l| format!(":{l}")).unwrap_or_default();
            warnings.push(format!(
                "{}{at} {key}: {}",
                document.origin(),
                error.message
            ));
        }
        Ok(DeviceSection {
            section: name.to_string(),
            kind,
            plugin: plugin.info().name.to_string(),
            library,
            params,
        })
    }

    /// Adds faults to inject (`exohal run --fault`) to `profile`, checked
    /// as `[[faults]]` entries are, and writes them into its resolved table
    /// (which a recording keeps).
    pub fn add_faults(
        &self,
        profile: &mut Profile,
        faults: &[FaultSpec],
    ) -> Result<(), ProfileError> {
        profile.faults.extend_from_slice(faults);
        self.check_faults(profile)?;
        let list: Vec<toml::Value> = profile
            .faults
            .iter()
            .filter_map(|f| toml::Value::try_from(f).ok())
            .collect();
        profile
            .resolved
            .insert("faults".into(), toml::Value::Array(list));
        Ok(())
    }

    /// Checks that every IMU and motor fault goes to a device whose plugin
    /// can inject it (camera, classifier and recorder faults work with any).
    fn check_faults(&self, profile: &Profile) -> Result<(), ProfileError> {
        for fault in &profile.faults {
            let Some(section) = profile.section_of(fault.target) else {
                continue;
            };
            if matches!(section.kind, DeviceKind::Camera | DeviceKind::Classifier) {
                continue;
            }
            let supported: Vec<&str> = self
                .for_section(section)
                .map(|p| p.injectable_faults(section.kind, &section.params))
                .unwrap_or(&[])
                .iter()
                .map(|f| f.name)
                .collect();
            if !supported.contains(&fault.kind.as_str()) {
                let offer = if supported.is_empty() {
                    let elsewhere: Vec<String> = self
                        .fault_offers()
                        .into_iter()
                        .filter(|(kind, ..)| *kind == section.kind)
                        .map(|(_, plugin, offer)| format!("plugin {plugin} with {}", offer.when))
                        .collect();
                    let go = if elsewhere.is_empty() {
                        "no plugin here injects them".to_string()
                    } else {
                        let what = match section.kind {
                            DeviceKind::Imu => "IMU",
                            kind => kind.name(),
                        };
                        format!(
                            "{what} faults go into the wire-level emulators ({})",
                            elsewhere.join(", ")
                        )
                    };
                    format!("plugin {:?} injects no faults here; {go}", section.plugin)
                } else {
                    format!(
                        "{} has no fault {:?}; plugin {:?} injects {} here",
                        fault.target.path(),
                        fault.kind,
                        section.plugin,
                        supported.join(", ")
                    )
                };
                return Err(ProfileError {
                    origin: profile.origin.clone(),
                    line: None,
                    key: Some("faults".into()),
                    mismatch: (!supported.is_empty()).then(|| {
                        Box::new(crate::profile::Mismatch {
                            expected: format!("one of {}", supported.join(", ")),
                            found: fault.kind.clone(),
                        })
                    }),
                    message: format!("cannot inject {fault}: {offer}"),
                });
            }
        }
        Ok(())
    }
}
