//! An AK60-6 on the bus, without I/O: frames in, frames out, at times the
//! caller gives (the bus, or an slcan server, carries them).
//!
//! It runs servo mode, legacy MIT mode or V3 MIT mode. The dynamics are the
//! issue's model: a first-order velocity loop (0.1 s by default) inside the
//! torque and speed limits, the current that torque takes, and I²R heating
//! of a lumped winding that trips the over-temperature error at 100 °C (the
//! drive then lets go). Servo and V3 firmware upload the `0x29xx` feedback
//! periodically (50 Hz by default, as motors ship); legacy MIT firmware
//! answers each command, on identifier 0 or with 6 bytes if asked to (the
//! quirks of old firmware).

use crate::firmware::Firmware;
use crate::mit::{self, MitCommand, MitRanges, MitReply, Special, TemperatureByte};
use crate::servo::{self, MotorErrorCode, PositionSide, ServoCommand, ServoFeedback};
use exohal_hal::transport::can::CanFrame;

/// The emulated drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmulatorConfig {
    /// Its driver id.
    pub driver_id: u8,
    /// Its firmware.
    pub firmware: Firmware,
    /// Periodic feedback rate, Hz (servo and V3).
    pub feedback_hz: f64,
    /// Time constant of the velocity loop, s.
    pub velocity_time_constant_s: f64,
    /// Output torque limit, N·m (peak 9).
    pub max_torque_nm: f64,
    /// Output speed limit, rad/s.
    pub max_speed_rad_s: f64,
    /// Output-side torque constant, N·m/A (0.119 × 6).
    pub torque_constant_nm_a: f64,
    /// Reflected inertia at the output, kg·m².
    pub inertia_kg_m2: f64,
    /// Coulomb (dry) friction at the output, N·m: a torque below it does
    /// not move the shaft from rest.
    pub coulomb_friction_nm: f64,
    /// Viscous friction at the output, N·m per rad/s.
    pub viscous_friction_nm_s: f64,
    /// Phase resistance, Ω.
    pub resistance_ohm: f64,
    /// Heat capacity of the winding, J/K.
    pub heat_capacity_j_k: f64,
    /// Thermal resistance to ambient, K/W.
    pub thermal_resistance_k_w: f64,
    /// Ambient temperature, °C.
    pub ambient_c: f64,
    /// Over-temperature trip, °C.
    pub trip_c: f64,
    /// Legacy MIT: reply on identifier 0 (the driver in byte 0).
    pub reply_on_id_zero: bool,
    /// Legacy MIT: 6-byte replies without temperature and error.
    pub six_byte_replies: bool,
    /// Which shaft the feedback's position is of.
    pub position_side: PositionSide,
    /// MIT ranges; `None`: the firmware's (AKA V3 for V3, the driver
    /// manual's for legacy).
    pub mit_ranges: Option<MitRanges>,
    /// How legacy replies encode the temperature.
    pub temperature_byte: TemperatureByte,
    /// CAN command timeout, s: a driving drive that receives no command for
    /// this long lets go by itself (0: never). Real drives have it as a
    /// setting; it is what releases the motors after SIGKILL, when no
    /// process is left to do it (docs/hardware.md).
    pub command_timeout_s: f64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            driver_id: 1,
            firmware: Firmware::Servo,
            feedback_hz: 50.0,
            velocity_time_constant_s: 0.1,
            max_torque_nm: 9.0,
            max_speed_rad_s: 40.0,
            torque_constant_nm_a: 0.119 * 6.0,
            inertia_kg_m2: 0.002,
            coulomb_friction_nm: 0.05,
            viscous_friction_nm_s: 0.01,
            resistance_ohm: 0.3,
            heat_capacity_j_k: 20.0,
            thermal_resistance_k_w: 2.0,
            ambient_c: 25.0,
            trip_c: 100.0,
            reply_on_id_zero: false,
            six_byte_replies: false,
            position_side: PositionSide::Output,
            mit_ranges: None,
            temperature_byte: TemperatureByte::Celsius,
            command_timeout_s: 0.0,
        }
    }
}

/// What the drive is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Drive {
    /// No current: the shaft coasts.
    Free,
    Current(f64),
    Speed(f64),
    Position(f64),
    Mit(MitCommand),
}

