//! A wire-level emulator of the BNO055's UART protocol.
//!
//! [`Emulator`] is the sensor without I/O: bytes in, replies out, at times
//! the caller gives. It keeps the register map of pages 0 and 1 with the
//! datasheet's reset values and write permissions, the operating modes with
//! their switching times (7 ms from CONFIG, 19 ms to it; requests meanwhile
//! get BUS_OVER_RUN, as the busy sensor answers), the 650 ms reset (the
//! sensor is deaf meanwhile), the axis remap, the unit selection, the
//! calibration status and the 22-byte calibration profile. Its data
//! registers follow a [`Motion`] (the simulated walker's hip, a test
//! trajectory) through the physical [`Mounting`] and are refreshed at the
//! fusion's 100 Hz. [`Faults`] inject what a real UART throws at a driver.
//!
//! [`serve`] runs it on the master side of a pseudo-terminal, so that any
//! BNO055 client can open the slave path and talk to it; replies take the
//! time their bytes take at 115200 baud.
//!
//! Choices where the datasheet is silent, so that a driver's mistakes show:
//! a write to a register that is read-only, or writable only in CONFIG mode
//! while not in it, is answered REGMAP_WRITE_DISABLED and changes nothing;
//! an axis remap that repeats an axis is ignored (the previous one stays;
//! datasheet §3.4), one that mirrors the frame is taken, its vectors
//! mirrored and its orientation that of the negated, right-handed frame; a
//! calibration profile restores fast calibration only if it is this
//! sensor's own.

use crate::mounting::{Mounting, quaternion_to_euler};
use crate::protocol::{READ, READ_REPLY, REQUEST_START, STATUS_REPLY, WRITE};
use crate::registers::{
    CALIBRATION_PROFILE_LEN, CHIP_ID_VALUE, MAX_TRANSFER, OperatingMode, Status, page0, page1,
    scale, sys_trigger, unit_sel,
};
use crate::remap::remap_matrix;
use exohal_core::Leg;
use exohal_hal::BodyMotion;
use exohal_hal::transport::serial::{PtyKeepAlive, PtyMaster};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;
/// How long the emulated sensor is deaf after a reset (within the
/// datasheet's 650 ms).
pub const RESET_NS: u64 = 600 * MS;
/// How long the sensor waits for the rest of a request before answering
/// RECEIVE_CHARACTER_TIMEOUT.
pub const CHARACTER_TIMEOUT_NS: u64 = 50 * MS;
const STANDARD_GRAVITY: f64 = 9.80665;

/// Where the emulated thigh is: hip flexion (rad) and its rate (rad/s).
pub trait Motion: Send {
    /// The hip at `t_s` seconds since the emulator started.
    fn hip(&mut self, t_s: f64) -> (f64, f64);
}

/// A hip that swings as a sine: `offset + amplitude·sin(2π·frequency·t)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Swing {
    /// Mean angle, rad.
    pub offset_rad: f64,
    /// Amplitude, rad.
    pub amplitude_rad: f64,
    /// Frequency, Hz.
    pub frequency_hz: f64,
}

impl Motion for Swing {
    fn hip(&mut self, t_s: f64) -> (f64, f64) {
        let w = std::f64::consts::TAU * self.frequency_hz;
        (
            self.offset_rad + self.amplitude_rad * (w * t_s).sin(),
            self.amplitude_rad * w * (w * t_s).cos(),
        )
    }
}

/// The hip of one leg of a simulated body, as it is now.
#[derive(Clone)]
pub struct BodyHip {
    /// The body.
    pub body: Arc<dyn BodyMotion>,
    /// The leg.
    pub leg: Leg,
}

impl Motion for BodyHip {
    fn hip(&mut self, _t_s: f64) -> (f64, f64) {
        self.body.hip(self.leg)
    }
}

/// Faults to inject, each independently per request.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Faults {
    /// Probability that a reply is never sent.
    pub drop: f64,
    /// Probability that 1-8 random bytes come before a reply.
    pub garbage: f64,
    /// Probability that a request starts a burst of BUS_OVER_RUN replies.
    pub overrun: f64,
    /// How many requests such a burst answers (at least 1).
    pub overrun_burst: u32,
    /// Probability that a reply is late.
    pub slow: f64,
    /// How late a late reply is, ms.
    pub slow_ms: f64,
    /// Hang up the line after this long, s.
    pub disconnect_after_s: Option<f64>,
    /// Stop answering after this long, s, with the line still up (a sensor
    /// that browned out behind its adapter).
    pub silent_after_s: Option<f64>,
    /// From this time, s, random bytes take the place of every reply (a
    /// broken ground, a noisy line).
    pub noise_after_s: Option<f64>,
    /// From this time, s, every request is answered BUS_OVER_RUN.
    pub overrun_after_s: Option<f64>,
    /// From this time, s, the hip angle reads [`JUMP_RAD`] more: a finite
    /// angle, but an impossible step between two samples.
    pub jump_after_s: Option<f64>,
    /// At this time, s, the fusion loses its calibration and starts
    /// calibrating afresh (CALIB_STAT falls to 0).
    pub calibration_lost_after_s: Option<f64>,
}

/// The step of the `jump` fault, rad.
pub const JUMP_RAD: f64 = 1.2;

