//! # exohal-bno055
//!
//! The Bosch BNO055 over its UART protocol: the register map
//! ([`registers`]), the framing ([`protocol`]), register access with
//! retries and resynchronisation ([`client`]), bring-up and sampling
//! ([`sensor`]), the thigh's hip angle from the orientation ([`mounting`]),
//! the `Imu` driver with its reader thread ([`driver`]), a wire-level
//! emulator ([`emulator`]) and the `bno055` plugin ([`plugin`]).

pub mod client;
pub mod driver;
pub mod emulator;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod mounting;
pub mod plugin;
pub mod probe;
pub mod protocol;
pub mod registers;
pub mod remap;
pub mod sensor;

pub use plugin::Bno055Plugin;
