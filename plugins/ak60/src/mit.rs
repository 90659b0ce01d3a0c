//! MIT mode (impedance control: position, velocity, gains and a
//! feed-forward torque in one frame), in its two framings:
//!
//! * **legacy** (firmware V1.x and V2): 11-bit identifier = driver id;
//!   special frames `FF…FC` enter, `FF…FD` exit, `FF…FE` set zero; the
//!   command packs p (16 bits), v, kp, kd, t (12 bits each) as
//!   `[p>>8, p, v>>4, v<<4|kp>>8, kp, kd>>4, kd<<4|t>>8, t]`; the reply is
//!   `[id, p>>8, p, v>>4, v<<4|t>>8, t, temperature, error]` (6 bytes on old
//!   firmware), possibly sent with identifier 0.
//! * **V3**: 29-bit identifier `0x800 | id`, no special frames, bytes
//!   `[kp>>4, kp<<4|kd>>8, kd, p>>8, p, v>>4, v<<4|t>>8, t]`; feedback comes
//!   as the servo-mode feedback frame.
//!
//! Floats map to unsigned fields linearly over the firmware's ranges
//! ([`MitRanges`], which differ between firmware and are therefore profile
//! parameters): `u = round((x − min)·(2ⁿ − 1)/(max − min))` after clamping
//! to `[min, max]` (the vendor's example scales by 2ⁿ and overflows at
//! `max`).

use crate::servo::MotorErrorCode;
use crate::{CodecError, check};
use exohal_hal::transport::can::CanFrame;

/// The MIT ranges of one firmware: position, velocity and torque are
/// symmetric (±max), the gains run from 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MitRanges {
    /// Position, rad.
    pub position_rad: f64,
    /// Velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Torque, N·m.
    pub torque_nm: f64,
    /// Largest Kp, N·m/rad.
    pub kp_max: f64,
    /// Largest Kd, N·m·s/rad.
    pub kd_max: f64,
}

impl MitRanges {
    /// AK Series Module Driver Manual V1.0.18 (the default for legacy
    /// firmware).
    pub const DRIVER_MANUAL_V1_0_18: MitRanges = MitRanges {
        position_rad: 12.5,
        velocity_rad_s: 45.0,
        torque_nm: 15.0,
        kp_max: 500.0,
        kd_max: 5.0,
    };
    /// AKA series product manual v3.0.0 (the default for V3 firmware).
    pub const AKA_V3: MitRanges = MitRanges {
        position_rad: 12.56,
        velocity_rad_s: 60.0,
        torque_nm: 12.0,
        kp_max: 500.0,
        kd_max: 5.0,
    };
}

/// One MIT command, output-side SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MitCommand {
    /// Target position, rad.
    pub position_rad: f64,
    /// Target velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Stiffness, N·m/rad.
    pub kp: f64,
    /// Damping, N·m·s/rad.
    pub kd: f64,
    /// Feed-forward torque, N·m.
    pub torque_nm: f64,
}

impl MitCommand {
    /// Zero torque and zero gains: the motor does nothing.
    pub const RELEASE: MitCommand = MitCommand {
        position_rad: 0.0,
        velocity_rad_s: 0.0,
        kp: 0.0,
        kd: 0.0,
        torque_nm: 0.0,
    };
}

/// `x` in `[min, max]` as an `bits`-bit unsigned field.
pub fn float_to_uint(x: f64, min: f64, max: f64, bits: u32) -> u32 {
    let top = ((1u64 << bits) - 1) as f64;
    let x = if x.is_nan() { min } else { x.clamp(min, max) };
    ((x - min) * top / (max - min)).round() as u32
}

/// The value of an `bits`-bit field over `[min, max]`.
pub fn uint_to_float(u: u32, min: f64, max: f64, bits: u32) -> f64 {
    let top = ((1u64 << bits) - 1) as f64;
    min + u as f64 * (max - min) / top
}

/// The special frames of legacy firmware.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Special {
    /// `FF…FC`: enter MIT mode (the drive answers with its state).
    Enter,
    /// `FF…FD`: exit MIT mode (the motor goes limp).
    Exit,
    /// `FF…FE`: make the present position zero (blocks the drive for
    /// 0.5-1.5 s).
    SetZero,
}

