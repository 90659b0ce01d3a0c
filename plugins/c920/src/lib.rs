//! # exohal-c920
//!
//! Cameras for exohal: the Logitech C920 over V4L2 and any folder of
//! images. Frame decoding ([`mjpeg`], [`yuyv`]) and fitting to the
//! classifier's input ([`resize`]) are pure and shared by both.

pub mod caps;
pub mod device;
pub mod folder;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod mjpeg;
pub mod plugin;
pub mod resize;
pub mod yuyv;
