//! The operator's hand on a running session: stop it, re-arm the controller
//! after a fault (docs/design.md §6). Both runners read it once per tick,
//! without blocking: whatever talks to the operator (a terminal, a signal
//! handler, a live console, a test) only sets its flags, from any thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Requests to a run, shared between the run and whoever makes them.
#[derive(Clone, Debug, Default)]
pub struct Operator {
    stop: Arc<AtomicBool>,
    rearm: Arc<AtomicBool>,
}

impl Operator {
    /// An operator with nothing asked yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ends the run: the runner reports an external fault, ramps the
    /// assistance to zero, releases and stops the motors, and returns with
    /// the run marked interrupted.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether [`Operator::stop`] was asked for.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The flag [`Operator::stop`] sets, for a signal handler to set
    /// (`signal_hook::flag::register`).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Asks to re-arm the controller after a fault. The runner takes the
    /// request at its next tick; the supervisor refuses it while a fault is
    /// still present, and the request is then spent (ask again once the
    /// fault has cleared).
    pub fn rearm(&self) {
        self.rearm.store(true, Ordering::Relaxed);
    }

    /// Takes a pending re-arm request (the runners' side).
    pub fn take_rearm(&self) -> bool {
        self.rearm.swap(false, Ordering::Relaxed)
    }

    /// Handles one line an operator typed: `arm` re-arms, `stop` stops.
    /// Returns whether the line was a command.
    pub fn command(&self, line: &str) -> bool {
        match line.trim() {
            "arm" => self.rearm(),
            "stop" => self.stop(),
            _ => return false,
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_set_the_flags_a_clone_shares_and_a_rearm_is_taken_once() {
        let operator = Operator::new();
        let runner = operator.clone();
        assert!(!operator.command("armed"));
        assert!(!runner.take_rearm());
        assert!(operator.command(" arm\n"));
        assert!(runner.take_rearm());
        assert!(!runner.take_rearm(), "a request is taken once");
        assert!(!runner.stop_requested());
        assert!(operator.command("stop"));
        assert!(runner.stop_requested());
    }
}