/// The emulated AK60-6.
#[derive(Clone, Debug)]
pub struct Ak60Emulator {
    config: EmulatorConfig,
    ranges: MitRanges,
    drive: Drive,
    mit_entered: bool,
    position_rad: f64,
    velocity_rad_s: f64,
    current_a: f64,
    temperature_c: f64,
    error: MotorErrorCode,
    t_ns: Option<u64>,
    next_feedback_ns: u64,
    last_command_ns: u64,
    speed_offset_rad_s: f64,
    command_timeouts: u64,
}

impl Ak60Emulator {
    /// A drive at rest at position 0, ambient temperature, no error.
    pub fn new(config: EmulatorConfig) -> Self {
        Self {
            ranges: config
                .mit_ranges
                .unwrap_or(config.firmware.default_ranges()),
            drive: Drive::Free,
            mit_entered: false,
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            current_a: 0.0,
            temperature_c: config.ambient_c,
            error: MotorErrorCode::None,
            t_ns: None,
            next_feedback_ns: 0,
            last_command_ns: 0,
            speed_offset_rad_s: 0.0,
            command_timeouts: 0,
            config,
        }
    }

    /// The winding and its surroundings are at `temperature_c` (a blocked
    /// vent, a hot day): it reads that, and stays there (an injected fault).
    pub fn overheat(&mut self, temperature_c: f64) {
        self.temperature_c = temperature_c;
        self.config.ambient_c = temperature_c;
    }

    /// The speed loop runs `offset_rad_s` off every target from now on (a
    /// corrupted speed reference: an injected fault).
    pub fn offset_speed(&mut self, offset_rad_s: f64) {
        self.speed_offset_rad_s = offset_rad_s;
    }

    /// How often the command timeout released the drive.
    pub fn command_timeouts(&self) -> u64 {
        self.command_timeouts
    }

    /// Output position, rad.
    pub fn position_rad(&self) -> f64 {
        self.position_rad
    }

    /// Output velocity, rad/s.
    pub fn velocity_rad_s(&self) -> f64 {
        self.velocity_rad_s
    }

    /// Winding temperature, °C.
    pub fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    /// The error the drive reports.
    pub fn error(&self) -> MotorErrorCode {
        self.error
    }

    /// Whether the drive applies any torque.
    pub fn is_driving(&self) -> bool {
        self.drive != Drive::Free
    }

    /// Makes the drive report `error` and let go (an injected fault).
    pub fn inject(&mut self, error: MotorErrorCode) {
        self.error = error;
        if error != MotorErrorCode::None {
            self.drive = Drive::Free;
        }
    }

    /// Takes one frame off the bus at `now_ns`; returns the periodic
    /// feedback that fell due meanwhile, then the replies. Frames for other
    /// drivers, and frames the firmware does not speak, are ignored, as a
    /// drive ignores them.
    pub fn receive(&mut self, frame: &CanFrame, now_ns: u64) -> Vec<CanFrame> {
        let mut out = self.advance(now_ns);
        out.extend(self.respond(frame));
        out
    }

    fn respond(&mut self, frame: &CanFrame) -> Vec<CanFrame> {
        let id = self.config.driver_id;
        match self.config.firmware {
            Firmware::Servo => {
                if let Ok((to, command)) = servo::decode_command(frame)
                    && to == id
                {
                    self.servo_command(command);
                }
                Vec::new()
            }
            Firmware::MitV3 => {
                if let Ok((to, command)) = mit::decode_v3(frame, &self.ranges)
                    && to == id
                {
                    self.set_drive(Drive::Mit(command));
                }
                Vec::new()
            }
            Firmware::MitLegacy => {
                if frame.is_extended() || frame.id() != id as u32 {
                    return Vec::new();
                }
                match Special::of(frame.data()) {
                    Some(Special::Enter) => self.mit_entered = true,
                    Some(Special::Exit) => {
                        self.mit_entered = false;
                        self.drive = Drive::Free;
                    }
                    Some(Special::SetZero) => self.position_rad = 0.0,
                    None => match mit::decode_legacy(frame, &self.ranges) {
                        Ok((_, command)) if self.mit_entered => self.set_drive(Drive::Mit(command)),
                        _ => return Vec::new(),
                    },
                }
                vec![self.legacy_reply()]
            }
        }
    }

