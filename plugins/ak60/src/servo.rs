//! Servo mode (AK Series Module Driver Manual V1.0.18 §5.3, AKA manual
//! v3.0.0 §4): 29-bit identifiers `(mode << 8) | driver_id`, big-endian
//! payloads in degrees, ERPM and milliamps, and the periodic feedback frame
//! `0x2900 | driver_id`. Everything here is output-side SI; the frames'
//! units stay inside this module.

use crate::units::{erpm_to_output_rad_s, output_rad_s_to_erpm};
use crate::{CodecError, check};
use exohal_hal::transport::can::CanFrame;

/// The servo-mode command codes (the identifier's high byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ServoMode {
    /// Duty cycle.
    Duty = 0,
    /// Current (torque) loop.
    Current = 1,
    /// Current brake.
    CurrentBrake = 2,
    /// Speed loop.
    Speed = 3,
    /// Position loop.
    Position = 4,
    /// Set the origin.
    SetOrigin = 5,
    /// Position with speed and acceleration limits.
    PositionSpeed = 6,
    /// MIT mode on V3 firmware.
    Mit = 8,
}

impl ServoMode {
    /// The mode of identifier byte `code`.
    pub fn from_code(code: u32) -> Option<ServoMode> {
        Some(match code {
            0 => ServoMode::Duty,
            1 => ServoMode::Current,
            2 => ServoMode::CurrentBrake,
            3 => ServoMode::Speed,
            4 => ServoMode::Position,
            5 => ServoMode::SetOrigin,
            6 => ServoMode::PositionSpeed,
            8 => ServoMode::Mit,
            _ => return None,
        })
    }
}

/// The high byte of the feedback frame's identifier.
pub const FEEDBACK_CODE: u32 = 0x29;

/// A servo-mode command, output-side SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ServoCommand {
    /// Duty cycle, −0.95 to 0.95.
    Duty {
        /// Fraction of the supply.
        duty: f64,
    },
    /// Phase current, ±60 A.
    Current {
        /// A.
        amps: f64,
    },
    /// Brake current, 0 to 60 A.
    CurrentBrake {
        /// A.
        amps: f64,
    },
    /// Output speed, ±100 000 ERPM (about ±124.7 rad/s).
    Speed {
        /// rad/s of the output shaft.
        rad_s: f64,
    },
    /// Output position, ±36 000°.
    Position {
        /// rad of the output shaft.
        rad: f64,
    },
    /// Makes the present position the origin.
    SetOrigin {
        /// Kept across power cycles (else until the next power-up).
        permanent: bool,
    },
    /// Output position with speed and acceleration limits.
    PositionSpeed {
        /// rad.
        rad: f64,
        /// Speed limit, rad/s (±32 767 × 10 ERPM).
        rad_s: f64,
        /// Acceleration limit, rad/s² (±32 767 × 10 ERPM/s).
        rad_s2: f64,
    },
}

impl ServoCommand {
    /// The identifier's mode byte.
    pub fn mode(&self) -> ServoMode {
        match self {
            ServoCommand::Duty { .. } => ServoMode::Duty,
            ServoCommand::Current { .. } => ServoMode::Current,
            ServoCommand::CurrentBrake { .. } => ServoMode::CurrentBrake,
            ServoCommand::Speed { .. } => ServoMode::Speed,
            ServoCommand::Position { .. } => ServoMode::Position,
            ServoCommand::SetOrigin { .. } => ServoMode::SetOrigin,
            ServoCommand::PositionSpeed { .. } => ServoMode::PositionSpeed,
        }
    }
}

/// Largest position a command carries, degrees (i32 of 1e-4°, and the
/// manual's ±36 000°).
const MAX_POSITION_DEG: f64 = 36_000.0;
const MAX_ERPM: f64 = 100_000.0;
const MAX_AMPS: f64 = 60.0;

fn i32_be(v: f64) -> [u8; 4] {
    (v.round() as i32).to_be_bytes()
}

fn servo_id(mode: ServoMode, driver_id: u8) -> u32 {
    ((mode as u32) << 8) | driver_id as u32
}

