//! Running a profile: the run session ([`session`]: the world, the
//! devices, faults, the recorder and the operator's taps, either runner,
//! one report), the runners ([`virtual_time`], [`real_time`]), the control
//! tick both make and its observer ([`step`]), what else they share
//! ([`runner`]), the device set ([`devices`]), the operator
//! ([`operator`]), camera and classifier faults ([`inject`]), and the
//! paper's per-step scores ([`score`], [`report`]). The top of hal.

pub mod devices;
pub mod inject;
pub mod operator;
pub mod real_time;
pub mod report;
pub mod runner;
pub mod score;
pub mod session;
pub mod step;
pub mod virtual_time;