    fn servo_command(&mut self, command: ServoCommand) {
        match command {
            ServoCommand::Current { amps } => self.set_drive(Drive::Current(amps)),
            ServoCommand::CurrentBrake { amps } => {
                self.set_drive(Drive::Current(-amps * self.velocity_rad_s.signum()))
            }
            ServoCommand::Duty { duty } => {
                self.set_drive(Drive::Speed(duty * self.config.max_speed_rad_s))
            }
            ServoCommand::Speed { rad_s } => self.set_drive(Drive::Speed(rad_s)),
            ServoCommand::Position { rad } | ServoCommand::PositionSpeed { rad, .. } => {
                self.set_drive(Drive::Position(rad))
            }
            ServoCommand::SetOrigin { .. } => self.position_rad = 0.0,
        }
    }

    fn set_drive(&mut self, drive: Drive) {
        self.last_command_ns = self.t_ns.unwrap_or(0);
        // A drive in error stays free until the error clears.
        if self.error == MotorErrorCode::None {
            self.drive = match drive {
                Drive::Current(0.0) => Drive::Free,
                d => d,
            };
        }
    }

    fn legacy_reply(&self) -> CanFrame {
        let reply = MitReply {
            driver_id: self.config.driver_id,
            position_rad: self.position_rad,
            velocity_rad_s: self.velocity_rad_s,
            torque_nm: self.current_a * self.config.torque_constant_nm_a,
            temperature_c: Some(self.temperature_c),
            error: Some(self.error),
        };
        let frame = mit::encode_legacy_reply(&reply, &self.ranges, self.config.temperature_byte);
        let id = if self.config.reply_on_id_zero {
            0
        } else {
            frame.id()
        };
        let len = if self.config.six_byte_replies { 6 } else { 8 };
        CanFrame::new(id, false, &frame.data()[..len]).unwrap_or(frame)
    }

    /// The friction torque at `velocity_rad_s` (opposing it), N·m.
    fn friction_nm(&self, velocity_rad_s: f64) -> f64 {
        let c = &self.config;
        c.coulomb_friction_nm * sign(velocity_rad_s) + c.viscous_friction_nm_s * velocity_rad_s
    }

    /// The torque the drive asks for now, N·m, before the limit. The
    /// velocity loop's integral action cancels friction in steady state,
    /// modelled as compensating it outright, so that the closed loop is
    /// first order.
    fn demanded_torque(&self) -> f64 {
        let c = &self.config;
        let velocity_loop = |target: f64| {
            let target =
                (target + self.speed_offset_rad_s).clamp(-c.max_speed_rad_s, c.max_speed_rad_s);
            let v = self.velocity_rad_s;
            // From rest, the friction to overcome is ahead, toward the target.
            let compensation = if v == 0.0 {
                c.coulomb_friction_nm * sign(target)
            } else {
                self.friction_nm(v)
            };
            c.inertia_kg_m2 * (target - v) / c.velocity_time_constant_s + compensation
        };
        match self.drive {
            Drive::Free => 0.0,
            Drive::Current(a) => a * c.torque_constant_nm_a,
            Drive::Speed(v) => velocity_loop(v),
            Drive::Position(p) => velocity_loop(10.0 * (p - self.position_rad)),
            Drive::Mit(m) => {
                m.kp * (m.position_rad - self.position_rad)
                    + m.kd * (m.velocity_rad_s - self.velocity_rad_s)
                    + m.torque_nm
            }
        }
    }

