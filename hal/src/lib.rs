//! # exohal-hal
//!
//! The runtime between the pure control law (`exohal-core`) and the devices,
//! in five parts, each building only on those before it (ARCHITECTURE.md;
//! the root's `tests/modules.rs` checks it):
//!
//! - [`transport`]: serial ports and pseudo-terminals, CAN frames, buses
//!   and adapters, the run's clock, hostile text input;
//! - [`plugin`]: the plugin contract: device kinds, the [`Plugin`] trait,
//!   parameter schemas, the faults a run may inject, plugin libraries;
//! - [`record`]: the MCAP recording, its channels, writer and reader, and
//!   the one description of a safety event;
//! - [`profile`]: profiles, the registry of plugins and worlds, and the
//!   resolution of a profile into what a run builds;
//! - [`run`]: the run session, the virtual-time and real-time runners, the
//!   device set, the operator, and the paper's per-step scores.

pub mod plugin;
pub mod profile;
pub mod record;
pub mod run;
pub mod transport;

pub use plugin::fault::{FaultError, FaultSpec, FaultTarget, Injection};
pub use plugin::params::{ParamError, ParamSchema, ParamSpec, ParamType};
pub use profile::registry::{
    BodyMotion, BuildContext, DeviceKind, Plugin, PluginInfo, Registry, SharedResources,
};
pub use profile::world::{World, WorldError, WorldTable};
pub use profile::{DeviceSection, LiveSection, Mismatch, Profile, ProfileDocument, ProfileError};
pub use record::{RecordMode, RecordSink, RecordStats, Recorder, TickEvents, TickView};
pub use run::devices::Devices;
pub use run::operator::Operator;
pub use run::real_time::{RealTimeConfig, RealTimeRun, run_real_time};
pub use run::score::{RunScore, StepScorer};
pub use run::session::{Pacing, RunFailure, RunReport, RunWorld, WorldPlugin, run_session};
pub use run::step::TickObserver;
pub use run::virtual_time::{VirtualConfig, VirtualRun, run_virtual};
pub use transport::clock::RunClock;
