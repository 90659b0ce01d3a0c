//! The queues a run feeds: [`RecordSink`] (cheap to clone, never
//! allocating in the control loop), [`Sinks`] (everything a run feeds) and
//! [`message_queue`], a second bounded queue for a tap such as a live server.

use super::*;

/// One control tick as a runner sees it.
#[derive(Clone, Copy, Debug)]
pub struct TickView<'a> {
    /// What the controller was given.
    pub input: &'a TickInput<'a>,
    /// What it answered.
    pub output: &'a TickOutput,
    /// The true terrain under each leg, when the world knows it.
    pub truth: [Option<Terrain>; 2],
    /// Distance walked along the path, m, when the world knows it.
    pub distance_m: Option<f64>,
    /// What the runner told the controller besides the input.
    pub events: TickEvents,
    /// What each motor's driver put on the wire this tick (`None`: nothing
    /// was sent).
    pub sent: [Option<SentCommand>; 2],
}

/// One tick's worth of messages, fixed size so that queueing it never
/// allocates.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TickEntry {
    pub(crate) imu: [Option<ImuSample>; 2],
    pub(crate) motor: [Option<MotorState>; 2],
    pub(crate) classifications: [Option<Classification>; MAX_CLASSIFICATIONS_PER_TICK],
    pub(crate) message: TickMessage,
    pub(crate) legs: [LegTelemetry; 2],
    pub(crate) commands: [MotorCommand; 2],
    pub(crate) sent: [Option<SentCommand>; 2],
}

impl Entry {
    pub(crate) fn log_time(&self) -> u64 {
        match self {
            Entry::Frame(frame) => frame.t_ns,
            Entry::Tick(tick) => tick.message.t_ns,
            Entry::Log { t_ns, .. } => *t_ns,
            Entry::Safety(event) => event.t_ns(),
        }
    }
}

// A tick is queued by value: boxing it would allocate in the control loop.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Entry {
    Frame(Frame),
    Tick(TickEntry),
    Log {
        t_ns: u64,
        level: LogLevel,
        message: String,
    },
    Safety(SafetyEvent),
}

/// The sending side of a recording: cheap to clone, one per thread that
/// records (the control loop, the vision thread).
#[derive(Clone, Debug)]
pub struct RecordSink {
    pub(crate) sender: SyncSender<Entry>,
    pub(crate) mode: RecordMode,
    pub(crate) dropped: Arc<AtomicU64>,
    pub(crate) failed: Arc<AtomicBool>,
    /// Frames closer than this to the last one queued are not queued (a
    /// live view's camera rate); 0 queues every frame.
    pub(crate) frame_interval_ns: u64,
    pub(crate) last_frame_ns: Arc<AtomicU64>,
}

/// Every queue a run feeds: the recorder's, when it records, and the
/// operator's taps (a live server). Each method hands the message to each;
/// none allocates but [`Sinks::log`] (the run's first and last lines).
#[derive(Clone, Debug, Default)]
pub struct Sinks {
    pub(crate) recorder: Option<RecordSink>,
    pub(crate) taps: Vec<RecordSink>,
}

impl Sinks {
    /// The recorder's sink (if any) and the taps.
    pub fn new(recorder: Option<RecordSink>, taps: Vec<RecordSink>) -> Self {
        Self { recorder, taps }
    }

    fn each(&self) -> impl Iterator<Item = &RecordSink> {
        self.recorder.iter().chain(&self.taps)
    }

    /// Whether any queue is fed (whether frames must be kept at all).
    pub fn any(&self) -> bool {
        self.recorder.is_some() || !self.taps.is_empty()
    }

    /// [`RecordSink::frame`] to each.
    pub fn frame(&self, frame: &Frame) {
        self.each().for_each(|s| s.frame(frame));
    }

    /// [`RecordSink::tick`] to each.
    pub fn tick(&self, view: &TickView<'_>) {
        self.each().for_each(|s| s.tick(view));
    }

    /// [`RecordSink::safety_event`] to each.
    pub fn safety_event(&self, event: &SafetyEvent) {
        self.each().for_each(|s| s.safety_event(event.clone()));
    }

    /// [`RecordSink::log`] to each (a copy of the line for each).
    pub fn log(&self, t_ns: u64, level: LogLevel, message: impl Into<String>) {
        let message = message.into();
        self.each()
            .for_each(|s| s.log(t_ns, level, message.clone()));
    }

    /// Whether the recording has failed ([`RecordSink::failed`]).
    pub fn recording_failed(&self) -> bool {
        self.recorder.as_ref().is_some_and(RecordSink::failed)
    }
}

