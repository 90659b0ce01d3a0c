//! # exohal-plugin
//!
//! Write an exohal device plugin as a shared library. Implement [`Plugin`]
//! for a type (its name, parameters, and factories that return the same
//! device traits the built-in plugins implement: `exohal_core::Classifier`,
//! `Imu`, `Camera`, `Motor`), then export it with one line, and build the
//! crate as a `cdylib`:
//!
//! ```
//! use exohal_plugin::{
//!     Classification, Classifier, Context, DeviceError, Frame, Kind, ParamDecl, Params,
//!     Plugin, Terrain,
//! };
//!
//! struct Always(f32);
//!
//! impl Classifier for Always {
//!     fn start(&mut self) -> Result<(), DeviceError> {
//!         Ok(())
//!     }
//!     fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
//!         let rest = (1.0 - self.0) / 2.0;
//!         Ok(Classification {
//!             t_ns: frame.t_ns,
//!             terrain: Terrain::LevelGround,
//!             confidence: self.0,
//!             probabilities: [rest, self.0, rest],
//!         })
//!     }
//! }
//!
//! struct MyPlugin;
//!
//! impl Plugin for MyPlugin {
//!     const NAME: &'static str = "always-level";
//!     const VERSION: &'static str = "0.1.0";
//!     const SUMMARY: &'static str = "answers level ground";
//!     const KINDS: &'static [Kind] = &[Kind::Classifier];
//!     const READS_PIXELS: bool = false;
//!
//!     fn parameters() -> Vec<ParamDecl> {
//!         vec![ParamDecl::float("confidence", 0.9, "its confidence").range(0.34, 1.0)]
//!     }
//!
//!     fn classifier(p: &Params, _: &Context) -> Result<Box<dyn Classifier + Send>, DeviceError> {
//!         Ok(Box::new(Always(p.float("confidence")? as f32)))
//!     }
//! }
//!
//! exohal_plugin::export_plugin!(MyPlugin);
//! # // The descriptor the host reads:
//! # let d = unsafe { &*exohal_plugin_descriptor() };
//! # assert_eq!(d.abi_version, exohal_plugin::abi::ABI_VERSION);
//! # assert_eq!(d.param_count, 1);
//! ```
//!
//! The template to copy is `plugins/example` of the exohal repository; C
//! and C++ authors include `plugin-sdk/include/exohal_plugin.h`. A profile names the library by path
//! (`plugin = { path = "libmy_plugin.so" }`) or by name through the plugin
//! search path; `exohal plugins inspect FILE` shows what it provides.
//!
//! What crosses between exohal and the library is the C ABI of [`abi`]:
//! this crate turns it into safe Rust on the plugin's side, catches every
//! panic at the boundary (the host gets it as an error), and frees what the
//! plugin allocated on the plugin's side.

pub mod abi;
mod export;
mod params;

pub use exohal_core;
pub use exohal_core::{
    Camera, Classification, Classifier, DeviceError, ErrorKind, Frame, Imu, ImuSample, Leg, Motor,
    MotorCommand, MotorState, Terrain,
};
pub use export::Exported;
pub use params::{ParamDecl, ParamValue, Params};

/// A device kind a plugin provides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A camera.
    Camera,
    /// A terrain classifier.
    Classifier,
    /// A thigh IMU.
    Imu,
    /// A motor.
    Motor,
}

impl Kind {
    /// Its bit in the ABI ([`abi::kind`]).
    pub fn bit(self) -> u32 {
        match self {
            Kind::Camera => abi::kind::CAMERA,
            Kind::Classifier => abi::kind::CLASSIFIER,
            Kind::Imu => abi::kind::IMU,
            Kind::Motor => abi::kind::MOTOR,
        }
    }
}

/// What a device gets from the host when it is made: where it sits in the
/// profile, the run's seed, and the host's clock and simulated body.
#[derive(Clone, Debug)]
pub struct Context {
    /// The profile section (`imu.left`), for messages.
    pub section: String,
    /// The leg, for IMUs and motors.
    pub leg: Option<Leg>,
    /// The run's seed.
    pub seed: u64,
    /// Whether anything downstream reads a frame's pixels.
    pub pixels_needed: bool,
    host: HostRef,
}

/// The host's services table, valid until the device is destroyed.
#[derive(Clone, Copy, Debug)]
struct HostRef(*const abi::HostServices);

// SAFETY: the ABI requires the host's services to be callable from any
// thread for as long as the device lives (abi::HostServices).
unsafe impl Send for HostRef {}
// SAFETY: as above; the table itself is never written.
unsafe impl Sync for HostRef {}

