//! # exohal-core
//!
//! The pure heart of exohal: the types every crate shares, the device traits
//! that backends implement, and the control law of the paper
//! (`../shared/paper/hip-exosuit-vision.tex`, section "Real-Time Control
//! Framework", Eqs. 1-10).
//!
//! The pipeline of one leg, in the order [`controller::Controller::tick`] runs it:
//!
//! ```text
//! hip angle θ ─▶ gait::oscillator (Eqs. 1-5) ─▶ gait::phase (Eqs. 6-8) ─▶ φ, step starts
//! classifications ─▶ assist::vote (Eq. 10) ─▶ gain M at each step start
//! φ, M ─▶ assist::reference (Eq. 9) ─▶ θr ─▶ assist::spline ─▶ θref ─▶ control::pid ─▶ motor velocity
//! control::safety supervises all of it and ramps the assistance to zero on any fault.
//! ```
//!
//! **Invariants.** No I/O, no threads, no OS types, no `unsafe`. Time is `u64`
//! monotonic nanoseconds passed in by the caller. Inside, every quantity is SI
//! (rad, rad/s, s). [`controller::Controller::tick`] never allocates and never
//! panics, whatever it is fed (non-finite values included).

#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod angle;
pub mod assist;
pub mod config;
pub mod confusion;
pub mod control;
pub mod controller;
pub mod device;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod gait;
pub mod types;

pub use controller::{
    AssistRejected, AssistSettings, Controller, ControllerConfig, LegTelemetry, TickInput,
    TickOutput,
};
pub use device::{Camera, Classifier, ClassifierEngine, DeviceError, ErrorKind, Imu, Motor};
pub use types::{
    CalibrationStatus, Classification, Frame, FrameDefect, ImuSample, Leg, Mode, MotorCommand,
    MotorFault, MotorState, PixelFormat, SentCommand, Terrain, TimeNs, TruthChange, TruthChanges,
    UnknownName,
};
