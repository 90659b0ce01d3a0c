//! How drivers reach their devices: serial ports and pseudo-terminals
//! ([`serial`]), classic CAN frames and candump logs ([`can`]), the CAN
//! transport and an in-process bus with faults ([`can_bus`]), kernel CAN
//! interfaces ([`socketcan`]) and slcan adapters ([`slcan`]), the run's
//! clock for real drivers ([`clock`]), and reading text that may be
//! hostile ([`input`]). The bottom of hal: it builds on nothing else of it.

pub mod can;
pub mod can_bus;
pub mod clock;
pub mod input;
pub mod serial;
pub mod slcan;
pub mod socketcan;