impl Special {
    fn last_byte(self) -> u8 {
        match self {
            Special::Enter => 0xFC,
            Special::Exit => 0xFD,
            Special::SetZero => 0xFE,
        }
    }

    /// The special frame `data` is, if any.
    pub fn of(data: &[u8]) -> Option<Special> {
        if data.len() != 8 || data[..7].iter().any(|&b| b != 0xFF) {
            return None;
        }
        match data[7] {
            0xFC => Some(Special::Enter),
            0xFD => Some(Special::Exit),
            0xFE => Some(Special::SetZero),
            _ => None,
        }
    }
}

/// A legacy special frame to `driver_id`.
pub fn encode_special(driver_id: u8, special: Special) -> CanFrame {
    let mut data = [0xFF; 8];
    data[7] = special.last_byte();
    CanFrame::new(driver_id as u32, false, &data).unwrap_or_else(|| unreachable!("8-bit id"))
}

/// The five fields as unsigned integers: (p16, v12, kp12, kd12, t12).
fn fields(c: &MitCommand, r: &MitRanges) -> Result<(u32, u32, u32, u32, u32), CodecError> {
    let p = check(
        "position_rad",
        c.position_rad,
        -r.position_rad,
        r.position_rad,
    )?;
    let v = check(
        "velocity_rad_s",
        c.velocity_rad_s,
        -r.velocity_rad_s,
        r.velocity_rad_s,
    )?;
    let kp = check("kp", c.kp, 0.0, r.kp_max)?;
    let kd = check("kd", c.kd, 0.0, r.kd_max)?;
    let t = check("torque_nm", c.torque_nm, -r.torque_nm, r.torque_nm)?;
    Ok((
        float_to_uint(p, -r.position_rad, r.position_rad, 16),
        float_to_uint(v, -r.velocity_rad_s, r.velocity_rad_s, 12),
        float_to_uint(kp, 0.0, r.kp_max, 12),
        float_to_uint(kd, 0.0, r.kd_max, 12),
        float_to_uint(t, -r.torque_nm, r.torque_nm, 12),
    ))
}

fn command_of(p: u32, v: u32, kp: u32, kd: u32, t: u32, r: &MitRanges) -> MitCommand {
    MitCommand {
        position_rad: uint_to_float(p, -r.position_rad, r.position_rad, 16),
        velocity_rad_s: uint_to_float(v, -r.velocity_rad_s, r.velocity_rad_s, 12),
        kp: uint_to_float(kp, 0.0, r.kp_max, 12),
        kd: uint_to_float(kd, 0.0, r.kd_max, 12),
        torque_nm: uint_to_float(t, -r.torque_nm, r.torque_nm, 12),
    }
}