    /// Lets time pass to `now_ns` (1 ms steps); returns the periodic
    /// feedback frames due meanwhile (servo and V3 firmware).
    pub fn advance(&mut self, now_ns: u64) -> Vec<CanFrame> {
        let mut out = Vec::new();
        let mut t = *self.t_ns.get_or_insert(now_ns);
        let periodic = self.config.firmware != Firmware::MitLegacy && self.config.feedback_hz > 0.0;
        let period_ns = (1e9 / self.config.feedback_hz.max(1e-3)) as u64;
        while t < now_ns {
            let timeout_ns = (self.config.command_timeout_s * 1e9) as u64;
            if timeout_ns > 0
                && self.drive != Drive::Free
                && t.saturating_sub(self.last_command_ns) > timeout_ns
            {
                self.drive = Drive::Free;
                self.command_timeouts += 1;
            }
            let step_ns = (now_ns - t).min(1_000_000);
            let dt = step_ns as f64 * 1e-9;
            let c = self.config;
            let torque = self
                .demanded_torque()
                .clamp(-c.max_torque_nm, c.max_torque_nm);
            self.current_a = torque / c.torque_constant_nm_a;
            let v = self.velocity_rad_s;
            if v == 0.0 && torque.abs() <= c.coulomb_friction_nm {
                // Stiction: at rest, a torque below dry friction moves nothing.
            } else {
                let friction = if v == 0.0 {
                    c.coulomb_friction_nm * sign(torque)
                } else {
                    self.friction_nm(v)
                };
                let next = v + (torque - friction) / c.inertia_kg_m2 * dt;
                // Friction stops the shaft; it does not turn it round.
                self.velocity_rad_s =
                    if v != 0.0 && sign(next) != sign(v) && torque.abs() <= c.coulomb_friction_nm {
                        0.0
                    } else {
                        next.clamp(-c.max_speed_rad_s, c.max_speed_rad_s)
                    };
            }
            self.position_rad += self.velocity_rad_s * dt;
            let heating = self.current_a * self.current_a * c.resistance_ohm;
            let cooling = (self.temperature_c - c.ambient_c) / c.thermal_resistance_k_w;
            self.temperature_c += (heating - cooling) / c.heat_capacity_j_k * dt;
            if self.temperature_c >= c.trip_c && self.error == MotorErrorCode::None {
                self.inject(MotorErrorCode::MotorOverTemperature);
            }
            t += step_ns;
            if periodic && t >= self.next_feedback_ns {
                // On the period's grid, so that the rate does not drift with
                // how finely time is stepped; after a long gap, from now.
                self.next_feedback_ns = if self.next_feedback_ns + period_ns > t {
                    self.next_feedback_ns + period_ns
                } else {
                    t + period_ns
                };
                out.push(self.feedback());
            }
        }
        self.t_ns = Some(t);
        out
    }

    /// The `0x29xx` feedback frame now.
    pub fn feedback(&self) -> CanFrame {
        servo::encode_feedback(
            &ServoFeedback {
                driver_id: self.config.driver_id,
                position_rad: self.position_rad,
                velocity_rad_s: self.velocity_rad_s,
                current_a: self.current_a,
                temperature_c: self.temperature_c,
                error: self.error,
            },
            self.config.position_side,
        )
    }
}