impl Context {
    /// A context without a host (its clock reads 0 and there is no body),
    /// for testing and benchmarking a plugin's devices without exohal.
    pub fn standalone(section: &str, leg: Option<Leg>, seed: u64) -> Context {
        Context {
            section: section.to_string(),
            leg,
            seed,
            pixels_needed: true,
            host: HostRef(std::ptr::null()),
        }
    }

    /// The run's time now, ns (the simulated world's time in virtual-time
    /// runs): what a device stamps its samples with.
    pub fn now_ns(&self) -> u64 {
        // SAFETY: the host keeps its services alive while the device lives,
        // and devices are the only holders of a Context.
        match unsafe { self.host.0.as_ref() } {
            Some(host) => unsafe { (host.now_ns)(host.ctx) },
            None => 0,
        }
    }

    /// The simulated body's hip flexion angle (rad) and velocity (rad/s) of
    /// `leg`, when the run has a simulated body.
    pub fn body_hip(&self, leg: Leg) -> Option<(f64, f64)> {
        // SAFETY: as in `now_ns`; `out` has room for the two values.
        let host = unsafe { self.host.0.as_ref() }?;
        let mut out = [0.0f64; 2];
        let present = unsafe { (host.body_hip)(host.ctx, leg as u8, out.as_mut_ptr()) };
        (present == 1).then_some((out[0], out[1]))
    }

    /// A configuration error naming this section.
    pub fn config_error(&self, message: impl std::fmt::Display) -> DeviceError {
        DeviceError::new(ErrorKind::Config, format!("[{}]: {message}", self.section))
    }
}

/// A plugin: its name, its parameters and a factory per device kind it
/// provides. The factories return the core device traits, as built-in
/// plugins do; [`export_plugin!`] turns it into the library's C ABI.
pub trait Plugin: 'static {
    /// The name profiles use: `[a-z0-9_-]`, 1 to 64 bytes.
    const NAME: &'static str;
    /// Its version (`env!("CARGO_PKG_VERSION")`).
    const VERSION: &'static str;
    /// One line on what it is.
    const SUMMARY: &'static str;
    /// The kinds it provides.
    const KINDS: &'static [Kind];
    /// Whether its classifier reads a frame's pixels.
    const READS_PIXELS: bool = true;
    /// Whether its devices are real hardware, driven in real time only.
    const HARDWARE: bool = false;

    /// Its parameters: the only keys its profile sections may have, with
    /// their types, defaults and ranges.
    fn parameters() -> Vec<ParamDecl>;

    /// A camera.
    fn camera(_params: &Params, ctx: &Context) -> Result<Box<dyn Camera + Send>, DeviceError> {
        Err(unsupported::<Self>(ctx, "camera"))
    }
    /// A classifier.
    fn classifier(
        _params: &Params,
        ctx: &Context,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        Err(unsupported::<Self>(ctx, "classifier"))
    }
    /// An IMU.
    fn imu(_params: &Params, ctx: &Context) -> Result<Box<dyn Imu + Send>, DeviceError> {
        Err(unsupported::<Self>(ctx, "imu"))
    }
    /// A motor.
    fn motor(_params: &Params, ctx: &Context) -> Result<Box<dyn Motor + Send>, DeviceError> {
        Err(unsupported::<Self>(ctx, "motor"))
    }
}

fn unsupported<P: Plugin + ?Sized>(ctx: &Context, kind: &str) -> DeviceError {
    DeviceError::new(
        ErrorKind::Unsupported,
        format!("[{}]: plugin {:?} provides no {kind}", ctx.section, P::NAME),
    )
}

/// Exports `$plugin` (a type implementing [`Plugin`]) as this library's
/// entry point, [`abi::ENTRY_POINT`]. Use it once per library.
#[macro_export]
macro_rules! export_plugin {
    ($plugin:ty) => {
        /// The exohal plugin entry point: this library's descriptor.
        #[unsafe(no_mangle)]
        pub extern "C" fn exohal_plugin_descriptor() -> *const $crate::abi::PluginDescriptor {
            static EXPORTED: ::std::sync::OnceLock<Option<$crate::Exported>> =
                ::std::sync::OnceLock::new();
            EXPORTED
                .get_or_init(|| $crate::Exported::catching::<$plugin>())
                .as_ref()
                .map_or(::std::ptr::null(), |e| e.descriptor())
        }
    };
}
