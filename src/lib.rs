//! exohal: the command-line tool's library half. The binary in `main.rs` is
//! a thin clap front over these modules, so tests and fuzz targets call the
//! same code the CLI runs.

pub mod ak60_cli;
pub mod bno055_cli;
pub mod builtin;
pub mod camera_cli;
pub mod dataset;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod input;
pub mod phase_csv;
pub mod plugins_cli;
pub mod train_cli;
