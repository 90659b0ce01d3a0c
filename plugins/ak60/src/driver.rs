//! The AK60-6 as a [`Motor`]: commands out on the control thread, feedback
//! in on a thread of its own.
//!
//! * **Transport.** The driver opens its bus through an [`Opener`] (socketcan,
//!   an slcan adapter, or the in-process bus of the emulators) and clones
//!   the handle: the control thread sends on one, never blocking (a full
//!   queue is an error), the receiving thread waits on the other.
//! * **Framing.** Servo mode commands speed in ERPM (mode 3) and releases
//!   with 0 A (mode 1); MIT mode commands a velocity with damping only
//!   (`kp = 0`, `kd = mit_kd`) and releases with zero gains and torque, and
//!   on legacy firmware exits MIT mode at stop. Feedback is the periodic
//!   `0x2900 | id` frame (servo, V3) or the reply to each command (legacy).
//! * **Units.** Output-side SI throughout; `reversed` flips every sign, and
//!   positions are relative to the position at start unless `zero_at_start`
//!   is off.
//! * **Faults.** No feedback for `feedback_timeout` is an error of `read`,
//!   naming the causes to check; so is a bus that went off or a transport
//!   that failed. The drive's error byte and temperature are reported in
//!   every [`MotorState`] for the supervisor, and while the drive reports an
//!   error the driver sends releases whatever it is asked.

use crate::firmware::Firmware;
use crate::mit::{self, MitCommand, MitRanges, Special, TemperatureByte};
use crate::servo::{self, MotorErrorCode, PositionSide, ServoCommand};
use exohal_core::{
    DeviceError, ErrorKind, Motor, MotorCommand, MotorFault, MotorState, SentCommand,
};
use exohal_hal::RunClock;
use exohal_hal::transport::can::CanFrame;
use exohal_hal::transport::can_bus::CanTransport;
use exohal_hal::transport::clock::monotonic_ns;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// Opens the driver's bus; called at each start.
pub type Opener = Box<dyn FnMut() -> Result<Box<dyn CanTransport>, DeviceError> + Send>;

/// Output-side torque constant, N·m/A: 60 / (2π·KV 80) at the rotor, times
/// the 6:1 gear. Converts a legacy MIT reply's torque to a current.
pub const OUTPUT_TORQUE_CONSTANT_NM_A: f64 = 60.0 / (2.0 * std::f64::consts::PI * 80.0) * 6.0;

/// What the driver needs to know of its drive.
#[derive(Clone, Debug, PartialEq)]
pub struct DriverConfig {
    /// The profile section (`motor.left`), for messages.
    pub section: String,
    /// The driver id, 1-254.
    pub driver_id: u8,
    /// Servo mode, legacy MIT or V3 MIT.
    pub firmware: Firmware,
    /// Which shaft the `0x29xx` feedback's position is of.
    pub position_side: PositionSide,
    /// The firmware's MIT ranges.
    pub ranges: MitRanges,
    /// How legacy replies encode the temperature.
    pub temperature: TemperatureByte,
    /// Whether positive output rotation of the drive is negative for us.
    pub reversed: bool,
    /// Commands are clamped to this output speed, rad/s.
    pub max_velocity_rad_s: f64,
    /// MIT damping gain for velocity commands, N·m·s/rad.
    pub mit_kd: f64,
    /// No feedback for this long is an error.
    pub feedback_timeout: Duration,
    /// How long `start` waits for the drive's first feedback.
    pub start_timeout: Duration,
    /// Report positions relative to the position at start.
    pub zero_at_start: bool,
}

impl DriverConfig {
    /// A servo-mode driver for `driver_id` with the documented defaults.
    pub fn servo(section: &str, driver_id: u8) -> Self {
        Self {
            section: section.to_string(),
            driver_id,
            firmware: Firmware::Servo,
            position_side: PositionSide::Output,
            ranges: MitRanges::DRIVER_MANUAL_V1_0_18,
            temperature: TemperatureByte::Celsius,
            reversed: false,
            max_velocity_rad_s: 20.0,
            mit_kd: 0.5,
            feedback_timeout: Duration::from_millis(100),
            start_timeout: Duration::from_millis(1000),
            zero_at_start: true,
        }
    }
}

