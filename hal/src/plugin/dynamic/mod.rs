//! Plugins from shared libraries, through the versioned C ABI of
//! [`exohal_plugin::abi`].
//!
//! [`load`] opens a library, resolves its one entry point, and reads the
//! descriptor it returns: the ABI version and the struct size first, and
//! nothing else unless both match this build ([`read_descriptor`]). What
//! the descriptor says is checked and copied into a [`Manifest`] (names,
//! kinds, a function table per kind, the parameter schema); a
//! [`DynamicPlugin`] then stands in the [`Registry`](crate::Registry) like
//! a built-in one. Profile parameters are checked against the schema before
//! anything is made ([`check_params`]), every device made holds the library
//! (`Arc`), so it is never unloaded while a device lives, and the plugin's
//! panics arrive here as errors (`exohal_plugin` catches them on its side).
//!
//! The module is in three parts: `descriptor` (reading and checking what a
//! library says about itself, and checking profile parameters against it),
//! `device` (a device made by a library, behind the core traits) and this
//! one (loading, and the plugin the registry holds).

mod describe;
mod descriptor;
mod device;
mod elf;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
mod memory;

pub use describe::{manifest_json, manifest_text};
pub use descriptor::{
    DeclaredParam, DescriptorError, MAX_FLOATS, MAX_NAME_LEN, MAX_PARAMS, MAX_TEXT_LEN, Manifest,
    check_params, read_descriptor,
};
pub use device::ERROR_CAPACITY;

use crate::plugin::params::{ParamError, ParamSchema};
use crate::plugin::{BuildContext, DeviceKind, Plugin, PluginInfo};
use descriptor::flat_numbers;
use device::{
    DynamicDevice, ErrorSlot, HostState, Instance, KindTable, Label, host_body_hip, host_now_ns,
    table,
};
use exohal_core::{Camera, Classifier, DeviceError, ErrorKind, Imu, Motor};
use exohal_plugin::abi::{self, PluginDescriptor, StrRef};
use std::ffi::c_void;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why a library is not a usable plugin.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct LoadError {
    /// The library.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

/// An open library; dropping the last reference unloads it.
pub(super) struct Library {
    path: PathBuf,
    _library: libloading::Library,
}

/// A plugin from a shared library, standing in the registry like a
/// built-in one.
pub struct DynamicPlugin {
    manifest: Manifest,
    info: PluginInfo,
    descriptor: *const PluginDescriptor,
    library: Arc<Library>,
}

// SAFETY: the descriptor and its tables are immutable for the library's
// life (kept by `library`), and the ABI makes `create` callable from any
// thread.
unsafe impl Send for DynamicPlugin {}
// SAFETY: as above.
unsafe impl Sync for DynamicPlugin {}

impl fmt::Debug for DynamicPlugin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DynamicPlugin")
            .field("path", &self.library.path)
            .field("manifest", &self.manifest)
            .finish()
    }
}

