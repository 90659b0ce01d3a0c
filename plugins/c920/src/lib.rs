//! # exohal-c920
//!
//! Cameras for exohal: the Logitech C920 over V4L2 and any folder of
//! images. Frame decoding and fitting to the classifier's input are
//! `exohal-frames`, which the classifier shares.

pub mod caps;
pub mod device;
pub mod folder;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod plugin;
pub mod probe;