/// The frame of `command` to driver `driver_id`.
pub fn encode_command(driver_id: u8, command: &ServoCommand) -> Result<CanFrame, CodecError> {
    let mut data = [0u8; 8];
    let len = match *command {
        ServoCommand::Duty { duty } => {
            data[..4].copy_from_slice(&i32_be(check("duty", duty, -0.95, 0.95)? * 100_000.0));
            4
        }
        ServoCommand::Current { amps } => {
            data[..4].copy_from_slice(&i32_be(
                check("current_a", amps, -MAX_AMPS, MAX_AMPS)? * 1000.0,
            ));
            4
        }
        ServoCommand::CurrentBrake { amps } => {
            data[..4].copy_from_slice(&i32_be(
                check("brake_current_a", amps, 0.0, MAX_AMPS)? * 1000.0,
            ));
            4
        }
        ServoCommand::Speed { rad_s } => {
            let max = erpm_to_output_rad_s(MAX_ERPM);
            data[..4].copy_from_slice(&i32_be(output_rad_s_to_erpm(check(
                "speed_rad_s",
                rad_s,
                -max,
                max,
            )?)));
            4
        }
        ServoCommand::Position { rad } => {
            let max = MAX_POSITION_DEG.to_radians();
            data[..4].copy_from_slice(&i32_be(
                check("position_rad", rad, -max, max)?.to_degrees() * 10_000.0,
            ));
            4
        }
        ServoCommand::SetOrigin { permanent } => {
            data[0] = u8::from(permanent);
            1
        }
        ServoCommand::PositionSpeed { rad, rad_s, rad_s2 } => {
            let max_p = MAX_POSITION_DEG.to_radians();
            let max_v = erpm_to_output_rad_s(32_767.0 * 10.0);
            data[..4].copy_from_slice(&i32_be(
                check("position_rad", rad, -max_p, max_p)?.to_degrees() * 10_000.0,
            ));
            let speed = output_rad_s_to_erpm(check("speed_rad_s", rad_s, -max_v, max_v)?) / 10.0;
            let accel =
                output_rad_s_to_erpm(check("acceleration_rad_s2", rad_s2, -max_v, max_v)?) / 10.0;
            data[4..6].copy_from_slice(&(speed.round() as i16).to_be_bytes());
            data[6..8].copy_from_slice(&(accel.round() as i16).to_be_bytes());
            8
        }
    };
    Ok(
        CanFrame::new(servo_id(command.mode(), driver_id), true, &data[..len])
            .unwrap_or_else(|| unreachable!("8-bit driver id, at most 8 bytes")),
    )
}

/// The driver id and command of a servo-mode command frame (what the bus
/// tools and the emulator read).
pub fn decode_command(frame: &CanFrame) -> Result<(u8, ServoCommand), CodecError> {
    if !frame.is_extended() {
        return Err(CodecError::frame(
            frame,
            "servo commands have 29-bit identifiers",
        ));
    }
    let driver_id = (frame.id() & 0xFF) as u8;
    let mode = ServoMode::from_code(frame.id() >> 8)
        .filter(|m| *m != ServoMode::Mit)
        .ok_or_else(|| {
            CodecError::frame(
                frame,
                format!("mode {} is not a servo command", frame.id() >> 8),
            )
        })?;
    let d = frame.data();
    let need = match mode {
        ServoMode::SetOrigin => 1,
        ServoMode::PositionSpeed => 8,
        _ => 4,
    };
    if d.len() != need {
        return Err(CodecError::frame(
            frame,
            format!("{mode:?} carries {need} bytes, not {}", d.len()),
        ));
    }
    let word = || i32::from_be_bytes([d[0], d[1], d[2], d[3]]) as f64;
    let command = match mode {
        ServoMode::Duty => ServoCommand::Duty {
            duty: word() / 100_000.0,
        },
        ServoMode::Current => ServoCommand::Current {
            amps: word() / 1000.0,
        },
        ServoMode::CurrentBrake => ServoCommand::CurrentBrake {
            amps: word() / 1000.0,
        },
        ServoMode::Speed => ServoCommand::Speed {
            rad_s: erpm_to_output_rad_s(word()),
        },
        ServoMode::Position => ServoCommand::Position {
            rad: (word() / 10_000.0).to_radians(),
        },
        ServoMode::SetOrigin => ServoCommand::SetOrigin {
            permanent: d[0] == 1,
        },
        ServoMode::PositionSpeed => ServoCommand::PositionSpeed {
            rad: (word() / 10_000.0).to_radians(),
            rad_s: erpm_to_output_rad_s(i16::from_be_bytes([d[4], d[5]]) as f64 * 10.0),
            rad_s2: erpm_to_output_rad_s(i16::from_be_bytes([d[6], d[7]]) as f64 * 10.0),
        },
        ServoMode::Mit => unreachable!("filtered above"),
    };
    Ok((driver_id, command))
}