/// A legacy MIT command frame.
pub fn encode_legacy(driver_id: u8, c: &MitCommand, r: &MitRanges) -> Result<CanFrame, CodecError> {
    let (p, v, kp, kd, t) = fields(c, r)?;
    let data = [
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (kp >> 8)) as u8,
        kp as u8,
        (kd >> 4) as u8,
        (((kd & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
    ];
    Ok(CanFrame::new(driver_id as u32, false, &data).unwrap_or_else(|| unreachable!("8-bit id")))
}

/// A legacy MIT command frame's command (special frames are not commands).
pub fn decode_legacy(frame: &CanFrame, r: &MitRanges) -> Result<(u8, MitCommand), CodecError> {
    let d = frame.data();
    if frame.is_extended() || d.len() != 8 || Special::of(d).is_some() {
        return Err(CodecError::frame(
            frame,
            "a legacy MIT command is 8 bytes on an 11-bit identifier",
        ));
    }
    if frame.id() > 0xFF {
        return Err(CodecError::frame(
            frame,
            "the identifier is beyond a driver id (0-255): not a motor's frame",
        ));
    }
    let d: [u32; 8] = std::array::from_fn(|i| d[i] as u32);
    let p = (d[0] << 8) | d[1];
    let v = (d[2] << 4) | (d[3] >> 4);
    let kp = ((d[3] & 0xF) << 8) | d[4];
    let kd = (d[5] << 4) | (d[6] >> 4);
    let t = ((d[6] & 0xF) << 8) | d[7];
    Ok((frame.id() as u8, command_of(p, v, kp, kd, t, r)))
}

/// A V3 MIT command frame.
pub fn encode_v3(driver_id: u8, c: &MitCommand, r: &MitRanges) -> Result<CanFrame, CodecError> {
    let (p, v, kp, kd, t) = fields(c, r)?;
    let data = [
        (kp >> 4) as u8,
        (((kp & 0xF) << 4) | (kd >> 8)) as u8,
        kd as u8,
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
    ];
    Ok(CanFrame::new((8 << 8) | driver_id as u32, true, &data)
        .unwrap_or_else(|| unreachable!("12-bit id")))
}

/// A V3 MIT command frame's command.
pub fn decode_v3(frame: &CanFrame, r: &MitRanges) -> Result<(u8, MitCommand), CodecError> {
    let d = frame.data();
    if !frame.is_extended() || frame.id() >> 8 != 8 || d.len() != 8 {
        return Err(CodecError::frame(
            frame,
            "a V3 MIT command is 8 bytes on the 29-bit identifier 0x8xx",
        ));
    }
    let d: [u32; 8] = std::array::from_fn(|i| d[i] as u32);
    let kp = (d[0] << 4) | (d[1] >> 4);
    let kd = ((d[1] & 0xF) << 8) | d[2];
    let p = (d[3] << 8) | d[4];
    let v = (d[5] << 4) | (d[6] >> 4);
    let t = ((d[6] & 0xF) << 8) | d[7];
    Ok(((frame.id() & 0xFF) as u8, command_of(p, v, kp, kd, t, r)))
}

/// How legacy firmware encodes the reply's temperature byte (sources
/// disagree; a profile parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TemperatureByte {
    /// The byte is °C.
    Celsius,
    /// The byte is °C + 40.
    Offset40,
}

/// A legacy MIT reply, output-side SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MitReply {
    /// The driver it is from (byte 0: replies may come on identifier 0).
    pub driver_id: u8,
    /// Position, rad.
    pub position_rad: f64,
    /// Velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Torque, N·m.
    pub torque_nm: f64,
    /// Temperature, °C (absent in old firmware's 6-byte replies).
    pub temperature_c: Option<f64>,
    /// The error byte (absent in 6-byte replies).
    pub error: Option<MotorErrorCode>,
}

/// Decodes a legacy MIT reply (6 or 8 bytes, 11-bit identifier).
pub fn decode_legacy_reply(
    frame: &CanFrame,
    r: &MitRanges,
    temperature: TemperatureByte,
) -> Result<MitReply, CodecError> {
    let d = frame.data();
    if frame.is_extended() || !(d.len() == 6 || d.len() == 8) {
        return Err(CodecError::frame(
            frame,
            "a legacy MIT reply is 6 or 8 bytes on an 11-bit identifier",
        ));
    }
    let u = |i: usize| d[i] as u32;
    let p = (u(1) << 8) | u(2);
    let v = (u(3) << 4) | (u(4) >> 4);
    let t = ((u(4) & 0xF) << 8) | u(5);
    let (temperature_c, error) = if d.len() == 8 {
        let raw = d[6] as f64;
        let c = match temperature {
            TemperatureByte::Celsius => raw,
            TemperatureByte::Offset40 => raw - 40.0,
        };
        (Some(c), Some(MotorErrorCode::from_byte(d[7])))
    } else {
        (None, None)
    };
    Ok(MitReply {
        driver_id: d[0],
        position_rad: uint_to_float(p, -r.position_rad, r.position_rad, 16),
        velocity_rad_s: uint_to_float(v, -r.velocity_rad_s, r.velocity_rad_s, 12),
        torque_nm: uint_to_float(t, -r.torque_nm, r.torque_nm, 12),
        temperature_c,
        error,
    })
}

