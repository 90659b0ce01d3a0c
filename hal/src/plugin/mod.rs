//! The plugin contract: the device kinds, the [`Plugin`] trait (named
//! factories per kind, their parameters' defaults and checks, the faults
//! they can inject), and what a factory is given ([`BuildContext`]); the
//! parameter schemas ([`params`]), the faults a run may inject ([`fault`])
//! and plugin libraries loaded through the C ABI ([`dynamic`]). Above the
//! transports only: profiles, recording and running build on it.

pub mod dynamic;
pub mod fault;
pub mod params;

pub use crate::plugin::params::{ParamError, ParamSchema, ParamSpec, ParamType};
use crate::transport::clock::RunClock;
use exohal_core::{Camera, Classifier, DeviceError, ErrorKind, Imu, Leg, Motor};
use std::any::Any;
use std::collections::HashMap;
use std::fmt;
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
    pub const fn name(self) -> &'static str {
        match self {
            DeviceKind::Camera => "camera",
            DeviceKind::Classifier => "classifier",
            DeviceKind::Imu => "imu",
            DeviceKind::Motor => "motor",
        }
    }

    /// The profile section of the device of this kind on `leg` (`camera`,
    /// `imu.left`, `motor.right`): how events, faults and failures name a
    /// device. A kind with a device per leg and no leg is named by kind.
    pub const fn section(self, leg: Option<exohal_core::Leg>) -> &'static str {
        use exohal_core::Leg;
        match (self, leg) {
            (DeviceKind::Imu, Some(Leg::Left)) => "imu.left",
            (DeviceKind::Imu, Some(Leg::Right)) => "imu.right",
            (DeviceKind::Motor, Some(Leg::Left)) => "motor.left",
            (DeviceKind::Motor, Some(Leg::Right)) => "motor.right",
            (kind, _) => kind.name(),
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
    pub faults: Vec<Injection>,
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

/// A fault a plugin can inject into its device: the name `--fault
/// DEVICE:NAME@T_S` and `[[faults]]` give it, and what it does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InjectableFault {
    /// Its name (`disconnect`, `over-temperature`).
    pub name: &'static str,
    /// What it does, for help.
    pub does: &'static str,
}

/// The faults a plugin can inject into devices of one kind, and when.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultOffer {
    /// The devices that take them (`emulated BNO055`).
    pub devices: &'static str,
    /// The parameters that make such a device (`port = "emulate"`).
    pub when: &'static str,
    /// The faults.
    pub faults: &'static [InjectableFault],
}

/// A backend: factories for the device kinds it provides. Each factory
/// receives the section's parameters without the `plugin` key.
pub trait Plugin: Send + Sync {
    /// Name, version, kinds.
    fn info(&self) -> PluginInfo;

    /// The parameters of `kind`, declared once ([`ParamSchema`]): keys,
    /// types, defaults, ranges and choices. The host checks every section
    /// against it before [`Plugin::validate`] or a factory sees the
    /// section, so a plugin reads parameters of the declared types only.
    fn schema(&self, kind: DeviceKind) -> ParamSchema;

    /// The parameters of `kind` with their defaults, as a TOML table (what
    /// `exohal plugins list` shows and a resolved profile is filled with).
    fn parameters(&self, kind: DeviceKind) -> toml::Table {
        self.schema(kind).defaults()
    }

    /// What the schema cannot say (one parameter against another, a string
    /// that must parse), checked after it and without opening anything.
    fn validate(&self, kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        let _ = (kind, params);
        Ok(())
    }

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

    /// The faults this plugin can inject into devices of `kind`, and for
    /// which of its parameters: what `exohal run --fault`'s help and errors
    /// list. A wire-level emulator offers those it can produce on the
    /// wire; camera and classifier faults need nothing from the plugin.
    fn fault_offer(&self, kind: DeviceKind) -> Option<FaultOffer> {
        let _ = kind;
        None
    }

    /// The faults ([`crate::plugin::fault`]) this plugin injects into a
    /// device of `kind` built from `params` (an emulated one: its offer; a
    /// real one: none).
    fn injectable_faults(
        &self,
        kind: DeviceKind,
        params: &toml::Table,
    ) -> &'static [InjectableFault] {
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

/// Checks `params` of a `kind` device of `plugin` as the host does before
/// anything is built: against its schema, then its own checks.
pub fn check_params(
    plugin: &dyn Plugin,
    kind: DeviceKind,
    params: &toml::Table,
) -> Result<(), ParamError> {
    plugin.schema(kind).check(params)?;
    plugin.validate(kind, params)
}

/// Deserializes checked parameters into a plugin's typed configuration.
/// After [`check_params`] this fails only where the schema and the
/// configuration disagree (a plugin's bug, not the profile's): the error is
/// the section's, with what serde found.
pub fn parse_params<T: serde::de::DeserializeOwned>(params: &toml::Table) -> Result<T, ParamError> {
    params.clone().try_into::<T>().map_err(|e| {
        ParamError::new(
            "",
            "parameters as the plugin reads them",
            e.message().trim(),
        )
    })
}

/// A parameter error as a device error of `section` (`[imu.left] rate_hz:
/// expected ..., found ...`), for factories.
pub fn config_error(section: &str, e: ParamError) -> DeviceError {
    DeviceError::new(ErrorKind::Config, format!("[{section}] {e}"))
}

/// Serializes a default configuration into the parameter table.
pub fn default_params<T: serde::Serialize>(value: &T) -> toml::Table {
    toml::Table::try_from(value).unwrap_or_default()
}

/// A fault as a device's plugin receives it ([`crate::BuildContext::faults`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Injection {
    /// One of the names the plugin listed in
    /// [`Plugin::injectable_faults`].
    pub kind: String,
    /// Onset, ns of run time.
    pub at_ns: u64,
}