/// At stop, a drive reporting at most this current has taken the release,
/// A (about 0.36 N·m at the output: sensor noise, not assistance).
pub const RELEASED_CURRENT_A: f64 = 0.5;

/// What one frame off the bus is to a driver of `driver_id`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Received {
    /// Feedback from our drive, drive side (before direction and zero).
    Feedback(Feedback),
    /// Feedback from another drive on the bus (its id).
    OtherDrive(u8),
    /// A frame of our drive's shape that does not decode (wrong length).
    Malformed,
    /// Anything else on the bus: other nodes' traffic, special frames.
    Unrelated,
}

/// One feedback, in the drive's own sense of rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feedback {
    /// Output position, rad.
    pub position_rad: f64,
    /// Output velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Phase current, A.
    pub current_a: f64,
    /// Temperature, °C (legacy 6-byte replies carry none).
    pub temperature_c: Option<f64>,
    /// The error byte (none in 6-byte replies).
    pub error: MotorErrorCode,
}

/// Classifies one received frame for the drive `config` describes: the
/// feedback decoder every received frame goes through.
pub fn classify(frame: &CanFrame, config: &DriverConfig) -> Received {
    let id = config.driver_id;
    match config.firmware {
        Firmware::Servo | Firmware::MitV3 => {
            if !frame.is_extended() || frame.id() >> 8 != servo::FEEDBACK_CODE {
                return Received::Unrelated;
            }
            let from = (frame.id() & 0xFF) as u8;
            if from != id {
                return Received::OtherDrive(from);
            }
            match servo::decode_feedback(frame, config.position_side) {
                Ok(f) => Received::Feedback(Feedback {
                    position_rad: f.position_rad,
                    velocity_rad_s: f.velocity_rad_s,
                    current_a: f.current_a,
                    temperature_c: Some(f.temperature_c),
                    error: f.error,
                }),
                Err(_) => Received::Malformed,
            }
        }
        Firmware::MitLegacy => {
            let data = frame.data();
            // Replies come on the drive's identifier or on 0, the drive in
            // byte 0; special frames (ours echoed, or another host's) are not
            // replies.
            if frame.is_extended()
                || !(frame.id() == id as u32 || frame.id() == 0)
                || data.is_empty()
                || Special::of(data).is_some()
            {
                return Received::Unrelated;
            }
            if data[0] != id {
                return if frame.id() == 0 {
                    Received::OtherDrive(data[0])
                } else {
                    Received::Unrelated
                };
            }
            match mit::decode_legacy_reply(frame, &config.ranges, config.temperature) {
                Ok(r) => Received::Feedback(Feedback {
                    position_rad: r.position_rad,
                    velocity_rad_s: r.velocity_rad_s,
                    current_a: r.torque_nm / OUTPUT_TORQUE_CONSTANT_NM_A,
                    temperature_c: r.temperature_c,
                    error: r.error.unwrap_or(MotorErrorCode::None),
                }),
                Err(_) => Received::Malformed,
            }
        }
    }
}

/// What a controller command becomes in the drive's mode, after the
/// direction and the limits: the one translation both the frame and the
/// recording are made from.
enum DriveCommand {
    Servo(ServoCommand),
    Mit(MitCommand),
}

fn drive_command(command: MotorCommand, config: &DriverConfig) -> DriveCommand {
    let sign = if config.reversed { -1.0 } else { 1.0 };
    let velocity = match command {
        MotorCommand::Release => None,
        MotorCommand::Velocity { velocity_rad_s } if velocity_rad_s.is_finite() => {
            Some(sign * velocity_rad_s.clamp(-config.max_velocity_rad_s, config.max_velocity_rad_s))
        }
        // A non-finite velocity is not a command: release.
        MotorCommand::Velocity { .. } => None,
    };
    match config.firmware {
        Firmware::Servo => DriveCommand::Servo(match velocity {
            Some(rad_s) => ServoCommand::Speed { rad_s },
            None => ServoCommand::Current { amps: 0.0 },
        }),
        Firmware::MitLegacy | Firmware::MitV3 => DriveCommand::Mit(match velocity {
            Some(v) => MitCommand {
                velocity_rad_s: v
                    .clamp(-config.ranges.velocity_rad_s, config.ranges.velocity_rad_s),
                kd: config.mit_kd,
                ..MitCommand::RELEASE
            },
            None => MitCommand::RELEASE,
        }),
    }
}

