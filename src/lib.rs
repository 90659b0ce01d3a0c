//! exohal: the command-line tool's library half, what the binary, the
//! tests and the fuzz targets share: the built-in plugins ([`builtin`]) and
//! the fuzz bodies that need them. Everything else a command does lives in
//! the crate of its subject; `src/commands/` is each command's arguments
//! and what it prints.

pub mod builtin;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