/// An emulator fault spec that does not read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("fault {spec:?}: {why}; expected {}", Faults::SYNTAX)]
pub struct FaultSpecError {
    /// The spec as written.
    pub spec: String,
    /// What is wrong with it.
    pub why: SpecFault,
}

/// What is wrong with an emulator fault spec.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SpecFault {
    /// No `name=value`.
    #[error("no '='")]
    NoValue,
    /// A value that is not a finite number at or above zero.
    #[error("{0:?} is not a number >= 0")]
    NotANumber(String),
    /// A probability above one.
    #[error("{0} is not a probability")]
    NotAProbability(f64),
    /// An `overrun` burst that is not a whole number of at least one.
    #[error("the burst is a whole number >= 1")]
    Burst,
    /// A fault the emulator does not know.
    #[error("unknown fault {0:?}")]
    Unknown(String),
}

impl Faults {
    /// The syntax [`Faults::add`] accepts, for help texts.
    pub const SYNTAX: &'static str = "drop=P, garbage=P, overrun=P[:BURST], slow=MS[:P], disconnect=S, silent=S, noise=S, overrun-from=S, jump=S, calibration-lost=S (P a probability 0-1, S seconds from the start: of the run when a profile serves the emulator, else of the emulator)";

    /// Adds one fault given as `name=value`: `drop=0.1`, `garbage=0.05`,
    /// `overrun=0.02:5` (probability, burst length), `slow=30:0.5` (ms,
    /// probability; alone, every reply), `disconnect=10` (seconds), `silent=5`
    /// (seconds).
    pub fn add(&mut self, spec: &str) -> Result<(), FaultSpecError> {
        let bad = |why| FaultSpecError {
            spec: spec.to_string(),
            why,
        };
        let (name, value) = spec
            .split_once('=')
            .ok_or_else(|| bad(SpecFault::NoValue))?;
        let (first, second) = match value.split_once(':') {
            Some((a, b)) => (a, Some(b)),
            None => (value, None),
        };
        let number = |s: &str| -> Result<f64, FaultSpecError> {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| bad(SpecFault::NotANumber(s.to_string())))
        };
        let probability = |s: &str| -> Result<f64, FaultSpecError> {
            let p = number(s)?;
            if p > 1.0 {
                return Err(bad(SpecFault::NotAProbability(p)));
            }
            Ok(p)
        };
        match name.trim() {
            "drop" => self.drop = probability(first)?,
            "garbage" => self.garbage = probability(first)?,
            "overrun" => {
                self.overrun = probability(first)?;
                self.overrun_burst = match second {
                    Some(b) => b
                        .trim()
                        .parse::<u32>()
                        .ok()
                        .filter(|b| *b >= 1)
                        .ok_or_else(|| bad(SpecFault::Burst))?,
                    None => 3,
                };
            }
            "slow" => {
                self.slow_ms = number(first)?;
                self.slow = match second {
                    Some(p) => probability(p)?,
                    None => 1.0,
                };
            }
            "disconnect" => self.disconnect_after_s = Some(number(first)?),
            "silent" => self.silent_after_s = Some(number(first)?),
            "noise" => self.noise_after_s = Some(number(first)?),
            "overrun-from" => self.overrun_after_s = Some(number(first)?),
            "jump" => self.jump_after_s = Some(number(first)?),
            "calibration-lost" => self.calibration_lost_after_s = Some(number(first)?),
            other => return Err(bad(SpecFault::Unknown(other.to_string()))),
        }
        Ok(())
    }

    /// The faults of `specs`.
    pub fn parse(specs: &[String]) -> Result<Faults, FaultSpecError> {
        let mut f = Faults::default();
        for s in specs {
            f.add(s)?;
        }
        Ok(f)
    }
}

/// How the emulated sensor sits and behaves.
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// Where the chip sits on the thigh, in the chip's own axes; its
    /// standing offset is the chip's tilt on the thigh (what the sensor reads
    /// with the thigh vertical).
    pub mounting: Mounting,
    /// The walker's heading, rad (NDOF's absolute heading).
    pub heading_rad: f64,
    /// Seed of the faults and of this sensor's calibration offsets.
    pub seed: u64,
    /// Injected faults.
    pub faults: Faults,
    /// The clock fault times are read on: a run's (faults come that far
    /// into the run, however long the driver took to start), or `None` for
    /// the emulator's own time since it started.
    pub fault_clock: Option<exohal_hal::RunClock>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            mounting: crate::mounting::default_mounting(),
            heading_rad: 0.5,
            seed: 1,
            faults: Faults::default(),
            fault_clock: None,
        }
    }
}

/// One reply to send.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Outgoing {
    /// The bytes.
    pub bytes: Vec<u8>,
    /// How long to hold them back (a slow reply), ns, on top of their
    /// transmission time.
    pub delay_ns: u64,
}

/// The emulated sensor.
pub struct Emulator {
    config: EmulatorConfig,
    motion: Box<dyn Motion>,
    pages: [[u8; 128]; 2],
    /// The mode in effect.
    mode: OperatingMode,
    /// A mode switch in progress: (mode, when it takes effect).
    switching: Option<(OperatingMode, u64)>,
    reset_until_ns: Option<u64>,
    fusion_since_ns: Option<u64>,
    restored: bool,
    own_profile: [u8; CALIBRATION_PROFILE_LEN],
    input: Vec<u8>,
    last_byte_ns: u64,
    overruns_left: u32,
    rng: StdRng,
    refreshed_tick: Option<u64>,
    epoch_ns: Option<u64>,
    /// The `calibration-lost` fault has struck.
    calibration_lost: bool,
    /// The time of the request being answered (what `send` judges timed
    /// faults by).
    last_now_ns: u64,
}

