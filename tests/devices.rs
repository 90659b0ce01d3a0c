//! The real drivers against their wire-level emulators, the camera, the
//! fault matrix, and the paper's protocol end to end.
//!
//! The root integration tests are a few binaries of many modules (one
//! link each); a new test file joins one of them as a module.

mod common;

mod ak60;
mod bno055;
mod camera;
mod faults;
mod protocol;