/// -1, 0 or 1 (`f64::signum` is 1 at 0).
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mit::encode_special;
    use crate::servo::{PositionSide, decode_feedback, encode_command};

    const MS: u64 = 1_000_000;

    fn servo_drive() -> Ak60Emulator {
        Ak60Emulator::new(EmulatorConfig::default())
    }

    #[test]
    fn without_commands_a_driving_drive_lets_go_after_its_can_timeout() {
        let mut m = Ak60Emulator::new(EmulatorConfig {
            command_timeout_s: 0.25,
            ..EmulatorConfig::default()
        });
        m.advance(0);
        let command = encode_command(1, &ServoCommand::Speed { rad_s: 10.0 }).unwrap();
        // Commands every 10 ms keep it driving.
        for k in 0..50 {
            m.receive(&command, k * 10 * MS);
        }
        m.advance(600 * MS);
        assert!(m.is_driving(), "fresh commands: still driving");
        // Then the process is killed: nothing more comes.
        m.advance(740 * MS);
        assert!(
            m.is_driving(),
            "250 ms have not passed since the last command"
        );
        m.advance(760 * MS);
        assert!(!m.is_driving(), "the drive let go by itself");
        assert_eq!(m.command_timeouts(), 1);
        // A drive with the timeout off (the factory setting) never lets go.
        let mut factory = servo_drive();
        factory.advance(0);
        factory.receive(&command, 0);
        factory.advance(5000 * MS);
        assert!(factory.is_driving());
    }

    #[test]
    fn a_speed_offset_and_a_hot_winding_are_what_the_faults_inject() {
        let mut m = servo_drive();
        m.advance(0);
        m.offset_speed(8.0);
        m.receive(
            &encode_command(1, &ServoCommand::Speed { rad_s: 2.0 }).unwrap(),
            0,
        );
        m.advance(1000 * MS);
        assert!(
            (m.velocity_rad_s() - 10.0).abs() < 0.2,
            "{}",
            m.velocity_rad_s()
        );
        m.overheat(90.0);
        m.receive(
            &encode_command(1, &ServoCommand::Current { amps: 0.0 }).unwrap(),
            1000 * MS,
        );
        m.advance(3000 * MS);
        assert!(
            (m.temperature_c() - 90.0).abs() < 0.5,
            "{}",
            m.temperature_c()
        );
        assert_eq!(
            m.error(),
            MotorErrorCode::None,
            "hot, but below the drive's own trip"
        );
    }

    #[test]
    fn servo_feedback_comes_at_50_hz_and_follows_a_speed_command_first_order() {
        let mut m = servo_drive();
        m.advance(0);
        let command = encode_command(1, &ServoCommand::Speed { rad_s: 10.0 }).unwrap();
        m.receive(&command, 0);
        let frames = m.advance(1000 * MS);
        assert!(
            (49..=51).contains(&frames.len()),
            "{} feedback frames in 1 s",
            frames.len()
        );
        // After one time constant 63 %, after five 99 %.
        let mut at_tau = servo_drive();
        at_tau.advance(0);
        at_tau.receive(&command, 0);
        at_tau.advance(100 * MS);
        assert!(
            (at_tau.velocity_rad_s() - 6.32).abs() < 0.2,
            "{}",
            at_tau.velocity_rad_s()
        );
        let last = decode_feedback(frames.last().unwrap(), PositionSide::Output).unwrap();
        assert!((last.velocity_rad_s - 10.0).abs() < 0.1, "{last:?}");
        assert!(last.position_rad > 8.0, "it moved: {last:?}");
        // Frames for another driver are ignored.
        let other = encode_command(2, &ServoCommand::Speed { rad_s: -10.0 }).unwrap();
        m.receive(&other, 1000 * MS);
        m.advance(1500 * MS);
        assert!(m.velocity_rad_s() > 9.9);
    }

    #[test]
    fn the_feedback_rate_does_not_drift_with_uneven_steps() {
        // Advanced every 1.07 ms (a serving loop's 1 ms wait plus work):
        // still 200 frames a second at 200 Hz.
        let mut m = Ak60Emulator::new(EmulatorConfig {
            feedback_hz: 200.0,
            ..EmulatorConfig::default()
        });
        let frames: usize = (0..=934u64).map(|i| m.advance(i * 1_070_000).len()).sum();
        assert!((199..=201).contains(&frames), "{frames} frames in 1 s");
    }

    #[test]
    fn feedback_keeps_its_rate_when_commands_arrive_between_advances() {
        // A command every 10 ms, taken at a later time than the last
        // advance: the feedback that fell due in between comes with the
        // replies, not lost.
        let mut m = servo_drive();
        let command = encode_command(1, &ServoCommand::Speed { rad_s: 1.0 }).unwrap();
        let mut feedback = 0;
        for tick in 0..100u64 {
            feedback += m.advance(tick * 10 * MS).len();
            feedback += m.receive(&command, tick * 10 * MS + 7 * MS).len();
        }
        assert!((49..=51).contains(&feedback), "{feedback} frames in 1 s");
    }

    #[test]
    fn torque_saturates_and_holding_current_trips_over_temperature() {
        let mut m = servo_drive();
        m.advance(0);
        m.receive(
            &encode_command(1, &ServoCommand::Current { amps: 60.0 }).unwrap(),
            0,
        );
        m.advance(10 * MS);
        assert!(
            (m.current_a - 9.0 / (0.119 * 6.0)).abs() < 1e-9,
            "limited to 9 N·m: {} A",
            m.current_a
        );
        // Hold 12.6 A against a stalled shaft: 48 W into 20 J/K behind
        // 2 K/W settles at 120 °C with a 40 s time constant, so it passes
        // 100 °C after about a minute.
        let mut stalled = Ak60Emulator::new(EmulatorConfig {
            max_speed_rad_s: 0.0,
            ..EmulatorConfig::default()
        });
        stalled.advance(0);
        stalled.receive(
            &encode_command(1, &ServoCommand::Current { amps: 12.6 }).unwrap(),
            0,
        );
        let frames = stalled.advance(50_000 * MS);
        assert_eq!(
            stalled.error(),
            MotorErrorCode::None,
            "{} °C at 50 s",
            stalled.temperature_c()
        );
        let frames = [frames, stalled.advance(90_000 * MS)].concat();
        assert_eq!(stalled.error(), MotorErrorCode::MotorOverTemperature);
        assert!(!stalled.is_driving(), "the drive let go");
        let last = decode_feedback(frames.last().unwrap(), PositionSide::Output).unwrap();
        assert_eq!(last.error, MotorErrorCode::MotorOverTemperature);
        assert!(last.current_a.abs() < 0.01);
        // It cools; a new command is refused while the error stands.
        stalled.receive(
            &encode_command(1, &ServoCommand::Current { amps: 1.0 }).unwrap(),
            90_000 * MS,
        );
        assert!(!stalled.is_driving());
    }

    #[test]
    fn dry_friction_holds_a_released_shaft_and_stops_a_coasting_one() {
        // Legacy MIT's "zero" torque is 12-bit quantized: about 0.0037 N·m.
        let mut m = Ak60Emulator::new(EmulatorConfig {
            firmware: Firmware::MitLegacy,
            ..EmulatorConfig::default()
        });
        m.receive(&encode_special(1, Special::Enter), 0);
        let release =
            mit::encode_legacy(1, &MitCommand::RELEASE, &MitRanges::DRIVER_MANUAL_V1_0_18).unwrap();
        m.receive(&release, 0);
        m.advance(2000 * MS);
        assert_eq!(m.velocity_rad_s(), 0.0);
        assert_eq!(m.position_rad(), 0.0);
        // Spun up, then let go, the shaft comes to rest and stays there.
        let mut s = servo_drive();
        s.receive(
            &encode_command(1, &ServoCommand::Speed { rad_s: 10.0 }).unwrap(),
            0,
        );
        s.advance(1000 * MS);
        s.receive(
            &encode_command(1, &ServoCommand::Current { amps: 0.0 }).unwrap(),
            1000 * MS,
        );
        s.advance(3000 * MS);
        assert_eq!(s.velocity_rad_s(), 0.0);
        let at_rest = s.position_rad();
        s.advance(4000 * MS);
        assert_eq!(s.position_rad(), at_rest);
    }

    #[test]
    fn legacy_mit_answers_each_frame_and_obeys_only_once_entered() {
        let mut m = Ak60Emulator::new(EmulatorConfig {
            firmware: Firmware::MitLegacy,
            ..EmulatorConfig::default()
        });
        let r = MitRanges::DRIVER_MANUAL_V1_0_18;
        let hold = MitCommand {
            position_rad: 1.0,
            kp: 20.0,
            kd: 1.0,
            ..MitCommand::RELEASE
        };
        let command = mit::encode_legacy(1, &hold, &r).unwrap();
        assert!(
            m.receive(&command, 0).is_empty(),
            "not in MIT mode yet: no answer, no motion"
        );
        let replies = m.receive(&encode_special(1, Special::Enter), 0);
        assert_eq!(replies.len(), 1);
        assert!(
            m.advance(100 * MS).is_empty(),
            "legacy firmware uploads nothing by itself"
        );
        m.receive(&command, 100 * MS);
        let reply = m.receive(&command, 2000 * MS).pop().unwrap();
        let decoded = mit::decode_legacy_reply(&reply, &r, TemperatureByte::Celsius).unwrap();
        assert!((decoded.position_rad - 1.0).abs() < 0.01, "{decoded:?}");
        m.receive(&encode_special(1, Special::Exit), 2000 * MS);
        assert!(!m.is_driving(), "exit lets go");
    }

    #[test]
    fn old_firmware_quirks_replies_on_id_zero_and_six_bytes() {
        let mut m = Ak60Emulator::new(EmulatorConfig {
            firmware: Firmware::MitLegacy,
            driver_id: 5,
            reply_on_id_zero: true,
            six_byte_replies: true,
            ..EmulatorConfig::default()
        });
        let reply = m
            .receive(&encode_special(5, Special::Enter), 0)
            .pop()
            .unwrap();
        assert_eq!(reply.id(), 0);
        assert_eq!(reply.data().len(), 6);
        assert_eq!(reply.data()[0], 5, "the driver in byte 0");
    }

    #[test]
    fn v3_mit_commands_move_it_and_feedback_is_the_servo_frame() {
        let mut m = Ak60Emulator::new(EmulatorConfig {
            firmware: Firmware::MitV3,
            ..EmulatorConfig::default()
        });
        m.advance(0);
        let spin = MitCommand {
            velocity_rad_s: 5.0,
            kd: 2.0,
            ..MitCommand::RELEASE
        };
        assert!(
            m.receive(&mit::encode_v3(1, &spin, &MitRanges::AKA_V3).unwrap(), 0)
                .is_empty()
        );
        let frames = m.advance(500 * MS);
        let last = decode_feedback(frames.last().unwrap(), PositionSide::Output).unwrap();
        assert!((last.velocity_rad_s - 5.0).abs() < 0.2, "{last:?}");
    }
}