/// The frame that carries `command` to the drive; `None` for a command the
/// framing cannot carry (it is clamped first, so none in practice).
pub fn command_frame(command: MotorCommand, config: &DriverConfig) -> Option<CanFrame> {
    let id = config.driver_id;
    match drive_command(command, config) {
        DriveCommand::Servo(c) => servo::encode_command(id, &c).ok(),
        DriveCommand::Mit(c) if config.firmware == Firmware::MitLegacy => {
            mit::encode_legacy(id, &c, &config.ranges).ok()
        }
        DriveCommand::Mit(c) => mit::encode_v3(id, &c, &config.ranges).ok(),
    }
}

/// What [`command_frame`] puts on the wire for `command`, in SI units, for
/// the recording.
pub fn sent_command(command: MotorCommand, config: &DriverConfig) -> SentCommand {
    match drive_command(command, config) {
        DriveCommand::Servo(ServoCommand::Speed { rad_s }) => SentCommand::Velocity {
            velocity_rad_s: rad_s,
        },
        // The only other servo command the driver sends is the release.
        DriveCommand::Servo(_) => SentCommand::Current { current_a: 0.0 },
        DriveCommand::Mit(c) => SentCommand::Impedance {
            position_rad: c.position_rad,
            velocity_rad_s: c.velocity_rad_s,
            kp: c.kp,
            kd: c.kd,
            torque_nm: c.torque_nm,
        },
    }
}

/// Frames the receiving thread counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Every frame received.
    pub received: u64,
    /// Feedback from our drive.
    pub feedback: u64,
    /// Frames of our drive's shape that did not decode.
    pub malformed: u64,
}

/// What the receiving thread shares with the control thread.
#[derive(Default)]
struct Slot {
    /// The newest feedback not yet read.
    latest: Option<MotorState>,
    /// When the newest feedback arrived, monotonic ns.
    last_arrival_ns: Option<u64>,
    /// Drive-side position of the first feedback since start.
    first_position_rad: Option<f64>,
    /// The error that ended the receiving thread.
    error: Option<DeviceError>,
    /// Frames received; our drive's feedback among them; frames of our
    /// shape that did not decode.
    received: u64,
    feedback: u64,
    malformed: u64,
    /// Ids of other drives heard (a bit each), for the start hint.
    other_drives: [u64; 4],
}

impl Slot {
    fn other_drive_ids(&self) -> Vec<u8> {
        (0..=255u8)
            .filter(|&i| self.other_drives[i as usize / 64] & (1 << (i % 64)) != 0)
            .collect()
    }
}

struct Running {
    tx: Box<dyn CanTransport>,
    stop: Arc<AtomicBool>,
    receiver: Option<JoinHandle<()>>,
    zero_rad: f64,
}

/// The AK60-6 driver.
pub struct Ak60Motor {
    config: DriverConfig,
    opener: Opener,
    clock: RunClock,
    slot: Arc<Mutex<Slot>>,
    running: Option<Running>,
    /// Whether the newest feedback read carried an error code: while it
    /// does, every command is a release.
    drive_faulted: bool,
    last_sent: Option<SentCommand>,
    /// Legacy MIT, whose drive speaks only when spoken to: when the oldest
    /// command not yet answered was sent (monotonic ns).
    unanswered_since_ns: Option<u64>,
    bus_name: String,
}

fn lock(slot: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    slot.lock().unwrap_or_else(|p| p.into_inner())
}

impl Ak60Motor {
    /// A driver, not started, stamping feedback on `clock`.
    pub fn new(config: DriverConfig, opener: Opener, clock: RunClock) -> Self {
        Self {
            config,
            opener,
            clock,
            slot: Arc::new(Mutex::new(Slot::default())),
            running: None,
            drive_faulted: false,
            last_sent: None,
            unanswered_since_ns: None,
            bus_name: String::new(),
        }
    }

    /// Who is speaking, for messages (the runner names the section).
    fn where_(&self) -> String {
        format!("ak60 id {} on {}", self.config.driver_id, self.bus_name)
    }