fn page0_defaults() -> [u8; 128] {
    let mut p = [0u8; 128];
    p[page0::CHIP_ID as usize] = CHIP_ID_VALUE;
    p[page0::ACC_ID as usize] = 0xFB;
    p[page0::MAG_ID as usize] = 0x32;
    p[page0::GYR_ID as usize] = 0x0F;
    p[page0::SW_REV_ID_LSB as usize] = 0x11;
    p[page0::SW_REV_ID_LSB as usize + 1] = 0x03;
    p[page0::BL_REV_ID as usize] = 0x15;
    p[page0::ST_RESULT as usize] = 0x0F;
    p[page0::UNIT_SEL as usize] = 0x80;
    p[page0::AXIS_MAP_CONFIG as usize] = 0x24;
    p[page0::AXIS_MAP_SIGN as usize] = 0x00;
    // Soft-iron matrix: identity (1.0 = 0x4000? the datasheet's reset values).
    for (reg, v) in [
        (0x43usize, 0x00u8),
        (0x44, 0x40),
        (0x4B, 0x00),
        (0x4C, 0x40),
        (0x53, 0x00),
        (0x54, 0x40),
    ] {
        p[reg] = v;
    }
    p[0x67] = 0xE8; // ACC_RADIUS 1000
    p[0x68] = 0x03;
    p[0x69] = 0xE0; // MAG_RADIUS 480
    p[0x6A] = 0x01;
    p
}

fn page1_defaults(seed: u64) -> [u8; 128] {
    let mut p = [0u8; 128];
    p[page0::PAGE_ID as usize] = 1;
    p[page1::ACC_CONFIG as usize] = 0x0D;
    p[page1::MAG_CONFIG as usize] = 0x6B;
    p[page1::GYR_CONFIG_0 as usize] = 0x38;
    for (reg, v) in [
        (0x11usize, 0x14u8),
        (0x12, 0x03),
        (0x13, 0x0F),
        (0x14, 0xC0),
        (0x15, 0x0A),
        (0x16, 0x0B),
        (0x18, 0x01),
        (0x19, 0x19),
        (0x1A, 0x01),
        (0x1B, 0x19),
        (0x1C, 0x01),
        (0x1D, 0x19),
        (0x1E, 0x04),
        (0x1F, 0x0A),
    ] {
        p[reg] = v;
    }
    let mut rng = StdRng::seed_from_u64(seed ^ 0x55AA);
    for b in &mut p[page1::UNIQUE_ID as usize..page1::UNIQUE_ID as usize + 16] {
        *b = rng.random();
    }
    p
}