/// The error byte of the feedback frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MotorErrorCode {
    /// 0: no fault.
    None,
    /// 1: motor over-temperature.
    MotorOverTemperature,
    /// 2: over-current.
    OverCurrent,
    /// 3: over-voltage.
    OverVoltage,
    /// 4: under-voltage.
    UnderVoltage,
    /// 5: encoder fault.
    Encoder,
    /// 6: MOSFET over-temperature.
    MosfetOverTemperature,
    /// 7: motor stall.
    Stall,
    /// A code the manual does not list.
    Unknown(u8),
}

impl MotorErrorCode {
    /// The code of `byte`.
    pub fn from_byte(byte: u8) -> Self {
        match byte {
            0 => Self::None,
            1 => Self::MotorOverTemperature,
            2 => Self::OverCurrent,
            3 => Self::OverVoltage,
            4 => Self::UnderVoltage,
            5 => Self::Encoder,
            6 => Self::MosfetOverTemperature,
            7 => Self::Stall,
            b => Self::Unknown(b),
        }
    }

    /// The byte.
    pub fn byte(self) -> u8 {
        match self {
            Self::None => 0,
            Self::MotorOverTemperature => 1,
            Self::OverCurrent => 2,
            Self::OverVoltage => 3,
            Self::UnderVoltage => 4,
            Self::Encoder => 5,
            Self::MosfetOverTemperature => 6,
            Self::Stall => 7,
            Self::Unknown(b) => b,
        }
    }

    /// A short lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::MotorOverTemperature => "motor over-temperature",
            Self::OverCurrent => "over-current",
            Self::OverVoltage => "over-voltage",
            Self::UnderVoltage => "under-voltage",
            Self::Encoder => "encoder fault",
            Self::MosfetOverTemperature => "MOSFET over-temperature",
            Self::Stall => "motor stall",
            Self::Unknown(_) => "unknown error code",
        }
    }
}

/// Which shaft the feedback's position is of: firmware differs (an open
/// question in the reference, to settle on the bench), so it is a profile
/// parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PositionSide {
    /// 0.1° of the output shaft (the default).
    Output,
    /// 0.1° of the rotor: divided by the gear ratio.
    Rotor,
}

/// The periodic feedback frame, output-side SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoFeedback {
    /// The driver that sent it.
    pub driver_id: u8,
    /// Output position, rad.
    pub position_rad: f64,
    /// Output speed, rad/s.
    pub velocity_rad_s: f64,
    /// Phase current, A.
    pub current_a: f64,
    /// Driver-board temperature, °C.
    pub temperature_c: f64,
    /// The error byte.
    pub error: MotorErrorCode,
}

/// Decodes a feedback frame (`0x2900 | id`, 8 bytes).
pub fn decode_feedback(frame: &CanFrame, side: PositionSide) -> Result<ServoFeedback, CodecError> {
    if !frame.is_extended() || frame.id() >> 8 != FEEDBACK_CODE {
        return Err(CodecError::frame(
            frame,
            "servo feedback has the 29-bit identifier 0x29xx",
        ));
    }
    let d = frame.data();
    if d.len() != 8 {
        return Err(CodecError::frame(
            frame,
            format!("servo feedback carries 8 bytes, not {}", d.len()),
        ));
    }
    let i16_at = |i: usize| i16::from_be_bytes([d[i], d[i + 1]]) as f64;
    let shaft_deg = i16_at(0) * 0.1;
    let output_deg = match side {
        PositionSide::Output => shaft_deg,
        PositionSide::Rotor => shaft_deg / crate::units::GEAR_RATIO,
    };
    Ok(ServoFeedback {
        driver_id: (frame.id() & 0xFF) as u8,
        position_rad: output_deg.to_radians(),
        velocity_rad_s: erpm_to_output_rad_s(i16_at(2) * 10.0),
        current_a: i16_at(4) * 0.01,
        temperature_c: d[6] as i8 as f64,
        error: MotorErrorCode::from_byte(d[7]),
    })
}

