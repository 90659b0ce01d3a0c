//! What the session watches of each tick, whichever runner makes it: the
//! recorder's and the taps' tick, the operator's notes, the per-step score,
//! the share of the run done, each leg's tracking error, the safety events
//! (faults, re-arms, vision lost and restored, the recording stopping) and
//! the stretches of zero assistance that time an injected fault. Room for
//! every list is made before the run: the control loop never allocates.

use super::report::{NotedEvent, note};
use crate::record::{SafetyEvent, Sinks, TickView};
use crate::run::operator::Operator;
use crate::run::score::{RunScore, StepScorer};
use crate::run::step::TickObserver;
use exohal_core::control::SafetyState;
use exohal_core::{SentCommand, TickOutput};

/// The session's [`TickObserver`].
pub(super) struct SessionObserver<'s> {
    sinks: &'s Sinks,
    operator: &'s Operator,
    progress: Progress<'s>,
    scorer: StepScorer,
    tracking: Tracking,
    safety: SafetyLog,
    zero: ZeroSpans,
    /// Classifications the controller rejected (stale, out of order).
    rejected: u64,
    last_tick_ns: u64,
}

/// What the session observed, once the run is over.
pub(super) struct Observed {
    /// The per-step score (the run's decision rule).
    pub(super) score: RunScore,
    /// The score under the paper's vote, where the run decided otherwise.
    pub(super) paper_score: Option<RunScore>,
    /// Each leg's RMS of θr − θm while assisting, rad.
    pub(super) tracking_rms_rad: [f64; 2],
    /// The safety events, in order.
    pub(super) events: Vec<NotedEvent>,
    /// Classifications the controller rejected.
    pub(super) rejected: u64,
    /// Each stretch of zero assistance, (start, end) ns; `u64::MAX` for
    /// one that lasted to the end.
    pub(super) zero_spans: Vec<(u64, u64)>,
    /// The last tick's time, ns.
    pub(super) last_tick_ns: u64,
}

/// The share of the run done, told now and then (once a second of run
/// time) to the session's caller.
pub(super) struct Progress<'s> {
    /// The run's duration, ns, when the profile sets one.
    pub(super) duration_ns: Option<f64>,
    /// Else the world's share done at a run time.
    pub(super) world_done: Box<dyn Fn(u64) -> f64>,
    /// Who is told (it must not block).
    pub(super) tell: &'s mut dyn FnMut(f64),
}

impl Progress<'_> {
    fn observe(&mut self, t_ns: u64) {
        if t_ns % 1_000_000_000 < 10_000_000 {
            let share = match self.duration_ns {
                Some(d) => t_ns as f64 / d,
                None => (self.world_done)(t_ns),
            };
            (self.tell)(share.clamp(0.0, 1.0));
        }
    }
}

/// Each leg's sum of squared tracking errors while assisting, and its count.
#[derive(Default)]
struct Tracking([(f64, u64); 2]);

impl Tracking {
    fn observe(&mut self, out: &TickOutput) {
        for (i, leg) in out.legs.iter().enumerate() {
            if !out.commands[i].is_release() {
                let e = leg.theta_ref_rad - leg.motor_position_rad;
                self.0[i].0 += e * e;
                self.0[i].1 += 1;
            }
        }
    }

    fn rms_rad(&self) -> [f64; 2] {
        self.0
            .map(|(sum, n)| if n > 0 { (sum / n as f64).sqrt() } else { 0.0 })
    }
}

/// The run's safety events, sent to the sinks as they happen and kept for
/// the summary.
struct SafetyLog {
    events: Vec<NotedEvent>,
    previous_state: Option<SafetyState>,
    /// The event whose faults stopped assistance, until it reaches zero.
    awaiting_zero: Option<usize>,
    /// Whether vision is there: unknown until it first is, or until it
    /// never started.
    vision_ok: Option<bool>,
    first_tick_ns: Option<u64>,
    /// How long vision may take to start (the classifier timeout), ns.
    never_started_ns: u64,
    recording_stopped: bool,
}

impl SafetyLog {
    /// Sends `event` to the sinks and keeps it; returns where it went.
    fn record(&mut self, sinks: &Sinks, event: SafetyEvent) -> Option<usize> {
        sinks.safety_event(&event);
        note(&mut self.events, event)
    }

    /// A re-arm, and new faults (those that stop assistance await zero).
    fn observe_state(&mut self, sinks: &Sinks, out: &TickOutput) {
        if self.previous_state == Some(SafetyState::Released)
            && out.safety.state == SafetyState::Active
        {
            self.record(sinks, SafetyEvent::Rearmed(out.t_ns));
        }
        if !out.safety.new.is_empty() {
            let event = SafetyEvent::Faults {
                t_ns: out.t_ns,
                faults: out.safety.new,
                state: out.safety.state,
                before: self.previous_state,
            };
            let at = self.record(sinks, event);
            if self.previous_state == Some(SafetyState::Active) {
                self.awaiting_zero = at;
            }
        }
        self.previous_state = Some(out.safety.state);
    }