/// A message queued by a [`RecordSink`], for an [`Encoder`].
pub struct Message(pub(crate) Entry);

impl Message {
    /// Its log time, ns.
    pub fn log_time(&self) -> u64 {
        self.0.log_time()
    }
}

/// The receiving side of a [`message_queue`].
pub struct MessageReceiver(pub(crate) Receiver<Entry>);

impl MessageReceiver {
    /// The next message, waiting at most `timeout`; why none came
    /// otherwise (nothing in time, or every sink gone).
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Result<Message, QueueClosed> {
        match self.0.recv_timeout(timeout) {
            Ok(entry) => Ok(Message(entry)),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Err(QueueClosed::Empty),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => Err(QueueClosed::Closed),
        }
    }
}

/// Why [`MessageReceiver::recv_timeout`] returned no message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QueueClosed {
    /// Nothing arrived in time.
    Empty,
    /// Every sink was dropped: nothing more will come.
    Closed,
}

/// A bounded queue of `queue_len` messages that drops what does not fit
/// (counted by the sink): a second consumer of everything the recorder
/// records, such as a live server. Camera frames closer than
/// `frame_interval_ns` to the last one queued are left out.
pub fn message_queue(queue_len: usize, frame_interval_ns: u64) -> (RecordSink, MessageReceiver) {
    let (sender, receiver) = sync_channel(queue_len.max(1));
    (
        RecordSink::new(sender, RecordMode::DropWhenFull, frame_interval_ns),
        MessageReceiver(receiver),
    )
}

impl RecordSink {
    /// A sink into `sender`, counting from nothing.
    pub(crate) fn new(sender: SyncSender<Entry>, mode: RecordMode, frame_interval_ns: u64) -> Self {
        Self {
            sender,
            mode,
            dropped: Arc::new(AtomicU64::new(0)),
            failed: Arc::new(AtomicBool::new(false)),
            frame_interval_ns,
            last_frame_ns: Arc::new(AtomicU64::new(u64::MAX)),
        }
    }

    fn send(&self, entry: Entry) {
        let sent = match self.mode {
            RecordMode::BackPressure => self.sender.send(entry).is_ok(),
            RecordMode::DropWhenFull => match self.sender.try_send(entry) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            },
        };
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records a camera frame (its pixels are copied; the recorder thread
    /// JPEG-encodes raw ones).
    pub fn frame(&self, frame: &Frame) {
        if self.frame_interval_ns > 0 {
            let last = self.last_frame_ns.load(Ordering::Relaxed);
            if last != u64::MAX && frame.t_ns < last.saturating_add(self.frame_interval_ns) {
                return;
            }
            self.last_frame_ns.store(frame.t_ns, Ordering::Relaxed);
        }
        self.send(Entry::Frame(frame.clone()));
    }

    /// Records one control tick: inputs, events, outputs. Never allocates
    /// (in back-pressure mode a full queue blocks, which only virtual time
    /// uses).
    pub fn tick(&self, view: &TickView<'_>) {
        let mut classifications = [None; MAX_CLASSIFICATIONS_PER_TICK];
        for (slot, c) in classifications
            .iter_mut()
            .zip(view.input.classifications.iter())
        {
            *slot = Some(*c);
        }
        let overflow = view
            .input
            .classifications
            .len()
            .saturating_sub(MAX_CLASSIFICATIONS_PER_TICK);
        if overflow > 0 {
            self.dropped.fetch_add(overflow as u64, Ordering::Relaxed);
        }
        let out = view.output;
        self.send(Entry::Tick(TickEntry {
            imu: view.input.imu,
            motor: view.input.motor,
            classifications,
            message: TickMessage {
                t_ns: out.t_ns,
                events: view.events,
                truth: view.truth,
                distance_m: view.distance_m,
                safety: out.safety,
                rejected_classifications: out.rejected_classifications,
            },
            legs: out.legs,
            commands: out.commands,
            sent: view.sent,
        }));
    }

    /// Records a safety event: its `/log` line and a `/safety` message per
    /// line of its description ([`SafetyEvent::describe`]). The text is
    /// made by the recorder thread, so this never allocates (an operator's
    /// note is shared).
    pub fn safety_event(&self, event: SafetyEvent) {
        self.send(Entry::Safety(event));
    }

    /// Records a log line.
    pub fn log(&self, t_ns: u64, level: LogLevel, message: impl Into<String>) {
        self.send(Entry::Log {
            t_ns,
            level,
            message: message.into(),
        });
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Whether writing has failed (a full disk, an I/O error): the file holds
    /// what was written before, and nothing more will be. One atomic load.
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }
}