/// The file name of library `stem` on this platform: `libSTEM.so`.
pub fn library_file_name(stem: &str) -> String {
    format!(
        "{}{stem}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// Library `stem` as cargo builds it for the running test or bench: beside
/// the executable (`target/*/deps`) or one folder up (`target/*`).
pub fn built_beside_this_executable(stem: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?;
    let file = library_file_name(stem);
    [Some(dir.join(&file)), dir.parent().map(|d| d.join(&file))]
        .into_iter()
        .flatten()
        .find(|p| p.is_file())
}

/// Loads the plugin library at `path`.
///
/// Loading runs the library's initialisers, as any program that links it
/// would: load only libraries you would run.
pub fn load(path: &Path) -> Result<DynamicPlugin, LoadError> {
    let err = |message: String| LoadError {
        path: path.display().to_string(),
        message,
    };
    if !path.exists() {
        return Err(err("no such file".into()));
    }
    if path.is_dir() {
        return Err(err("is a directory, not a library".into()));
    }
    // A path without a `/` would send dlopen to the system's library path.
    let path = &std::fs::canonicalize(path).map_err(|e| err(format!("cannot open: {e}")))?;
    // The file before dlopen maps it: a truncated library would raise
    // SIGBUS, an entry point exported as data SIGSEGV.
    elf::check_library(path, abi::ENTRY_POINT).map_err(|defect| err(defect.to_string()))?;
    // SAFETY: loading a library runs its initialisers; the user named it
    // as a plugin to run (see the doc comment).
    let library = unsafe { libloading::Library::new(path) }
        .map_err(|e| err(format!("not a loadable shared library: {}", dl_message(&e))))?;
    // SAFETY: the symbol's type is the ABI's entry point; a library that
    // exports the name with another type is broken beyond what we can check.
    let entry: abi::EntryPoint = unsafe {
        *library
            .get::<abi::EntryPoint>(abi::ENTRY_POINT.as_bytes())
            .map_err(|_| {
                err(format!(
                    "exports no `{}`: not an exohal plugin (plugins export it with exohal_plugin::export_plugin!)",
                    abi::ENTRY_POINT
                ))
            })?
    };
    // SAFETY: the entry point takes nothing and returns the descriptor; the
    // exohal_plugin side catches its panics.
    let descriptor = unsafe { entry() };
    // SAFETY: see read_descriptor: a library built with exohal_plugin
    // returns a whole descriptor; older and newer ones are stopped by the
    // header check before the rest is read.
    let manifest = unsafe { read_descriptor(descriptor) }.map_err(|e| err(e.0))?;
    let library = Arc::new(Library {
        path: path.to_path_buf(),
        _library: library,
    });
    // SAFETY: the descriptor was read and checked just above.
    Ok(unsafe { DynamicPlugin::new(manifest, descriptor, library) })
}

fn dl_message(e: &libloading::Error) -> String {
    match e {
        libloading::Error::DlOpen { desc } => format!("{desc:?}").trim_matches('"').to_string(),
        other => other.to_string(),
    }
}

/// A plugin built into this process through the same C ABI (for tests of
/// the boundary without a library file).
///
/// # Safety
/// `descriptor` is valid for the rest of the process, as [`read_descriptor`]
/// requires.
pub unsafe fn from_static_descriptor(
    descriptor: *const PluginDescriptor,
) -> Result<DynamicPlugin, DescriptorError> {
    // SAFETY: forwarded.
    let manifest = unsafe { read_descriptor(descriptor) }?;
    let library = Arc::new(Library {
        path: PathBuf::from("(in process)"),
        // SAFETY: the process itself: dlopen(NULL) is always valid.
        _library: libloading::os::unix::Library::this().into(),
    });
    // SAFETY: checked above; static per the contract.
    Ok(unsafe { DynamicPlugin::new(manifest, descriptor, library) })
}

fn leak(s: &str) -> &'static str {
    // Plugin libraries are never unloaded while the registry knows them:
    // their few names live as long as the process.
    Box::leak(s.to_string().into_boxed_str())
}

impl DynamicPlugin {
    /// # Safety
    /// `descriptor` was read into `manifest` and lives as long as `library`.
    unsafe fn new(
        manifest: Manifest,
        descriptor: *const PluginDescriptor,
        library: Arc<Library>,
    ) -> Self {
        let info = PluginInfo {
            name: leak(&manifest.name),
            version: leak(&manifest.version),
            summary: leak(&manifest.summary),
            kinds: Box::leak(manifest.kinds.clone().into_boxed_slice()),
        };
        Self {
            manifest,
            info,
            descriptor,
            library,
        }
    }

    /// What the descriptor says.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The library it came from.
    pub fn path(&self) -> &Path {
        &self.library.path
    }

    fn descriptor(&self) -> &PluginDescriptor {
        // SAFETY: valid while `self.library` is loaded.
        unsafe { &*self.descriptor }
    }

    /// Makes a device through `create`, with its parameters checked.
    fn create(
        &self,
        kind: DeviceKind,
        create: abi::CreateFn,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Instance, DeviceError> {
        let values = check_params(&self.manifest, kind, params)
            .map_err(|e| crate::plugin::config_error(&ctx.section, e))?;
        // The strings the parameters point to live in `values` and
        // `strings` until `create` returns.
        let names: Vec<String> = values.iter().map(|(n, _)| n.clone()).collect();
        let strings: Vec<String> = values
            .iter()
            .map(|(_, v)| v.as_str().unwrap_or_default().to_string())
            .collect();
        let floats: Vec<Vec<f64>> = values
            .iter()
            .map(|(_, v)| flat_numbers(v).unwrap_or_default())
            .collect();
        let raw: Vec<abi::Param> = values
            .iter()
            .zip(names.iter().zip(strings.iter().zip(&floats)))
            .map(|((_, v), (name, (s, f)))| abi::Param {
                name: StrRef::new(name),
                value: to_abi_value(v, s, f),
            })
            .collect();
        let host = Box::new(HostState {
            clock: ctx.clock.clone(),
            body: ctx.body.clone(),
        });
        let services = Box::new(abi::HostServices {
            ctx: &*host as *const HostState as *const c_void,
            now_ns: host_now_ns,
            body_hip: host_body_hip,
        });
        let info = abi::BuildInfo {
            section: StrRef::new(&ctx.section),
            leg: ctx.leg.map_or(abi::NO_LEG, |l| l as u8),
            pixels_needed: u8::from(ctx.pixels_needed),
            seed: ctx.seed,
            host: &*services,
        };
        let mut error = ErrorSlot::new();
        let mut handle: abi::Handle = std::ptr::null_mut();
        // SAFETY: every pointer passed is valid for the call; the table is
        // the library's, kept loaded by `self.library`.
        let status = unsafe { create(raw.as_ptr(), raw.len(), &info, &mut handle, error.as_raw()) };
        let label = Label {
            section: ctx.section.clone(),
            plugin: self.manifest.name.clone(),
        };
        if status != abi::STATUS_OK {
            return Err(error.to_device_error(status, &label, "create"));
        }
        if handle.is_null() {
            return Err(DeviceError::new(
                ErrorKind::Other,
                format!("{label}: create returned no device"),
            ));
        }
        Ok(Instance {
            handle,
            error,
            label,
            poisoned: false,
            _host: (host, services),
            _library: self.library.clone(),
        })
    }
}

fn to_abi_value(v: &toml::Value, s: &str, floats: &[f64]) -> abi::ParamValue {
    let mut out = abi::ParamValue {
        ty: 0,
        boolean: 0,
        integer: 0,
        float: 0.0,
        string: StrRef::EMPTY,
        floats: std::ptr::null(),
        float_count: 0,
    };
    match v {
        toml::Value::Array(_) => {
            out.ty = abi::param_type::FLOATS;
            out.floats = floats.as_ptr();
            out.float_count = floats.len();
        }
        toml::Value::Boolean(b) => {
            out.ty = abi::param_type::BOOL;
            out.boolean = u8::from(*b);
        }
        toml::Value::Integer(i) => {
            out.ty = abi::param_type::INT;
            out.integer = *i;
        }
        toml::Value::Float(f) => {
            out.ty = abi::param_type::FLOAT;
            out.float = *f;
        }
        _ => {
            out.ty = abi::param_type::STRING;
            out.string = StrRef::new(s);
        }
    }
    out
}

impl Plugin for DynamicPlugin {
    fn info(&self) -> PluginInfo {
        self.info.clone()
    }

    fn schema(&self, kind: DeviceKind) -> ParamSchema {
        self.manifest.schema(kind)
    }

    /// The lengths of array parameters (at most [`MAX_FLOATS`] numbers).
    fn validate(&self, kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        check_params(&self.manifest, kind, params).map(drop)
    }

    fn reads_pixels(&self) -> bool {
        self.manifest.reads_pixels
    }

    fn is_hardware(&self) -> bool {
        self.manifest.hardware
    }

    fn camera(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Camera + Send>, DeviceError> {
        let table = self.descriptor().camera;
        Ok(Box::new(self.device(
            DeviceKind::Camera,
            table,
            params,
            ctx,
        )?))
    }

    fn classifier(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        let table = self.descriptor().classifier;
        Ok(Box::new(self.device(
            DeviceKind::Classifier,
            table,
            params,
            ctx,
        )?))
    }

    fn imu(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Imu + Send>, DeviceError> {
        let table = self.descriptor().imu;
        Ok(Box::new(self.device(
            DeviceKind::Imu,
            table,
            params,
            ctx,
        )?))
    }

    fn motor(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Motor + Send>, DeviceError> {
        let table = self.descriptor().motor;
        Ok(Box::new(self.device(
            DeviceKind::Motor,
            table,
            params,
            ctx,
        )?))
    }
}

impl DynamicPlugin {
    /// A device of `kind` made through its table at `ptr`.
    fn device<T: KindTable>(
        &self,
        kind: DeviceKind,
        ptr: *const T,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<DynamicDevice<T>, DeviceError> {
        let table = self.table_of(kind, ptr, ctx)?;
        let instance = self.create(kind, table.create(), params, ctx)?;
        Ok(DynamicDevice { instance, table })
    }

    fn table_of<T>(
        &self,
        kind: DeviceKind,
        ptr: *const T,
        ctx: &BuildContext,
    ) -> Result<&'static T, DeviceError> {
        if ptr.is_null() {
            return Err(DeviceError::new(
                ErrorKind::Unsupported,
                format!(
                    "[{}]: plugin {:?} ({}) provides no {kind}",
                    ctx.section,
                    self.manifest.name,
                    self.library.path.display()
                ),
            ));
        }
        // SAFETY: a non-null table of a checked descriptor; every device
        // made from it holds the library.
        Ok(unsafe { table(ptr) })
    }
}