    /// Assistance is zero at `t_ns`: the faults that stopped it reached it.
    fn reached_zero(&mut self, t_ns: u64) {
        if let Some(noted) = self
            .awaiting_zero
            .take()
            .and_then(|i| self.events.get_mut(i))
        {
            noted.zero_ns = Some(t_ns);
        }
    }

    /// Vision is lost once it had been there, and restored after that;
    /// vision that is not there a classifier timeout after the first tick
    /// never started, and is lost too.
    fn observe_vision(&mut self, sinks: &Sinks, out: &TickOutput) {
        let first_ns = *self.first_tick_ns.get_or_insert(out.t_ns);
        match (self.vision_ok, out.safety.vision_ok) {
            (None, true) => self.vision_ok = Some(true),
            (None, false) if out.t_ns.saturating_sub(first_ns) >= self.never_started_ns => {
                self.vision_ok = Some(false);
                self.record(sinks, SafetyEvent::VisionNeverStarted(out.t_ns));
            }
            (Some(was), now) if was != now => {
                self.vision_ok = Some(now);
                let event = if now {
                    SafetyEvent::VisionRestored(out.t_ns)
                } else {
                    SafetyEvent::VisionLost(out.t_ns)
                };
                self.record(sinks, event);
            }
            _ => {}
        }
    }

    /// The recording stopped (a full disk): kept for the summary, not sent
    /// to the recording that stopped.
    fn observe_recording(&mut self, sinks: &Sinks, t_ns: u64) {
        if !self.recording_stopped && sinks.recording_failed() {
            self.recording_stopped = true;
            note(&mut self.events, SafetyEvent::RecordingStopped(t_ns));
        }
    }
}

/// Each stretch of zero assistance (every motor released, or sent
/// nothing), for the injected faults' time to zero; a re-arm after one
/// ends it.
struct ZeroSpans {
    spans: Vec<(u64, u64)>,
    since: Option<u64>,
}

impl ZeroSpans {
    /// Whether assistance is zero at `t_ns`, given what was sent.
    fn observe(&mut self, sent: &[Option<SentCommand>; 2], t_ns: u64) -> bool {
        let zero = sent.iter().all(|s| s.is_none_or(|c| c.is_release()));
        match (zero, self.since.is_some()) {
            (true, false) if self.spans.len() < self.spans.capacity() => {
                self.spans.push((t_ns, u64::MAX));
            }
            (false, true) => {
                if let Some(span) = self.spans.last_mut() {
                    span.1 = t_ns;
                }
            }
            _ => {}
        }
        if zero {
            self.since.get_or_insert(t_ns);
        } else {
            self.since = None;
        }
        zero
    }
}

impl<'s> SessionObserver<'s> {
    /// Before the run: room for 4096 safety events and 1024 stretches of
    /// zero assistance. Vision that has not started `never_started_ns`
    /// after the first tick is lost.
    pub(super) fn new(
        sinks: &'s Sinks,
        operator: &'s Operator,
        progress: Progress<'s>,
        never_started_ns: u64,
    ) -> Self {
        Self {
            sinks,
            operator,
            progress,
            scorer: StepScorer::new(),
            tracking: Tracking::default(),
            safety: SafetyLog {
                events: Vec::with_capacity(4096),
                previous_state: None,
                awaiting_zero: None,
                vision_ok: None,
                first_tick_ns: None,
                never_started_ns,
                recording_stopped: false,
            },
            zero: ZeroSpans {
                spans: Vec::with_capacity(1024),
                since: None,
            },
            rejected: 0,
            last_tick_ns: 0,
        }
    }

    /// What was observed, the run over.
    pub(super) fn finish(self) -> Observed {
        Observed {
            score: self.scorer.score(),
            paper_score: self.scorer.paper_score(),
            tracking_rms_rad: self.tracking.rms_rad(),
            events: self.safety.events,
            rejected: self.rejected,
            zero_spans: self.zero.spans,
            last_tick_ns: self.last_tick_ns,
        }
    }
}

impl TickObserver for SessionObserver<'_> {
    fn observe(&mut self, view: &TickView<'_>) {
        let (out, truth) = (view.output, view.truth);
        let sinks = self.sinks;
        sinks.tick(view);
        // What the operator did since the last tick, recorded at this one.
        let safety = &mut self.safety;
        self.operator.drain_notes(&mut |n| {
            let event = SafetyEvent::Operator {
                t_ns: out.t_ns,
                note: n,
            };
            safety.record(sinks, event);
        });
        self.scorer.observe(out, truth);
        self.progress.observe(out.t_ns);
        self.rejected += u64::from(out.rejected_classifications);
        self.tracking.observe(out);
        self.safety.observe_state(sinks, out);
        if self.zero.observe(&view.sent, out.t_ns) {
            self.safety.reached_zero(out.t_ns);
        }
        self.safety.observe_vision(sinks, out);
        self.safety.observe_recording(sinks, out.t_ns);
        self.last_tick_ns = out.t_ns;
    }
}
