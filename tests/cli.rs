//! The command line on simulated and recorded data: `exohal run`, `phase`,
//! `vote`, `eval`, `replay`, `train`, the shipped classifier, the docs.
//!
//! The root integration tests are a few binaries of many modules (one
//! link each); a new test file joins one of them as a module.

mod common;

mod anywhere;
mod candle;
mod cli_phase;
mod cli_run;
mod docs;
mod eval;
mod fuzz_corpus;
mod modules;
mod phase_real;
mod pre_change;
mod record;
mod study;
mod train;
mod vote;