    fn error(&self, kind: ErrorKind, what: impl std::fmt::Display) -> DeviceError {
        DeviceError::new(kind, format!("{}: {what}", self.where_()))
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), DeviceError> {
        let Some(running) = self.running.as_mut() else {
            return Err(DeviceError::new(
                ErrorKind::Other,
                format!("{}: not started", self.config.section),
            ));
        };
        running.tx.send(frame).map_err(|e| {
            DeviceError::new(
                e.kind,
                format!("ak60 id {}: {}", self.config.driver_id, e.message),
            )
        })
    }

    /// Waits, at most `timeout`, for a feedback that arrived after
    /// `since_ns` (monotonic) and that `accept` takes; returns whether one
    /// came.
    fn wait_feedback(
        &self,
        since_ns: u64,
        timeout: Duration,
        accept: impl Fn(&MotorState) -> bool,
    ) -> Result<bool, DeviceError> {
        let until = monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            {
                let mut slot = lock(&self.slot);
                if let Some(e) = slot.error.take() {
                    return Err(e);
                }
                if slot.last_arrival_ns.is_some_and(|t| t >= since_ns)
                    && slot.latest.as_ref().is_some_and(&accept)
                {
                    return Ok(true);
                }
            }
            if monotonic_ns() >= until {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The error of a drive that never answered, with what to check.
    fn silent_drive_error(&self) -> DeviceError {
        let slot = lock(&self.slot);
        let others = slot.other_drive_ids();
        let heard = if others.is_empty() {
            format!("{} frames heard, none from another AK drive", slot.received)
        } else {
            format!(
                "feedback heard from driver id(s) {} (is `id` right?)",
                others
                    .iter()
                    .map(|i| i.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        let expected = match self.config.firmware {
            Firmware::Servo | Firmware::MitV3 => format!(
                "periodic feedback 0x{:04X}",
                (servo::FEEDBACK_CODE << 8) | self.config.driver_id as u32
            ),
            Firmware::MitLegacy => "reply to the enter-MIT frame".to_string(),
        };
        let ms = self.config.start_timeout.as_millis();
        drop(slot);
        self.error(
            ErrorKind::Timeout,
            format!(
                "no {expected} within {ms} ms; {heard}. Check: the drive is powered and on this bus at 1 Mbit/s; \
                 its id; the mode flashed ({}); periodic status upload is on (servo mode, set in the vendor tool); \
                 the vendor's UART cable is unplugged (with it in, the drive acknowledges frames but ignores them)",
                match self.config.firmware {
                    Firmware::Servo => "servo, as the profile says",
                    Firmware::MitLegacy => "MIT, legacy framing, as the profile says",
                    Firmware::MitV3 => "MIT, V3 framing, as the profile says",
                }
            ),
        )
    }

    fn release_frame(&self) -> Option<CanFrame> {
        command_frame(MotorCommand::Release, &self.config)
    }

    fn shut_down(&mut self) {
        if let Some(mut running) = self.running.take() {
            running.stop.store(true, Ordering::Relaxed);
            if let Some(r) = running.receiver.take() {
                let _ = r.join();
            }
            let _ = running.tx.close();
        }
    }

    fn start_inner(&mut self) -> Result<(), DeviceError> {
        let tx = (self.opener)()?;
        self.bus_name = tx.name().to_string();
        let mut rx = tx.try_clone()?;
        *lock(&self.slot) = Slot::default();
        let stop = Arc::new(AtomicBool::new(false));
        let receiver = {
            let (slot, stop, clock, config) = (
                self.slot.clone(),
                stop.clone(),
                self.clock.clone(),
                self.config.clone(),
            );
            std::thread::Builder::new()
                .name(format!("exohal-ak60-{}", config.driver_id))
                .spawn(move || {
                    exohal_hal::run::real_time::raise_this_thread(
                        exohal_hal::run::real_time::DRIVER_THREAD_PRIORITY,
                    );
                    receive(rx.as_mut(), &slot, &stop, &clock, &config)
                })
                .map_err(|e| self.error(ErrorKind::Other, format!("receiving thread: {e}")))?
        };
        self.running = Some(Running {
            tx,
            stop,
            receiver: Some(receiver),
            zero_rad: 0.0,
        });
        let since = monotonic_ns();
        let release = self
            .release_frame()
            .ok_or_else(|| self.error(ErrorKind::Config, "cannot encode a release"))?;
        match self.config.firmware {
            // Servo drives upload feedback on their own; listen first, then
            // make sure the drive is released.
            Firmware::Servo => {
                if !self.wait_feedback(since, self.config.start_timeout, |_| true)? {
                    return Err(self.silent_drive_error());
                }
                self.send(&release)?;
            }
            Firmware::MitV3 => {
                self.send(&release)?;
                if !self.wait_feedback(since, self.config.start_timeout, |_| true)? {
                    return Err(self.silent_drive_error());
                }
            }
            Firmware::MitLegacy => {
                self.send(&mit::encode_special(self.config.driver_id, Special::Enter))?;
                if !self.wait_feedback(since, self.config.start_timeout, |_| true)? {
                    return Err(self.silent_drive_error());
                }
                self.send(&release)?;
            }
        }
        let mut slot = lock(&self.slot);
        let zero = if self.config.zero_at_start {
            slot.first_position_rad.unwrap_or(0.0)
        } else {
            0.0
        };
        // Feedback from before the run's start carries a stamp of another
        // origin: the first read is of feedback after start.
        slot.latest = None;
        drop(slot);
        if let Some(r) = self.running.as_mut() {
            r.zero_rad = zero;
        }
        self.drive_faulted = false;
        self.unanswered_since_ns = None;
        Ok(())
    }

    /// Positions are reported relative to this drive-side position, rad.
    pub fn zero_rad(&self) -> Option<f64> {
        self.running.as_ref().map(|r| r.zero_rad)
    }

    /// What the receiving thread counted since start.
    pub fn frame_counts(&self) -> FrameCounts {
        let slot = lock(&self.slot);
        FrameCounts {
            received: slot.received,
            feedback: slot.feedback,
            malformed: slot.malformed,
        }
    }
}

/// The receiving thread: frames in, feedback into the slot, until `stop`
/// or a transport error (kept for the control thread).
fn receive(
    rx: &mut dyn CanTransport,
    slot: &Mutex<Slot>,
    stop: &AtomicBool,
    clock: &RunClock,
    config: &DriverConfig,
) {
    let sign = if config.reversed { -1.0 } else { 1.0 };
    while !stop.load(Ordering::Relaxed) {
        let frame = match rx.recv(Duration::from_millis(10)) {
            Ok(Some(frame)) => frame,
            Ok(None) => continue,
            Err(e) if e.retryable() => continue,
            Err(e) => {
                lock(slot).error = Some(e);
                return;
            }
        };
        let arrival = monotonic_ns();
        let received = classify(&frame, config);
        let mut s = lock(slot);
        s.received += 1;
        match received {
            Received::Feedback(f) => {
                s.feedback += 1;
                let zero = *s.first_position_rad.get_or_insert(f.position_rad);
                s.last_arrival_ns = Some(arrival);
                s.latest = Some(MotorState {
                    t_ns: clock.to_run_ns(arrival),
                    position_rad: sign
                        * (f.position_rad - if config.zero_at_start { zero } else { 0.0 }),
                    velocity_rad_s: sign * f.velocity_rad_s,
                    current_a: sign * f.current_a,
                    // Old firmware's 6-byte replies carry no temperature:
                    // reported as 0 °C, and docs/hardware.md says that the
                    // limit is then not watched.
                    temperature_c: f.temperature_c.unwrap_or(0.0),
                    fault: MotorFault::from_code(f.error.byte()),
                });
            }
            Received::OtherDrive(id) => s.other_drives[id as usize / 64] |= 1 << (id % 64),
            Received::Malformed => s.malformed += 1,
            Received::Unrelated => {}
        }
    }
}

impl Motor for Ak60Motor {
    fn start(&mut self) -> Result<(), DeviceError> {
        if self.running.is_some() {
            return Ok(());
        }
        let result = self.start_inner();
        if result.is_err() {
            // Whatever was sent, leave the drive released.
            if let Some(release) = self.release_frame() {
                let _ = self.send(&release);
            }
            self.shut_down();
        }
        result
    }

    fn write(&mut self, command: MotorCommand) -> Result<(), DeviceError> {
        let command = if self.drive_faulted {
            MotorCommand::Release
        } else {
            command
        };
        let frame = command_frame(command, &self.config)
            .ok_or_else(|| self.error(ErrorKind::Other, "cannot encode the command"))?;
        if self.config.firmware == Firmware::MitLegacy && self.unanswered_since_ns.is_none() {
            self.unanswered_since_ns = Some(monotonic_ns());
        }
        self.last_sent = None;
        self.send(&frame)?;
        self.last_sent = Some(sent_command(command, &self.config));
        Ok(())
    }

    fn sent(&self, _command: MotorCommand) -> Option<SentCommand> {
        self.last_sent
    }

    fn read(&mut self) -> Result<Option<MotorState>, DeviceError> {
        if self.running.is_none() {
            return Err(DeviceError::new(
                ErrorKind::Other,
                format!("{}: not started", self.config.section),
            ));
        }
        let now = monotonic_ns();
        let Ok(mut slot) = self.slot.try_lock() else {
            // The receiving thread holds it for a moment: next tick.
            return Ok(None);
        };
        if let Some(e) = slot.error.take() {
            return Err(e);
        }
        let last = slot.last_arrival_ns;
        let state = slot.latest.take();
        drop(slot);
        if let Some(state) = state {
            self.drive_faulted = state.fault.is_fault();
        }
        // Servo and V3 drives upload on their own: silence counts from the
        // last feedback. A legacy drive only answers: silence counts from
        // the oldest command it has not answered (none while nothing is
        // sent, as while the other devices start).
        let silent_ns = match self.config.firmware {
            Firmware::MitLegacy => match self.unanswered_since_ns {
                Some(sent) if last.is_some_and(|t| t >= sent) => {
                    self.unanswered_since_ns = None;
                    0
                }
                Some(sent) => now.saturating_sub(sent),
                None => 0,
            },
            Firmware::Servo | Firmware::MitV3 => last.map_or(0, |t| now.saturating_sub(t)),
        };
        if silent_ns > self.config.feedback_timeout.as_nanos() as u64 {
            return Err(self.error(
                ErrorKind::Timeout,
                format!(
                    "no feedback for {} ms (feedback_timeout_ms = {}): {}",
                    silent_ns / 1_000_000,
                    self.config.feedback_timeout.as_millis(),
                    if self.config.firmware == Firmware::MitLegacy {
                        "the drive stopped answering commands (power, its CAN link, or it left MIT mode)"
                    } else {
                        "the drive lost power or its CAN link, or stopped its status upload"
                    }
                ),
            ));
        }
        Ok(state)
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        if self.running.is_none() {
            return Ok(());
        }
        let mut result = Ok(());
        let since = monotonic_ns();
        if let Some(release) = self.release_frame() {
            result = self.send(&release);
        }
        if result.is_ok() && self.config.firmware == Firmware::MitLegacy {
            result = self.send(&mit::encode_special(self.config.driver_id, Special::Exit));
        }
        if result.is_ok() {
            // Servo and V3 drives keep uploading; a legacy drive answers the
            // exit. A feedback after the release with no current to speak of
            // says the drive took it.
            let timeout = self.config.feedback_timeout.max(Duration::from_millis(50));
            result = match self
                .wait_feedback(since, timeout, |s| s.current_a.abs() <= RELEASED_CURRENT_A)
            {
                Ok(true) => Ok(()),
                Ok(false) => {
                    let slot = lock(&self.slot);
                    let heard = slot.last_arrival_ns.is_some_and(|t| t >= since);
                    let current = slot.latest.map(|s| s.current_a);
                    drop(slot);
                    Err(self.error(
                        ErrorKind::Timeout,
                        match (heard, current) {
                            (true, Some(a)) => format!(
                                "release sent, but {} ms later the drive still reports {a:.2} A",
                                timeout.as_millis()
                            ),
                            _ => "release sent, but no feedback followed to show the drive took it"
                                .to_string(),
                        },
                    ))
                }
                Err(e) => Err(e),
            };
        }
        self.shut_down();
        result
    }
}

impl Drop for Ak60Motor {
    fn drop(&mut self) {
        if self.running.is_some() {
            let _ = self.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn config(firmware: Firmware, reversed: bool) -> DriverConfig {
        DriverConfig {
            firmware,
            reversed,
            ranges: firmware.default_ranges(),
            ..DriverConfig::servo("test", 7)
        }
    }

    #[test]
    fn what_is_recorded_as_sent_is_what_the_frame_says() {
        let v = MotorCommand::Velocity {
            velocity_rad_s: 99.0,
        };
        // Servo: the clamped, direction-corrected speed; a release is 0 A.
        let servo = config(Firmware::Servo, true);
        let sent = sent_command(v, &servo);
        let frame = command_frame(v, &servo).unwrap();
        let (_, decoded) = servo::decode_command(&frame).unwrap();
        let ServoCommand::Speed { rad_s } = decoded else {
            panic!("{decoded:?}");
        };
        assert_eq!(
            sent,
            SentCommand::Velocity {
                velocity_rad_s: -servo.max_velocity_rad_s
            }
        );
        assert!((rad_s + servo.max_velocity_rad_s).abs() < 0.01, "{rad_s}");
        let release = sent_command(MotorCommand::Release, &servo);
        assert_eq!(release, SentCommand::Current { current_a: 0.0 });
        assert!(release.is_release());
        // MIT: a release is zero torque and zero gains.
        for firmware in [Firmware::MitLegacy, Firmware::MitV3] {
            let mit = config(firmware, false);
            let release = sent_command(MotorCommand::Release, &mit);
            assert!(release.is_release(), "{release:?}");
            let SentCommand::Impedance { kd, .. } = sent_command(v, &mit) else {
                panic!("MIT sends MIT");
            };
            assert_eq!(kd, mit.mit_kd);
            assert!(!sent_command(v, &mit).is_release());
        }
    }

    proptest! {
        /// A velocity command reaches the drive as the drive's own decoder
        /// reads it: clamped, signed by the direction, within one LSB.
        #[test]
        fn velocity_commands_arrive_as_sent(
            v in -60.0f64..60.0,
            reversed: bool,
            which in 0usize..3,
        ) {
            let firmware = [Firmware::Servo, Firmware::MitLegacy, Firmware::MitV3][which];
            let c = config(firmware, reversed);
            let frame = command_frame(MotorCommand::Velocity { velocity_rad_s: v }, &c).unwrap();
            let expected = v.clamp(-c.max_velocity_rad_s, c.max_velocity_rad_s)
                * if reversed { -1.0 } else { 1.0 };
            let (id, got, lsb) = match firmware {
                Firmware::Servo => match servo::decode_command(&frame).unwrap() {
                    (id, ServoCommand::Speed { rad_s }) => (id, rad_s, crate::units::erpm_to_output_rad_s(1.0)),
                    other => panic!("{other:?}"),
                },
                Firmware::MitLegacy | Firmware::MitV3 => {
                    let (id, m) = if firmware == Firmware::MitLegacy {
                        mit::decode_legacy(&frame, &c.ranges).unwrap()
                    } else {
                        mit::decode_v3(&frame, &c.ranges).unwrap()
                    };
                    prop_assert_eq!(m.kp, 0.0);
                    prop_assert!((m.kd - c.mit_kd).abs() <= c.ranges.kd_max / 4095.0);
                    (id, m.velocity_rad_s, 2.0 * c.ranges.velocity_rad_s / 4095.0)
                }
            };
            prop_assert_eq!(id, 7);
            prop_assert!((got - expected).abs() <= lsb, "{} vs {}", got, expected);
        }

        /// Every release is zero current, or zero gains and (within one
        /// LSB) zero torque.
        #[test]
        fn a_release_is_zero_assistance(reversed: bool, which in 0usize..3) {
            let firmware = [Firmware::Servo, Firmware::MitLegacy, Firmware::MitV3][which];
            let c = config(firmware, reversed);
            let frame = command_frame(MotorCommand::Release, &c).unwrap();
            match firmware {
                Firmware::Servo => prop_assert_eq!(
                    servo::decode_command(&frame).unwrap(),
                    (7, ServoCommand::Current { amps: 0.0 })
                ),
                _ => {
                    let (_, m) = if firmware == Firmware::MitLegacy {
                        mit::decode_legacy(&frame, &c.ranges).unwrap()
                    } else {
                        mit::decode_v3(&frame, &c.ranges).unwrap()
                    };
                    prop_assert!(m.kp == 0.0 && m.kd == 0.0);
                    prop_assert!(m.torque_nm.abs() <= 2.0 * c.ranges.torque_nm / 4095.0);
                }
            }
        }
    }
}
