//! The operator's hand on a running session (docs/design.md §6): stop it,
//! re-arm the controller after a fault, change the mode and gains, mark a
//! moment, and watch it (taps: queues that see every message the recorder
//! sees). Both runners read it once per tick without blocking: whatever
//! talks to the operator (a terminal, a signal handler, a live server, a
//! test) sets its flags and queues from any thread, and the control loop
//! takes them with atomics and `try_lock` only, never waiting and never
//! allocating.

pub use crate::record::OperatorNote;
use crate::record::RecordSink;
use exohal_core::AssistSettings;
use exohal_core::control::FaultSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Most operator notes waiting to be recorded; more are refused (a client
/// flooding requests changes nothing in the control loop).
pub const MAX_PENDING_NOTES: usize = 256;

/// Most notes one tick records (two messages each), so that a flood never
/// fills the recorder's queue, which would drop ticks.
pub const NOTES_PER_TICK: usize = 4;

/// Requests to a run, shared between the run and whoever makes them.
#[derive(Clone, Debug, Default)]
pub struct Operator {
    stop: Arc<AtomicBool>,
    latch: Arc<AtomicBool>,
    rearm: Arc<AtomicBool>,
    shared: Arc<Shared>,
}

#[derive(Debug, Default)]
struct Shared {
    /// A change of mode and gains waiting for the next tick.
    assist: Mutex<Option<AssistSettings>>,
    assist_pending: AtomicBool,
    /// Notes waiting for the next tick (shared, so that handing one to
    /// several queues allocates nothing in the control loop).
    notes: Mutex<Vec<Arc<OperatorNote>>>,
    notes_pending: AtomicBool,
    /// Re-arm requests made and answered, and the faults that refused the
    /// last one answered (0: it was accepted).
    rearms_asked: AtomicU64,
    rearms_answered: AtomicU64,
    rearm_refused_by: AtomicU64,
    /// Queues that see every message.
    taps: Mutex<Vec<RecordSink>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// How a re-arm request came out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RearmOutcome {
    /// The controller is armed.
    Armed,
    /// Refused: these faults are still present.
    Refused(FaultSet),
    /// The run did not answer in time (it has ended, or is stopping).
    NoAnswer,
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

    /// Latches zero assistance as a fault does, and the run goes on
    /// (recording, live view): the runner reports an external fault at its
    /// next tick, the motors ramp to zero and are released, and
    /// [`Operator::rearm`] re-arms unless a fault is present (the live
    /// view's `/stop`, the terminal's `stop`). Ending the run stays with its
    /// duration and [`Operator::stop`].
    pub fn latch(&self) {
        self.latch.store(true, Ordering::Relaxed);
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
        self.shared.rearms_asked.fetch_add(1, Ordering::Relaxed);
        self.rearm.store(true, Ordering::Relaxed);
    }

    /// [`Operator::rearm`], then waits up to `timeout` for the run to
    /// answer.
    pub fn rearm_and_wait(&self, timeout: Duration) -> RearmOutcome {
        self.rearm();
        let asked = self.shared.rearms_asked.load(Ordering::Relaxed);
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if self.shared.rearms_answered.load(Ordering::Acquire) >= asked {
                let refused = self.shared.rearm_refused_by.load(Ordering::Relaxed);
                return match refused {
                    0 => RearmOutcome::Armed,
                    bits => RearmOutcome::Refused(FaultSet(bits as u32)),
                };
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        RearmOutcome::NoAnswer
    }

    /// Takes a pending re-arm request (the runners' side).
    pub fn take_rearm(&self) -> bool {
        self.rearm.swap(false, Ordering::Relaxed)
    }

    /// Says how the re-arm request taken last came out (the runners' side):
    /// `Err` with the faults that refused it.
    pub fn answer_rearm(&self, result: Result<(), FaultSet>) {
        let refused = match result {
            Ok(()) => 0,
            Err(faults) => u64::from(faults.0.max(1)),
        };
        self.shared
            .rearm_refused_by
            .store(refused, Ordering::Relaxed);
        let asked = self.shared.rearms_asked.load(Ordering::Relaxed);
        self.shared.rearms_answered.store(asked, Ordering::Release);
    }

    /// Asks for `settings` (mode and gains) from the next tick on; each leg
    /// applies them at its next step start. A later request replaces one
    /// not yet taken.
    pub fn set_assist(&self, settings: AssistSettings) {
        *lock(&self.shared.assist) = Some(settings);
        self.shared.assist_pending.store(true, Ordering::Release);
    }

    /// Takes a pending change of mode and gains (the runners' side): one
    /// atomic load when there is none; never waits (a request being written
    /// is taken at the next tick).
    pub fn take_assist(&self) -> Option<AssistSettings> {
        if !self.shared.assist_pending.load(Ordering::Acquire) {
            return None;
        }
        let mut pending = self.shared.assist.try_lock().ok()?;
        self.shared.assist_pending.store(false, Ordering::Relaxed);
        pending.take()
    }

    /// Queues `note` for the run to record at its next tick. Refused (false)
    /// when [`MAX_PENDING_NOTES`] are already waiting.
    pub fn note(&self, note: OperatorNote) -> bool {
        let mut notes = lock(&self.shared.notes);
        if notes.len() >= MAX_PENDING_NOTES {
            return false;
        }
        notes.push(Arc::new(note));
        self.shared.notes_pending.store(true, Ordering::Release);
        true
    }

    /// Hands the oldest queued notes, at most [`NOTES_PER_TICK`], to `each`
    /// (the runners' side, once a tick): one atomic load when there is
    /// none; never waits, never allocates.
    pub fn drain_notes(&self, each: &mut dyn FnMut(Arc<OperatorNote>)) {
        if !self.shared.notes_pending.load(Ordering::Acquire) {
            return;
        }
        let Ok(mut notes) = self.shared.notes.try_lock() else {
            return;
        };
        let taken = notes.len().min(NOTES_PER_TICK);
        for note in notes.drain(..taken) {
            each(note);
        }
        if notes.is_empty() {
            self.shared.notes_pending.store(false, Ordering::Relaxed);
        }
    }

    /// Adds a queue that sees every message the run records (whether or not
    /// it records): a live server's. Taken when the run starts.
    pub fn add_tap(&self, sink: RecordSink) {
        lock(&self.shared.taps).push(sink);
    }

    /// The taps added so far (the session's side, once, before the run).
    pub fn taps(&self) -> Vec<RecordSink> {
        lock(&self.shared.taps).clone()
    }

    /// Handles one line an operator typed: `arm` re-arms, `stop` latches
    /// zero assistance ([`Operator::latch`]), `end` ends the run as Ctrl-C
    /// does.
    /// Returns whether the line was a command.
    pub fn command(&self, line: &str) -> bool {
        match line.trim() {
            "arm" => self.rearm(),
            "stop" => self.latch(),
            "end" => self.stop(),
            _ => return false,
        }
        true
    }
}

/// Before a tick (both runners): an operator's stop. [`Operator::stop`]
/// ends the run (`interrupted`, once); [`Operator::latch`] only latches. Both
/// report an external fault, which the tick's events record, so that a
/// re-run reports it at the same tick.
pub(crate) fn take_stops(
    operator: &Operator,
    controller: &mut exohal_core::Controller,
    interrupted: &mut bool,
    events: &mut crate::record::TickEvents,
) {
    let ending = operator.stop_requested() && !*interrupted;
    let latched = operator.latch.swap(false, Ordering::Relaxed);
    if ending {
        *interrupted = true;
    }
    if ending || latched {
        controller.report_external_fault();
        events.external_fault = true;
    }
}

/// Before a tick (both runners): a pending change of mode and gains goes to
/// the controller and into the tick's events, so that the recording holds it
/// at the tick it was made and a re-run makes it at the same one.
pub(crate) fn apply_assist(
    operator: &Operator,
    controller: &mut exohal_core::Controller,
    events: &mut crate::record::TickEvents,
) {
    if let Some(settings) = operator.take_assist()
        && controller.set_assist(settings).is_ok()
    {
        events.assist = Some(settings);
    }
}

/// After a tick (both runners): arms until the first arming succeeds, then
/// takes an operator's re-arm request and answers it; a stopped run answers
/// with the external fault that stopped it.
pub(crate) fn arm_after_tick(
    operator: &Operator,
    controller: &mut exohal_core::Controller,
    armed: &mut bool,
    interrupted: bool,
    events: &mut crate::record::TickEvents,
) {
    if !*armed {
        *armed = controller.arm().is_ok();
        events.arm = true;
    } else if operator.take_rearm() {
        if interrupted {
            let mut stopped = FaultSet::EMPTY;
            stopped.insert(exohal_core::control::Fault {
                kind: exohal_core::control::FaultKind::External,
                leg: None,
            });
            operator.answer_rearm(Err(stopped));
        } else {
            operator.answer_rearm(controller.arm());
            events.arm = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_core::Mode;
    use exohal_core::assist::AssistGains;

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
        // `stop` latches and the run goes on; `end` ends it.
        assert!(operator.command("stop"));
        assert!(!runner.stop_requested());
        assert!(runner.latch.swap(false, Ordering::Relaxed));
        assert!(operator.command("end"));
        assert!(runner.stop_requested());
    }

    #[test]
    fn a_change_is_taken_once_and_the_latest_wins() {
        let operator = Operator::new();
        let runner = operator.clone();
        assert_eq!(runner.take_assist(), None);
        let mut settings = AssistSettings {
            mode: Mode::VisionOn,
            gains: AssistGains::default(),
        };
        operator.set_assist(settings);
        settings.mode = Mode::ExoOff;
        operator.set_assist(settings);
        assert_eq!(runner.take_assist(), Some(settings));
        assert_eq!(runner.take_assist(), None);
    }

    #[test]
    fn notes_drain_in_order_and_a_flood_is_bounded() {
        let operator = Operator::new();
        let note = |i: usize| OperatorNote {
            kind: "mark",
            action: format!("{i}"),
            client: None,
            log: None,
        };
        for i in 0..MAX_PENDING_NOTES {
            assert!(operator.note(note(i)));
        }
        assert!(!operator.note(note(999)), "the queue is bounded");
        let mut seen = Vec::new();
        operator.drain_notes(&mut |n| seen.push(n.action.clone()));
        assert_eq!(seen, ["0", "1", "2", "3"], "a few per tick, oldest first");
        for _ in 0..MAX_PENDING_NOTES {
            operator.drain_notes(&mut |n| seen.push(n.action.clone()));
        }
        assert_eq!(seen.len(), MAX_PENDING_NOTES);
        assert_eq!(seen.last().map(String::as_str), Some("255"));
        let mut again = 0;
        operator.drain_notes(&mut |_| again += 1);
        assert_eq!(again, 0);
    }

    #[test]
    fn a_rearm_waits_for_the_runs_answer() {
        let operator = Operator::new();
        let runner = operator.clone();
        let answering = std::thread::spawn(move || {
            while !runner.take_rearm() {
                std::thread::sleep(Duration::from_millis(1));
            }
            runner.answer_rearm(Err(FaultSet(4)));
        });
        assert_eq!(
            operator.rearm_and_wait(Duration::from_secs(10)),
            RearmOutcome::Refused(FaultSet(4))
        );
        answering.join().unwrap();
        assert_eq!(
            operator.rearm_and_wait(Duration::from_millis(20)),
            RearmOutcome::NoAnswer,
            "nobody takes this one"
        );
    }
}