/// The feedback frame a drive would send for `feedback` (what the emulator
/// sends); values beyond the frame's fields saturate, as the drive's do.
pub fn encode_feedback(feedback: &ServoFeedback, side: PositionSide) -> CanFrame {
    let output_deg = feedback.position_rad.to_degrees();
    let shaft_deg = match side {
        PositionSide::Output => output_deg,
        PositionSide::Rotor => output_deg * crate::units::GEAR_RATIO,
    };
    let sat = |v: f64| v.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let mut data = [0u8; 8];
    data[0..2].copy_from_slice(&sat(shaft_deg * 10.0).to_be_bytes());
    data[2..4]
        .copy_from_slice(&sat(output_rad_s_to_erpm(feedback.velocity_rad_s) / 10.0).to_be_bytes());
    data[4..6].copy_from_slice(&sat(feedback.current_a * 100.0).to_be_bytes());
    data[6] = feedback.temperature_c.round().clamp(-128.0, 127.0) as i8 as u8;
    data[7] = feedback.error.byte();
    CanFrame::new(
        (FEEDBACK_CODE << 8) | feedback.driver_id as u32,
        true,
        &data,
    )
    .unwrap_or_else(|| unreachable!("a 16-bit identifier, 8 bytes"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_hal::transport::can::format_candump;
    use proptest::prelude::*;

    /// The V3 manual's worked examples (driver id 0x68).
    #[test]
    fn the_manuals_worked_examples() {
        let f = encode_command(
            0x68,
            &ServoCommand::Position {
                rad: 600f64.to_radians(),
            },
        )
        .unwrap();
        assert_eq!(format_candump(&f), "00000468#005B8D80");
        let speed = crate::units::erpm_to_output_rad_s(10_000.0);
        let f = encode_command(
            0x68,
            &ServoCommand::PositionSpeed {
                rad: 1000f64.to_radians(),
                rad_s: speed,
                rad_s2: speed,
            },
        )
        .unwrap();
        assert_eq!(format_candump(&f), "00000668#0098968003E803E8");
        let f = encode_command(0x68, &ServoCommand::Current { amps: 4.0 }).unwrap();
        assert_eq!(format_candump(&f), "00000168#00000FA0");
    }

    /// A frame from a public bring-up log: driver 3 at 7.5°, 33 °C.
    #[test]
    fn a_real_feedback_frame() {
        let frame = CanFrame::new(0x2903, true, &[0x00, 0x4B, 0, 0, 0, 0, 0x21, 0]).unwrap();
        let fb = decode_feedback(&frame, PositionSide::Output).unwrap();
        assert_eq!(fb.driver_id, 3);
        assert!((fb.position_rad - 7.5f64.to_radians()).abs() < 1e-12);
        assert_eq!(
            (fb.velocity_rad_s, fb.current_a, fb.temperature_c),
            (0.0, 0.0, 33.0)
        );
        assert_eq!(fb.error, MotorErrorCode::None);
        let rotor = decode_feedback(&frame, PositionSide::Rotor).unwrap();
        assert!((rotor.position_rad - 1.25f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn wrong_frames_and_values_say_why() {
        let short = CanFrame::new(0x2903, true, &[0; 6]).unwrap();
        assert!(
            decode_feedback(&short, PositionSide::Output)
                .unwrap_err()
                .to_string()
                .contains("8 bytes, not 6")
        );
        let standard = CanFrame::new(0x103, false, &[0; 8]).unwrap();
        assert!(decode_feedback(&standard, PositionSide::Output).is_err());
        assert!(decode_command(&standard).is_err());
        let e = encode_command(1, &ServoCommand::Current { amps: 61.0 }).unwrap_err();
        assert_eq!(e.to_string(), "current_a = 61 is outside -60 to 60");
        assert!(encode_command(1, &ServoCommand::Speed { rad_s: f64::NAN }).is_err());
    }

    fn command() -> impl Strategy<Value = ServoCommand> {
        let v = crate::units::erpm_to_output_rad_s(300_000.0);
        prop_oneof![
            (-0.95f64..0.95).prop_map(|duty| ServoCommand::Duty { duty }),
            (-60.0f64..60.0).prop_map(|amps| ServoCommand::Current { amps }),
            (0.0f64..60.0).prop_map(|amps| ServoCommand::CurrentBrake { amps }),
            (-124.0f64..124.0).prop_map(|rad_s| ServoCommand::Speed { rad_s }),
            (-600.0f64..600.0).prop_map(|rad| ServoCommand::Position { rad }),
            any::<bool>().prop_map(|permanent| ServoCommand::SetOrigin { permanent }),
            (-600.0f64..600.0, -v..v, -v..v).prop_map(|(rad, rad_s, rad_s2)| {
                ServoCommand::PositionSpeed { rad, rad_s, rad_s2 }
            }),
        ]
    }

    proptest! {
        /// Every command decodes back within one LSB of its field.
        #[test]
        fn commands_round_trip(id in any::<u8>(), c in command()) {
            let (got_id, back) = decode_command(&encode_command(id, &c).unwrap()).unwrap();
            prop_assert_eq!(got_id, id);
            let close = |a: f64, b: f64, lsb: f64| (a - b).abs() <= lsb;
            let erpm = crate::units::erpm_to_output_rad_s(1.0);
            let ok = match (c, back) {
                (ServoCommand::Duty { duty: a }, ServoCommand::Duty { duty: b }) => close(a, b, 1e-5),
                (ServoCommand::Current { amps: a }, ServoCommand::Current { amps: b }) => close(a, b, 1e-3),
                (ServoCommand::CurrentBrake { amps: a }, ServoCommand::CurrentBrake { amps: b }) => close(a, b, 1e-3),
                (ServoCommand::Speed { rad_s: a }, ServoCommand::Speed { rad_s: b }) => close(a, b, erpm),
                (ServoCommand::Position { rad: a }, ServoCommand::Position { rad: b }) => close(a, b, 1e-4f64.to_radians()),
                (ServoCommand::SetOrigin { permanent: a }, ServoCommand::SetOrigin { permanent: b }) => a == b,
                (ServoCommand::PositionSpeed { rad, rad_s, rad_s2 }, ServoCommand::PositionSpeed { rad: r, rad_s: v, rad_s2: a }) => {
                    close(rad, r, 1e-4f64.to_radians()) && close(rad_s, v, 10.0 * erpm) && close(rad_s2, a, 10.0 * erpm)
                }
                _ => false,
            };
            prop_assert!(ok, "{:?} came back as {:?}", c, back);
        }

        /// Feedback within the frame's range decodes back within one LSB.
        #[test]
        fn feedback_round_trips(
            id in any::<u8>(),
            deg in -3000.0f64..3000.0,
            erpm in -300_000.0f64..300_000.0,
            amps in -60.0f64..60.0,
            temp in -40i8..120,
            error in 0u8..8,
        ) {
            let fb = ServoFeedback {
                driver_id: id,
                position_rad: deg.to_radians(),
                velocity_rad_s: crate::units::erpm_to_output_rad_s(erpm),
                current_a: amps,
                temperature_c: temp as f64,
                error: MotorErrorCode::from_byte(error),
            };
            let back = decode_feedback(&encode_feedback(&fb, PositionSide::Output), PositionSide::Output).unwrap();
            prop_assert_eq!(back.driver_id, id);
            prop_assert!((back.position_rad - fb.position_rad).abs() <= 0.05f64.to_radians() + 1e-12);
            prop_assert!((back.velocity_rad_s - fb.velocity_rad_s).abs() <= crate::units::erpm_to_output_rad_s(5.0) + 1e-12);
            prop_assert!((back.current_a - amps).abs() <= 0.005 + 1e-12);
            prop_assert_eq!(back.temperature_c, temp as f64);
            prop_assert_eq!(back.error.byte(), error);
        }
    }
}
