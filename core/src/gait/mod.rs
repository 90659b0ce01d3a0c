//! Gait phase estimation from one leg's hip flexion angle: adaptive
//! oscillators (paper Eqs. 1-5) and the step-aligned phase (Eqs. 6-8).

pub mod extension;
pub mod oscillator;
pub mod phase;

pub use extension::ExtensionDetector;
pub use oscillator::{AdaptiveOscillator, OscillatorConfig, OscillatorUpdate, SampleRejected};
pub use phase::{PhaseConfig, PhaseEstimator, PhaseUpdate, PsiMode};
