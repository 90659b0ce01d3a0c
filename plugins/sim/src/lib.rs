//! # exohal-sim
//!
//! The simulated world the `sim` profile runs in: the paper's path
//! ([`path`]), hip kinematics per terrain ([`kinematics`]) and a walker along
//! the path ([`walker`]), and the devices that read that world
//! ([`devices`]: thigh IMUs, a camera looking ahead, motors). Seeded: the same
//! seed walks the same walk.

pub mod devices;
pub mod kinematics;
pub mod path;
pub mod plugin;
pub mod render;
pub mod synth;
pub mod walker;

pub use devices::{Renderer, SharedWorld, SimCamera, SimImu, SimMotor, SimMotorConfig, SimWorld};
pub use path::{Path, Segment};
pub use plugin::{SimBody, SimPlugin, SimRunWorld, SimWorldPlugin, WallClockBody, WorldConfig};
pub use walker::{PaceChange, Stop, Walker, WalkerConfig, WalkerSample};
