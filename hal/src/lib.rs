//! # exohal-hal
//!
//! The runtime between the pure control law (`exohal-core`) and the devices:
//! the runners that drive a [`Controller`](exohal_core::Controller) with a
//! set of [`Devices`], and the scoring of a run as the paper scores it
//! ([`score`], [`report`]): the run session that builds a profile's world,
//! devices, faults and recorder and runs them ([`session`]), steered by an
//! [`Operator`], the plugin registry ([`registry`]), the profiles
//! ([`profile`]), the virtual-time and real-time runners ([`virtual_time`],
//! [`real_time`]), the MCAP recorder ([`record`]), the serial transport
//! ([`serial`]), CAN frames and candump logs ([`can`]), the CAN transport and an
//! in-process bus with faults ([`can_bus`]), slcan adapters ([`slcan`]), kernel CAN interfaces ([`socketcan`]) and the run's clock
//! for real drivers ([`clock`]).

pub mod can;
pub mod can_bus;
pub mod clock;
pub mod devices;
pub mod dynamic;
pub mod inject;
pub mod input;
pub mod operator;
pub mod params;
pub mod plugin;
pub mod profile;
pub mod real_time;
pub mod record;
pub mod recording;
pub mod registry;
pub mod report;
pub mod resolve;
pub mod score;
pub mod serial;
pub mod session;
pub mod slcan;
pub mod socketcan;
pub mod virtual_time;
pub mod world;

pub use clock::RunClock;
pub use devices::Devices;
pub use inject::{FaultError, FaultSpec, FaultTarget, Injection};
pub use operator::Operator;
pub use params::{ParamError, ParamSchema, ParamSpec, ParamType};
pub use profile::{DeviceSection, LiveSection, Mismatch, Profile, ProfileDocument, ProfileError};
pub use real_time::{RealTimeConfig, RealTimeRun, run_real_time};
pub use record::{RecordMode, RecordSink, RecordStats, Recorder, TickEvents, TickView};
pub use registry::{
    BodyMotion, BuildContext, DeviceKind, Plugin, PluginInfo, Registry, SharedResources,
};
pub use score::{RunScore, StepScorer};
pub use session::{Pacing, RunFailure, RunReport, RunWorld, WorldPlugin, run_session};
pub use virtual_time::{VirtualConfig, VirtualRun, World, run_virtual};
pub use world::WorldError;
