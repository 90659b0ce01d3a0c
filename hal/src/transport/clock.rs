//! The run's clock for drivers of real devices.
//!
//! Tick times are nanoseconds since the run started. A driver that reads its
//! device on its own thread stamps each sample with the OS's monotonic clock
//! when it arrives ([`monotonic_ns`]) and turns that into run time when the
//! control loop takes it ([`RunClock::to_run_ns`]): the real-time runner sets
//! the origin when its first deadline is due, after every device has been
//! brought up.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// `CLOCK_MONOTONIC` now, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The origin of the run's time, shared by the runner and the drivers.
#[derive(Clone, Debug, Default)]
pub struct RunClock {
    origin_ns: Arc<AtomicU64>,
    started: Arc<std::sync::atomic::AtomicBool>,
}

impl RunClock {
    /// A clock whose origin is now, running from now (a runner may move
    /// the origin to its start).
    pub fn new() -> Self {
        let clock = Self::default();
        clock.set_origin(monotonic_ns());
        clock
    }

    /// A run's clock: its origin is now, but it is not running until the
    /// runner sets the origin at its first deadline ([`RunClock::running_ns`]
    /// is `None` until then), so that nothing timed on it happens while the
    /// devices start.
    pub fn for_run() -> Self {
        let clock = Self::default();
        clock.origin_ns.store(monotonic_ns(), Ordering::Release);
        clock
    }

    /// Sets the run's start, on the monotonic clock.
    pub fn set_origin(&self, origin_ns: u64) {
        self.origin_ns.store(origin_ns, Ordering::Release);
        self.started.store(true, Ordering::Release);
    }

    /// The run time now, once a runner has set the origin ([`None`] while
    /// the devices are still starting): what injected faults are timed by.
    pub fn running_ns(&self) -> Option<u64> {
        self.started.load(Ordering::Acquire).then(|| self.now_ns())
    }

    /// The run time of a monotonic timestamp (0 for anything before the
    /// run started).
    pub fn to_run_ns(&self, monotonic: u64) -> u64 {
        monotonic.saturating_sub(self.origin_ns.load(Ordering::Acquire))
    }

    /// The run time now.
    pub fn now_ns(&self) -> u64 {
        self.to_run_ns(monotonic_ns())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_time_counts_from_the_origin_and_never_goes_negative() {
        let clock = RunClock::new();
        clock.set_origin(1_000);
        assert_eq!(clock.to_run_ns(1_500), 500);
        assert_eq!(clock.to_run_ns(900), 0);
        let copy = clock.clone();
        clock.set_origin(2_000);
        assert_eq!(copy.to_run_ns(2_500), 500, "clones share the origin");
    }
}
