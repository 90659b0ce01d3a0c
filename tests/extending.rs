//! Extending exohal: plugin libraries through the C ABI, a new built-in
//! device, a new world's table, the run session as a library.
//!
//! The root integration tests are a few binaries of many modules (one
//! link each); a new test file joins one of them as a module.

mod common;

mod new_device;
mod new_world;
mod plugins;
mod session;