/// The legacy reply a drive would send (8 bytes, on its own identifier).
pub fn encode_legacy_reply(
    reply: &MitReply,
    r: &MitRanges,
    temperature: TemperatureByte,
) -> CanFrame {
    let p = float_to_uint(reply.position_rad, -r.position_rad, r.position_rad, 16);
    let v = float_to_uint(
        reply.velocity_rad_s,
        -r.velocity_rad_s,
        r.velocity_rad_s,
        12,
    );
    let t = float_to_uint(reply.torque_nm, -r.torque_nm, r.torque_nm, 12);
    let c = reply.temperature_c.unwrap_or(25.0)
        + match temperature {
            TemperatureByte::Celsius => 0.0,
            TemperatureByte::Offset40 => 40.0,
        };
    let data = [
        reply.driver_id,
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
        c.round().clamp(0.0, 255.0) as u8,
        reply.error.unwrap_or(MotorErrorCode::None).byte(),
    ];
    CanFrame::new(reply.driver_id as u32, false, &data).unwrap_or_else(|| unreachable!("8-bit id"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_hal::transport::can::format_candump;
    use proptest::prelude::*;

    #[test]
    fn the_mapping_spans_the_field_and_does_not_overflow_at_max() {
        assert_eq!(float_to_uint(-12.5, -12.5, 12.5, 16), 0);
        assert_eq!(
            float_to_uint(12.5, -12.5, 12.5, 16),
            0xFFFF,
            "the vendor's 2^n scaling overflows here"
        );
        assert_eq!(float_to_uint(99.0, -12.5, 12.5, 16), 0xFFFF, "clamped");
        assert_eq!(
            float_to_uint(0.0, -15.0, 15.0, 12),
            2048,
            "zero is mid-scale (2047.5 rounds up)"
        );
        assert!((uint_to_float(0xFFF, 0.0, 5.0, 12) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn special_frames_and_the_release_command() {
        assert_eq!(
            format_candump(&encode_special(0x68, Special::Enter)),
            "068#FFFFFFFFFFFFFFFC"
        );
        assert_eq!(
            format_candump(&encode_special(1, Special::Exit)),
            "001#FFFFFFFFFFFFFFFD"
        );
        assert_eq!(
            Special::of(&[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFE]),
            Some(Special::SetZero)
        );
        let r = MitRanges::DRIVER_MANUAL_V1_0_18;
        // Zero everything: mid-scale position, velocity and torque, zero gains.
        let f = encode_legacy(1, &MitCommand::RELEASE, &r).unwrap();
        assert_eq!(format_candump(&f), "001#8000800000000800");
        let (_, back) = decode_legacy(&f, &r).unwrap();
        assert!(back.kp == 0.0 && back.kd == 0.0 && back.torque_nm.abs() < 0.004);
        assert!(
            decode_legacy(&encode_special(1, Special::Enter), &r).is_err(),
            "a special frame is not a command"
        );
        // V3: gains first, on 0x868; zero position sits at 0x7FFF or 0x8000
        // (±12.56 rad puts mid-scale at 32767.4999 in floating point).
        let v3 = encode_v3(0x68, &MitCommand::RELEASE, &MitRanges::AKA_V3).unwrap();
        assert_eq!(v3.id(), 0x868);
        assert!(v3.is_extended());
        let d = v3.data();
        assert_eq!(&d[..3], &[0, 0, 0], "kp and kd zero");
        let p = u16::from_be_bytes([d[3], d[4]]);
        assert!((0x7FFF..=0x8000).contains(&p), "{p:#X}");
        assert_eq!(&d[5..], &[0x80, 0x08, 0x00], "v and t mid-scale");
    }

    #[test]
    fn old_firmware_replies_without_temperature_and_error() {
        let r = MitRanges::DRIVER_MANUAL_V1_0_18;
        let six = CanFrame::new(0, false, &[3, 0x80, 0x00, 0x80, 0x08, 0x00]).unwrap();
        let reply = decode_legacy_reply(&six, &r, TemperatureByte::Celsius).unwrap();
        assert_eq!(
            reply.driver_id, 3,
            "identified by byte 0, not the identifier"
        );
        assert_eq!((reply.temperature_c, reply.error), (None, None));
        assert!(reply.position_rad.abs() < 2e-4 && reply.velocity_rad_s.abs() < 0.02);
        let eight = CanFrame::new(3, false, &[3, 0x80, 0x00, 0x80, 0x08, 0x00, 65, 1]).unwrap();
        let reply = decode_legacy_reply(&eight, &r, TemperatureByte::Offset40).unwrap();
        assert_eq!(reply.temperature_c, Some(25.0));
        assert_eq!(reply.error, Some(MotorErrorCode::MotorOverTemperature));
        let seven = CanFrame::new(3, false, &[0; 7]).unwrap();
        assert!(decode_legacy_reply(&seven, &r, TemperatureByte::Celsius).is_err());
    }

    fn mit_command(r: MitRanges) -> impl Strategy<Value = MitCommand> {
        (
            -r.position_rad..r.position_rad,
            -r.velocity_rad_s..r.velocity_rad_s,
            0.0..r.kp_max,
            0.0..r.kd_max,
            -r.torque_nm..r.torque_nm,
        )
            .prop_map(
                |(position_rad, velocity_rad_s, kp, kd, torque_nm)| MitCommand {
                    position_rad,
                    velocity_rad_s,
                    kp,
                    kd,
                    torque_nm,
                },
            )
    }

    fn within_one_lsb(a: &MitCommand, b: &MitCommand, r: &MitRanges) -> bool {
        let lsb = |span: f64, bits: u32| span / ((1u64 << bits) - 1) as f64 + 1e-12;
        (a.position_rad - b.position_rad).abs() <= lsb(2.0 * r.position_rad, 16)
            && (a.velocity_rad_s - b.velocity_rad_s).abs() <= lsb(2.0 * r.velocity_rad_s, 12)
            && (a.kp - b.kp).abs() <= lsb(r.kp_max, 12)
            && (a.kd - b.kd).abs() <= lsb(r.kd_max, 12)
            && (a.torque_nm - b.torque_nm).abs() <= lsb(2.0 * r.torque_nm, 12)
    }

    proptest! {
        #[test]
        fn legacy_commands_round_trip(id in 1u8..=0x7F, c in mit_command(MitRanges::DRIVER_MANUAL_V1_0_18)) {
            let r = MitRanges::DRIVER_MANUAL_V1_0_18;
            let (got, back) = decode_legacy(&encode_legacy(id, &c, &r).unwrap(), &r).unwrap();
            prop_assert_eq!(got, id);
            prop_assert!(within_one_lsb(&c, &back, &r), "{:?} vs {:?}", c, back);
        }

        #[test]
        fn v3_commands_round_trip(id in any::<u8>(), c in mit_command(MitRanges::AKA_V3)) {
            let r = MitRanges::AKA_V3;
            let (got, back) = decode_v3(&encode_v3(id, &c, &r).unwrap(), &r).unwrap();
            prop_assert_eq!(got, id);
            prop_assert!(within_one_lsb(&c, &back, &r), "{:?} vs {:?}", c, back);
        }

        #[test]
        fn legacy_replies_round_trip(
            id in any::<u8>(),
            p in -12.5f64..12.5,
            v in -45.0f64..45.0,
            t in -15.0f64..15.0,
            temp in 0.0f64..100.0,
        ) {
            let r = MitRanges::DRIVER_MANUAL_V1_0_18;
            let reply = MitReply {
                driver_id: id,
                position_rad: p,
                velocity_rad_s: v,
                torque_nm: t,
                temperature_c: Some(temp.round()),
                error: Some(MotorErrorCode::None),
            };
            for encoding in [TemperatureByte::Celsius, TemperatureByte::Offset40] {
                let back = decode_legacy_reply(&encode_legacy_reply(&reply, &r, encoding), &r, encoding).unwrap();
                prop_assert_eq!(back.driver_id, id);
                prop_assert!((back.position_rad - p).abs() <= 25.0 / 65535.0 + 1e-12);
                prop_assert!((back.velocity_rad_s - v).abs() <= 90.0 / 4095.0 + 1e-12);
                prop_assert!((back.torque_nm - t).abs() <= 30.0 / 4095.0 + 1e-12);
                prop_assert_eq!(back.temperature_c, Some(temp.round()));
            }
        }

        /// Out-of-range and non-finite fields are errors naming the field.
        #[test]
        fn out_of_range_fields_are_named(x in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), 13.0f64..1e6]) {
            let r = MitRanges::DRIVER_MANUAL_V1_0_18;
            let c = MitCommand { position_rad: x, ..MitCommand::RELEASE };
            let e = encode_legacy(1, &c, &r).unwrap_err().to_string();
            prop_assert!(e.starts_with("position_rad = "), "{}", e);
        }
    }
}
