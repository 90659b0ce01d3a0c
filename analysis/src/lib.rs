//! # exohal-analysis
//!
//! What a recording says once the run is over, as the paper measures it:
//! [`classify`] (a classifier plugin over a folder of pictures, `exohal
//! classify`), [`phase`] (the gait-phase estimator over a recorded hip angle, `exohal
//! phase`), [`vote`] (the decision stage over a classifier's per-frame
//! outputs, `exohal vote`), [`eval`] (per-step precision with the confusion matrix, transition
//! accuracy, per-frame precision, per segment the steps, cadence, peak
//! swing velocity and [`sparc`], and with gas-analyser data the net
//! metabolic power and cost of transport), [`study`] (many recordings, each
//! on its own core, pooled), [`table`] (tidy Parquet tables of steps and
//! runs), [`plots`], and [`replay`] (a recording re-run and checked bit for
//! bit, or re-classified counterfactually). The per-step score itself is
//! hal's (`exohal_hal::run::score`, `exohal_hal::run::report`): a run reports it live.
//! Everything reads a recording forward once, whatever its length;
//! [`error::AnalysisError`] says why something could not be analysed.

pub mod classify;
pub mod error;
pub mod error_model;
pub mod eval;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod phase;
pub mod plots;
pub mod replay;
pub mod sparc;
pub mod study;
pub mod table;
pub mod vote;

pub use error::AnalysisError;
