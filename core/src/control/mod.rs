//! The low-level controller: the PID that turns position error into a motor
//! velocity, and the safety supervisor above everything.

pub mod pid;
pub mod safety;
pub mod standing;

pub use pid::{Pid, PidConfig, PidTerms};
pub use safety::{
    Fault, FaultKind, FaultSet, LoosenedBound, SafetyConfig, SafetyState, SafetySupervisor,
    SafetyTelemetry,
};
