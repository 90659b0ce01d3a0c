//! # exohal-sim
//!
//! The simulated world the `sim` profile runs in: the paper's path
//! ([`path`]), hip kinematics per terrain ([`kinematics`]) and a walker along
//! the path ([`walker`]). Pure and seeded: the same seed walks the same walk.

pub mod kinematics;
pub mod path;
pub mod walker;

pub use path::{Path, Segment};
pub use walker::{Stop, Walker, WalkerConfig, WalkerSample};