fn own_profile(seed: u64) -> [u8; CALIBRATION_PROFILE_LEN] {
    let mut rng = StdRng::seed_from_u64(seed ^ 0xCA11B);
    let values: [i16; 11] = [
        rng.random_range(-60..60),
        rng.random_range(-60..60),
        rng.random_range(-60..60),
        rng.random_range(-400..400),
        rng.random_range(-400..400),
        rng.random_range(-400..400),
        rng.random_range(-4..4),
        rng.random_range(-4..4),
        rng.random_range(-4..4),
        1000,
        rng.random_range(500..900),
    ];
    let mut out = [0u8; CALIBRATION_PROFILE_LEN];
    for (i, v) in values.iter().enumerate() {
        out[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
    }
    out
}

/// Whether a page-0 register may be written in `mode`: `Some(true)` in any
/// mode, `Some(false)` only in CONFIG mode, `None` never.
fn page0_writable(reg: u8) -> Option<bool> {
    match reg {
        page0::PAGE_ID | page0::OPR_MODE | page0::SYS_TRIGGER => Some(true),
        page0::UNIT_SEL
        | page0::PWR_MODE
        | page0::TEMP_SOURCE
        | page0::AXIS_MAP_CONFIG
        | page0::AXIS_MAP_SIGN => Some(false),
        0x43..=page0::LAST => Some(false),
        _ => None,
    }
}

fn page1_writable(reg: u8) -> Option<bool> {
    match reg {
        page0::PAGE_ID => Some(true),
        page1::ACC_CONFIG..=page1::LAST_CONFIG => Some(false),
        _ => None,
    }
}

impl Emulator {
    /// A sensor that has just powered up, moving with `motion`.
    pub fn new(config: EmulatorConfig, motion: Box<dyn Motion>) -> Self {
        let seed = config.seed;
        Self {
            pages: [page0_defaults(), page1_defaults(seed)],
            mode: OperatingMode::Config,
            switching: None,
            reset_until_ns: None,
            fusion_since_ns: None,
            restored: false,
            own_profile: own_profile(seed),
            input: Vec::with_capacity(256),
            last_byte_ns: 0,
            overruns_left: 0,
            rng: StdRng::seed_from_u64(seed),
            refreshed_tick: None,
            epoch_ns: None,
            calibration_lost: false,
            last_now_ns: 0,
            config,
            motion,
        }
    }

    /// This sensor's own calibration profile (what it reports once fully
    /// calibrated).
    pub fn own_profile(&self) -> [u8; CALIBRATION_PROFILE_LEN] {
        self.own_profile
    }

    /// The mode in effect.
    pub fn mode(&self) -> OperatingMode {
        self.mode
    }

    /// A register's value now (after [`Emulator::advance`]).
    pub fn register(&self, page: usize, reg: u8) -> u8 {
        self.pages[page & 1][(reg & 0x7F) as usize]
    }

    /// The configured faults.
    pub fn faults(&self) -> &Faults {
        &self.config.faults
    }

    fn page(&self) -> usize {
        (self.pages[0][page0::PAGE_ID as usize] & 1) as usize
    }

    /// Whether a fault timed `at_s` is due, on the fault clock (`now_ns`,
    /// the emulator's own time, when it has none).
    pub fn fault_due(&self, at_s: Option<f64>, now_ns: u64) -> bool {
        let Some(at_s) = at_s else {
            return false;
        };
        let t_ns = match &self.config.fault_clock {
            Some(clock) => match clock.running_ns() {
                Some(t) => t,
                None => return false,
            },
            None => now_ns,
        };
        t_ns as f64 >= at_s * 1e9
    }

    /// Lets time pass: finishes mode switches and resets.
    pub fn advance(&mut self, now_ns: u64) {
        self.epoch_ns.get_or_insert(now_ns);
        if !self.calibration_lost
            && self.fault_due(self.config.faults.calibration_lost_after_s, now_ns)
        {
            // The fusion starts calibrating afresh, from nothing.
            self.calibration_lost = true;
            self.restored = false;
            if self.fusion_since_ns.is_some() {
                self.fusion_since_ns = Some(now_ns);
            }
        }
        if self.reset_until_ns.is_some_and(|t| now_ns >= t) {
            self.reset_until_ns = None;
        }
        if let Some((mode, at)) = self.switching
            && now_ns >= at
        {
            self.switching = None;
            self.mode = mode;
            self.fusion_since_ns = mode.is_fusion().then_some(at);
            self.refreshed_tick = None;
        }
        self.pages[0][page0::OPR_MODE as usize] =
            self.switching.map_or(self.mode, |(m, _)| m) as u8;
        self.pages[1][page0::PAGE_ID as usize] = 1;
    }

    /// Takes `bytes` the client sent at `now_ns` and appends the replies to
    /// `out`.
    pub fn receive(&mut self, bytes: &[u8], now_ns: u64, out: &mut Vec<Outgoing>) {
        self.advance(now_ns);
        if self.reset_until_ns.is_some() {
            return; // deaf while it resets
        }
        if self.fault_due(self.config.faults.silent_after_s, now_ns) {
            return;
        }
        if !bytes.is_empty() {
            self.input.extend_from_slice(bytes);
            self.last_byte_ns = now_ns;
        }
        while let Some(&first) = self.input.first() {
            if first != REQUEST_START {
                self.input.remove(0);
                self.reply_status(Status::WrongStartByte, out);
                continue;
            }
            if self.input.len() < 4 {
                break;
            }
            let (kind, len) = (self.input[1], self.input[3]);
            if kind != READ && kind != WRITE {
                self.input.remove(0);
                self.reply_status(Status::WrongStartByte, out);
                continue;
            }
            if len == 0 || len as usize > MAX_TRANSFER {
                self.input.drain(..4);
                let s = if len == 0 {
                    Status::MinLength
                } else {
                    Status::MaxLength
                };
                self.reply_status(s, out);
                continue;
            }
            let total = if kind == READ { 4 } else { 4 + len as usize };
            if self.input.len() < total {
                break;
            }
            let request: Vec<u8> = self.input.drain(..total).collect();
            self.request(&request, now_ns, out);
            if self.reset_until_ns.is_some() {
                self.input.clear();
                break;
            }
        }
    }

    /// Checks for a request left unfinished (call now and then).
    pub fn poll(&mut self, now_ns: u64, out: &mut Vec<Outgoing>) {
        self.advance(now_ns);
        if !self.input.is_empty()
            && self.reset_until_ns.is_none()
            && now_ns.saturating_sub(self.last_byte_ns) > CHARACTER_TIMEOUT_NS
        {
            self.input.clear();
            self.reply_status(Status::ReceiveCharacterTimeout, out);
        }
    }

    fn reply_status(&mut self, status: Status, out: &mut Vec<Outgoing>) {
        self.send(vec![STATUS_REPLY, status.byte()], out);
    }

    /// Sends a reply through the fault injection.
    fn send(&mut self, mut bytes: Vec<u8>, out: &mut Vec<Outgoing>) {
        if self.fault_due(self.config.faults.noise_after_s, self.last_now_ns) {
            // Line noise where the reply should be.
            let n = bytes.len();
            bytes.clear();
            bytes.extend((0..n).map(|_| self.rng.random::<u8>()));
            // Noise is never a valid reply header.
            if let Some(first) = bytes
                .first_mut()
                .filter(|b| matches!(**b, READ_REPLY | STATUS_REPLY))
            {
                *first = 0x00;
            }
        }
        let f = &self.config.faults;
        let (drop, garbage, slow, slow_ms) = (f.drop, f.garbage, f.slow, f.slow_ms);
        if drop > 0.0 && self.rng.random_bool(drop) {
            return;
        }
        if garbage > 0.0 && self.rng.random_bool(garbage) {
            let n = self.rng.random_range(1..=8);
            let mut noise: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
            noise.append(&mut bytes);
            bytes = noise;
        }
        let delay_ns = if slow > 0.0 && self.rng.random_bool(slow) {
            (slow_ms * 1e6) as u64
        } else {
            0
        };
        out.push(Outgoing { bytes, delay_ns });
    }

    fn request(&mut self, request: &[u8], now_ns: u64, out: &mut Vec<Outgoing>) {
        self.last_now_ns = now_ns;
        if self.fault_due(self.config.faults.overrun_after_s, now_ns) {
            return self.reply_status(Status::BusOverRun, out);
        }
        // The fusion is busy: a burst of BUS_OVER_RUN answers.
        if self.overruns_left > 0 {
            self.overruns_left -= 1;
            return self.reply_status(Status::BusOverRun, out);
        }
        let f = &self.config.faults;
        if f.overrun > 0.0 && self.rng.random_bool(f.overrun) {
            self.overruns_left = f.overrun_burst.max(1) - 1;
            return self.reply_status(Status::BusOverRun, out);
        }
        if self.switching.is_some() {
            return self.reply_status(Status::BusOverRun, out);
        }
        let (kind, reg, len) = (request[1], request[2], request[3] as usize);
        if reg as usize + len > 0x80 {
            return self.reply_status(Status::InvalidAddress, out);
        }
        if kind == READ {
            self.refresh(now_ns);
            let page = self.page();
            let mut reply = Vec::with_capacity(2 + len);
            reply.extend_from_slice(&[READ_REPLY, len as u8]);
            reply.extend_from_slice(&self.pages[page][reg as usize..reg as usize + len]);
            self.send(reply, out);
        } else {
            let status = self.write(reg, &request[4..], now_ns);
            self.reply_status(status, out);
        }
    }

    fn write(&mut self, reg: u8, data: &[u8], now_ns: u64) -> Status {
        let page = self.page();
        let config_mode = self.mode == OperatingMode::Config;
        for k in 0..data.len() {
            let r = reg + k as u8;
            let allowed = if page == 0 {
                page0_writable(r)
            } else {
                page1_writable(r)
            };
            match allowed {
                None => return Status::WriteDisabled,
                Some(false) if !config_mode => return Status::WriteDisabled,
                _ => {}
            }
        }
        for (k, &value) in data.iter().enumerate() {
            let r = reg + k as u8;
            match (page, r) {
                (_, page0::PAGE_ID) => {
                    if value > 1 {
                        return Status::WriteFail;
                    }
                    self.pages[0][page0::PAGE_ID as usize] = value;
                }
                (0, page0::OPR_MODE) => {
                    let Some(mode) = OperatingMode::from_byte(value) else {
                        self.pages[0][page0::SYS_STATUS as usize] = 1;
                        self.pages[0][page0::SYS_ERR as usize] = 4;
                        return Status::WriteFail;
                    };
                    if mode != self.mode {
                        let delay = match (self.mode, mode) {
                            (OperatingMode::Config, _) => 7 * MS,
                            (_, OperatingMode::Config) => 19 * MS,
                            _ => 26 * MS,
                        };
                        self.switching = Some((mode, now_ns + delay));
                        self.fusion_since_ns = None;
                    }
                }
                (0, page0::SYS_TRIGGER) => {
                    if value & sys_trigger::RESET != 0 {
                        self.reset(now_ns);
                        return Status::WriteSuccess;
                    }
                    if value & sys_trigger::SELF_TEST != 0 && config_mode {
                        self.pages[0][page0::ST_RESULT as usize] = 0x0F;
                    }
                    self.pages[0][page0::SYS_TRIGGER as usize] =
                        value & sys_trigger::EXTERNAL_CRYSTAL;
                }
                (0, page0::PWR_MODE) => {
                    if value > 2 {
                        return Status::WriteFail;
                    }
                    self.pages[0][r as usize] = value;
                }
                (0, page0::AXIS_MAP_CONFIG) => {
                    if remap_matrix(value, 0).is_some() {
                        self.pages[0][r as usize] = value & 0x3F;
                    }
                }
                (0, page0::AXIS_MAP_SIGN) => self.pages[0][r as usize] = value & 0x07,
                (0, r) if (page0::CALIBRATION_PROFILE..=page0::LAST).contains(&r) => {
                    self.pages[0][r as usize] = value;
                    if r == page0::LAST {
                        let start = page0::CALIBRATION_PROFILE as usize;
                        let written = &self.pages[0][start..start + CALIBRATION_PROFILE_LEN];
                        self.restored = written == self.own_profile;
                    }
                }
                (p, r) => self.pages[p][r as usize] = value,
            }
        }
        Status::WriteSuccess
    }

    fn reset(&mut self, now_ns: u64) {
        self.pages = [page0_defaults(), page1_defaults(self.config.seed)];
        self.mode = OperatingMode::Config;
        self.switching = None;
        self.fusion_since_ns = None;
        self.restored = false;
        self.overruns_left = 0;
        self.refreshed_tick = None;
        self.reset_until_ns = Some(now_ns + RESET_NS);
    }

    /// Calibration levels (sys, gyr, acc, mag), 0-3.
    fn calibration(&self, now_ns: u64) -> [u8; 4] {
        let Some(since) = self.fusion_since_ns else {
            return [0; 4];
        };
        let elapsed_s = now_ns.saturating_sub(since) as f64 * 1e-9;
        let level = |full_s: f64| ((3.0 * elapsed_s / full_s).floor() as u8).min(3);
        let (gyr, acc, mag) = if self.restored {
            (level(0.2), level(0.2), level(0.4))
        } else {
            (level(1.0), level(3.0), level(5.0))
        };
        let mag = if self.mode.uses_magnetometer() {
            mag
        } else {
            0
        };
        let fused_ok = gyr == 3 && acc == 3 && (mag == 3 || !self.mode.uses_magnetometer());
        let sys = if fused_ok { 3 } else { gyr.min(acc) / 2 };
        [sys, gyr, acc, mag]
    }

    /// Refreshes the data registers to the fusion's latest 100 Hz output.
    fn refresh(&mut self, now_ns: u64) {
        let epoch = *self.epoch_ns.get_or_insert(now_ns);
        let tick = now_ns.saturating_sub(epoch) / (10 * MS);
        let calibration = self.calibration(now_ns);
        let p0 = &mut self.pages[0];
        p0[page0::CALIB_STAT as usize] =
            (calibration[0] << 6) | (calibration[1] << 4) | (calibration[2] << 2) | calibration[3];
        let units = p0[page0::UNIT_SEL as usize];
        p0[page0::TEMP as usize] = if units & unit_sel::TEMP_F != 0 {
            77
        } else {
            25
        };
        p0[page0::SYS_STATUS as usize] = match self.mode {
            OperatingMode::Config => 0,
            m if m.is_fusion() => 5,
            _ => 6,
        };
        // Once the fusion is calibrated, the profile registers hold this
        // sensor's offsets.
        if calibration[0] == 3 {
            let start = page0::CALIBRATION_PROFILE as usize;
            p0[start..start + CALIBRATION_PROFILE_LEN].copy_from_slice(&self.own_profile);
        }
        if self.refreshed_tick == Some(tick) {
            return;
        }
        self.refreshed_tick = Some(tick);
        let data = page0::ACC_DATA as usize..page0::TEMP as usize;
        if self.mode == OperatingMode::Config {
            self.pages[0][data].fill(0);
            return;
        }
        let t_s = (tick * 10 * MS) as f64 * 1e-9;
        let (hip, rate) = self.motion.hip(t_s);
        let hip = if self.fault_due(self.config.faults.jump_after_s, now_ns) {
            hip + JUMP_RAD
        } else {
            hip
        };
        let m = &self.config.mounting;
        let world_from_chip =
            m.world_from_sensor(hip + m.standing_offset_rad(), 0.0, self.config.heading_rad);
        let p0 = &self.pages[0];
        let remap = remap_matrix(
            p0[page0::AXIS_MAP_CONFIG as usize],
            p0[page0::AXIS_MAP_SIGN as usize],
        )
        .unwrap_or_else(Matrix3::identity);
        // A mirroring remap has no quaternion: report the negated frame's.
        let proper = if remap.determinant() > 0.0 {
            remap
        } else {
            -remap
        };
        let chip_from_reported = Rotation3::from_matrix_unchecked(proper.transpose());
        let world_from_reported =
            world_from_chip * UnitQuaternion::from_rotation_matrix(&chip_from_reported);
        let reported_from_world = world_from_reported.inverse();
        let gyro = remap * (m.sensor_from_thigh() * Vector3::new(rate, 0.0, 0.0));
        let gravity = reported_from_world * Vector3::new(0.0, 0.0, STANDARD_GRAVITY);
        let field = reported_from_world * Vector3::new(0.0, 22.0, -40.0);
        let q = if world_from_reported.w < 0.0 {
            UnitQuaternion::new_unchecked(-world_from_reported.into_inner())
        } else {
            world_from_reported
        };
        let (heading, roll, pitch) = quaternion_to_euler(&q);
        // LSB per radian in either unit: 900/rad, or 16/° = 16·180/π per rad.
        let euler_lsb = if units & unit_sel::EUL_RAD != 0 {
            scale::EULER_LSB_PER_RAD
        } else {
            scale::EULER_LSB_PER_DEG.to_degrees()
        };
        let gyro_scale = if units & unit_sel::GYR_RPS != 0 {
            scale::GYRO_LSB_PER_RPS
        } else {
            scale::GYRO_LSB_PER_DPS.to_degrees()
        };
        let acc_scale = if units & unit_sel::ACC_MG != 0 {
            1000.0 / STANDARD_GRAVITY
        } else {
            scale::ACC_LSB_PER_MS2
        };
        let fusion = self.mode.is_fusion();
        let noise = self.rng.random_range(-0.02..0.02);
        let mut put = |reg: u8, values: &[f64]| {
            for (i, v) in values.iter().enumerate() {
                let raw = v.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
                let at = reg as usize + 2 * i;
                self.pages[0][at..at + 2].copy_from_slice(&raw.to_le_bytes());
            }
        };
        let acc = (gravity * acc_scale).add_scalar(noise);
        put(page0::ACC_DATA, acc.as_slice());
        put(page0::MAG_DATA, (field * scale::MAG_LSB_PER_UT).as_slice());
        put(page0::GYR_DATA, (gyro * gyro_scale).as_slice());
        if fusion {
            put(
                page0::EUL_DATA,
                &[heading * euler_lsb, roll * euler_lsb, pitch * euler_lsb],
            );
            let qc = q.coords; // x, y, z, w
            let s = scale::QUATERNION_LSB;
            put(page0::QUA_DATA, &[qc.w * s, qc.x * s, qc.y * s, qc.z * s]);
            put(page0::LIA_DATA, &[0.0, 0.0, 0.0]);
            put(page0::GRV_DATA, (gravity * acc_scale).as_slice());
        } else {
            put(page0::EUL_DATA, &[0.0; 3]);
            put(page0::QUA_DATA, &[0.0; 4]);
            put(page0::LIA_DATA, &[0.0; 3]);
            put(page0::GRV_DATA, &[0.0; 3]);
        }
    }
}

/// Serves `emulator` on `master` until `stop` is set or the disconnect
/// fault hangs the line up. Replies are sent after their transmission time
/// at 115200 baud (10 bits a byte) and any injected delay.
pub fn serve(
    mut master: PtyMaster,
    keep_alive: PtyKeepAlive,
    mut emulator: Emulator,
    stop: Arc<AtomicBool>,
) -> std::io::Result<()> {
    const BYTE_NS: u64 = 1_000_000_000 * 10 / 115_200;
    let started = Instant::now();
    let now_ns = || started.elapsed().as_nanos() as u64;
    let disconnect_at_s = emulator.faults().disconnect_after_s;
    let mut buffer = [0u8; 512];
    let mut out = Vec::new();
    let mut pending: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut line_free_ns = 0u64;
    while !stop.load(Ordering::Relaxed) {
        if emulator.fault_due(disconnect_at_s, now_ns()) {
            break;
        }
        let wait = pending
            .iter()
            .map(|(at, _)| at.saturating_sub(now_ns()))
            .min()
            .unwrap_or(5 * MS)
            .min(5 * MS);
        let n = master.read(&mut buffer, Duration::from_nanos(wait.max(100_000)))?;
        let now = now_ns();
        out.clear();
        emulator.receive(&buffer[..n], now, &mut out);
        emulator.poll(now, &mut out);
        for reply in out.drain(..) {
            // Replies go out one after another, each taking its time on the line.
            let start = (now + reply.delay_ns).max(line_free_ns);
            let done = start + reply.bytes.len() as u64 * BYTE_NS;
            line_free_ns = done;
            pending.push((done, reply.bytes));
        }
        let now = now_ns();
        let mut i = 0;
        while i < pending.len() {
            if pending[i].0 <= now {
                let (_, bytes) = pending.remove(i);
                master.write_all(&bytes)?;
            } else {
                i += 1;
            }
        }
    }
    drop(master);
    drop(keep_alive);
    Ok(())
}

impl FromStr for Faults {
    type Err = FaultSpecError;
    /// Comma-separated fault specs, as [`Faults::add`] takes them.
    fn from_str(s: &str) -> Result<Self, FaultSpecError> {
        let mut f = Faults::default();
        for spec in s.split(',').filter(|p| !p.trim().is_empty()) {
            f.add(spec.trim())?;
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn emulator() -> Emulator {
        Emulator::new(
            EmulatorConfig::default(),
            Box::new(Swing {
                offset_rad: 0.2,
                amplitude_rad: 0.4,
                frequency_hz: 1.0,
            }),
        )
    }

    fn ask(e: &mut Emulator, request: &[u8], now_ns: u64) -> Vec<u8> {
        let mut out = Vec::new();
        e.receive(request, now_ns, &mut out);
        out.into_iter().flat_map(|o| o.bytes).collect()
    }

    #[test]
    fn reads_chip_id_and_rejects_bad_requests() {
        let mut e = emulator();
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x00, 0x01], 0),
            [0xBB, 0x01, 0xA0]
        );
        assert_eq!(ask(&mut e, &[0x55], 0), [0xEE, 0x06]);
        assert_eq!(ask(&mut e, &[0xAA, 0x01, 0x00, 0x00], 0), [0xEE, 0x09]);
        assert_eq!(ask(&mut e, &[0xAA, 0x01, 0x00, 0x81], 0), [0xEE, 0x08]);
        assert_eq!(ask(&mut e, &[0xAA, 0x01, 0x70, 0x20], 0), [0xEE, 0x04]);
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x00, 0x01, 0x12], 0),
            [0xEE, 0x05],
            "CHIP_ID is read-only"
        );
        // A request cut short is answered RECEIVE_CHARACTER_TIMEOUT.
        assert_eq!(ask(&mut e, &[0xAA, 0x01], 0), Vec::<u8>::new());
        let mut out = Vec::new();
        e.poll(CHARACTER_TIMEOUT_NS + 1, &mut out);
        assert_eq!(out[0].bytes, [0xEE, 0x0A]);
    }

    #[test]
    fn mode_switches_take_the_datasheet_times_and_config_registers_lock() {
        let mut e = emulator();
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x3D, 0x01, 0x0C], 0),
            [0xEE, 0x01]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x00, 0x01], 6 * MS),
            [0xEE, 0x07],
            "busy switching"
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x3D, 0x01], 7 * MS),
            [0xBB, 0x01, 0x0C]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x3B, 0x01, 0x06], 8 * MS),
            [0xEE, 0x05],
            "UNIT_SEL is writable only in CONFIG mode"
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x3D, 0x01, 0x00], 10 * MS),
            [0xEE, 0x01]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x3D, 0x01], 28 * MS),
            [0xEE, 0x07]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x3D, 0x01], 29 * MS),
            [0xBB, 0x01, 0x00]
        );
    }

    #[test]
    fn a_reset_is_deaf_then_answers_within_650_ms_with_defaults() {
        let mut e = emulator();
        ask(&mut e, &[0xAA, 0x00, 0x3B, 0x01, 0x06], 0);
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x3F, 0x01, 0x20], MS),
            [0xEE, 0x01]
        );
        assert!(ask(&mut e, &[0xAA, 0x01, 0x00, 0x01], 300 * MS).is_empty());
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x00, 0x01], 650 * MS),
            [0xBB, 0x01, 0xA0]
        );
        assert_eq!(e.register(0, page0::UNIT_SEL), 0x80);
    }

    #[test]
    fn page_one_holds_the_sensor_configuration() {
        let mut e = emulator();
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x07, 0x01, 0x01], 0),
            [0xEE, 0x01]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x08, 0x01], 0),
            [0xBB, 0x01, 0x0D]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x08, 0x01, 0x0E], 0),
            [0xEE, 0x01]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x08, 0x01], 0),
            [0xBB, 0x01, 0x0E]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x07, 0x01, 0x00], 0),
            [0xEE, 0x01]
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x01, 0x00, 0x01], 0),
            [0xBB, 0x01, 0xA0]
        );
    }

    #[test]
    fn the_emulator_refuses_a_remap_that_repeats_an_axis() {
        let mut e = emulator();
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x41, 0x01, 0x00], 0),
            [0xEE, 0x01]
        );
        assert_eq!(
            e.register(0, page0::AXIS_MAP_CONFIG),
            0x24,
            "a repeated axis is ignored"
        );
        assert_eq!(
            ask(&mut e, &[0xAA, 0x00, 0x41, 0x02, 0x21, 0x04], 0),
            [0xEE, 0x01]
        );
        assert_eq!((e.register(0, 0x41), e.register(0, 0x42)), (0x21, 0x04));
    }

    #[test]
    fn timed_faults_parse_and_wait_for_the_run_clock() {
        let f: Faults = "noise=1,overrun-from=2,jump=3,calibration-lost=4"
            .parse()
            .unwrap();
        assert_eq!(
            (
                f.noise_after_s,
                f.overrun_after_s,
                f.jump_after_s,
                f.calibration_lost_after_s
            ),
            (Some(1.0), Some(2.0), Some(3.0), Some(4.0))
        );
        let clock = exohal_hal::RunClock::for_run();
        let e = Emulator::new(
            EmulatorConfig {
                faults: f,
                fault_clock: Some(clock.clone()),
                ..EmulatorConfig::default()
            },
            Box::new(Swing {
                offset_rad: 0.0,
                amplitude_rad: 0.0,
                frequency_hz: 1.0,
            }),
        );
        // Before the run starts nothing is due, however long the emulator
        // has been up.
        assert!(!e.fault_due(Some(0.0), 10_000_000_000));
        clock.set_origin(exohal_hal::transport::clock::monotonic_ns() - 1_500_000_000);
        assert!(e.fault_due(Some(1.0), 0));
        assert!(!e.fault_due(Some(2.0), 0));
        // Without a run clock, the emulator's own time counts.
        let alone = Emulator::new(
            EmulatorConfig::default(),
            Box::new(Swing {
                offset_rad: 0.0,
                amplitude_rad: 0.0,
                frequency_hz: 1.0,
            }),
        );
        assert!(alone.fault_due(Some(1.0), 1_000_000_000));
        assert!(!alone.fault_due(Some(1.0), 999_999_999));
    }

    #[test]
    fn fault_specs_parse_and_bad_ones_say_why() {
        let f: Faults = "drop=0.1,garbage=0.05,overrun=0.02:5,slow=30,disconnect=2"
            .parse()
            .unwrap();
        assert_eq!(f.drop, 0.1);
        assert_eq!(f.overrun_burst, 5);
        assert_eq!((f.slow, f.slow_ms), (1.0, 30.0));
        assert_eq!(f.disconnect_after_s, Some(2.0));
        for (bad, why) in [
            ("drop", SpecFault::NoValue),
            ("drop=2", SpecFault::NotAProbability(2.0)),
            ("overrun=0.1:0", SpecFault::Burst),
            ("warp=1", SpecFault::Unknown("warp".into())),
            ("slow=-3", SpecFault::NotANumber("-3".into())),
        ] {
            let e = bad.parse::<Faults>().unwrap_err();
            assert_eq!(
                e,
                FaultSpecError {
                    spec: bad.into(),
                    why
                }
            );
            assert!(e.to_string().contains(bad), "{e}");
        }
    }
}
