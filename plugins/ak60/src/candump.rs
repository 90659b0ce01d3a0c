//! The AK60-6's CAN frames from and to candump's notation, in output-side
//! SI units: a log decoded into one JSON object per frame, a command
//! encoded from `FIELD=VALUE` pairs (`exohal ak60 decode` and `encode`).

use crate::firmware::{ControlMode, Firmware, MitFraming};
use crate::mit::{self, MitCommand, MitRanges, Special, TemperatureByte};
use crate::servo::{self, PositionSide, ServoCommand};
use exohal_hal::can::{CanFrame, format_candump, parse_candump_line};
use serde_json::{Value, json};
use std::io::{BufRead, Write};

/// How frames are read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecodeOptions {
    /// How standard (11-bit) frames are read: not the motor's in servo
    /// mode; legacy MIT (special frames, commands, replies) in MIT mode.
    /// Extended ones are servo frames and V3 MIT commands in either.
    pub mode: ControlMode,
    /// Which shaft the servo feedback's position is of.
    pub position_side: PositionSide,
    /// Legacy MIT ranges.
    pub legacy_ranges: MitRanges,
    /// V3 MIT ranges.
    pub v3_ranges: MitRanges,
    /// Legacy replies' temperature byte.
    pub temperature: TemperatureByte,
}

impl Default for DecodeOptions {
    fn default() -> Self {
        Self {
            mode: ControlMode::Servo,
            position_side: PositionSide::Output,
            legacy_ranges: MitRanges::DRIVER_MANUAL_V1_0_18,
            v3_ranges: MitRanges::AKA_V3,
            temperature: TemperatureByte::Celsius,
        }
    }
}

fn servo_command_json(c: &ServoCommand) -> Value {
    match *c {
        ServoCommand::Duty { duty } => json!({"kind": "duty", "duty": duty}),
        ServoCommand::Current { amps } => json!({"kind": "current", "current_a": amps}),
        ServoCommand::CurrentBrake { amps } => json!({"kind": "current_brake", "current_a": amps}),
        ServoCommand::Speed { rad_s } => json!({"kind": "speed", "velocity_rad_s": rad_s}),
        ServoCommand::Position { rad } => json!({"kind": "position", "position_rad": rad}),
        ServoCommand::SetOrigin { permanent } => {
            json!({"kind": "set_origin", "permanent": permanent})
        }
        ServoCommand::PositionSpeed { rad, rad_s, rad_s2 } => json!({
            "kind": "position_speed", "position_rad": rad, "velocity_rad_s": rad_s, "acceleration_rad_s2": rad_s2
        }),
    }
}

fn mit_command_json(kind: &str, id: u8, c: &MitCommand) -> Value {
    json!({
        "kind": kind, "driver_id": id,
        "position_rad": c.position_rad, "velocity_rad_s": c.velocity_rad_s,
        "kp": c.kp, "kd": c.kd, "torque_nm": c.torque_nm,
    })
}

/// The decoded fields of one frame, or why it is not an AK60 frame.
pub fn decode_frame(frame: &CanFrame, o: &DecodeOptions) -> Result<Value, String> {
    if frame.is_extended() {
        let code = frame.id() >> 8;
        return match code {
            servo::FEEDBACK_CODE => servo::decode_feedback(frame, o.position_side)
                .map(|f| {
                    json!({
                        "kind": "servo_feedback", "driver_id": f.driver_id,
                        "position_rad": f.position_rad, "velocity_rad_s": f.velocity_rad_s,
                        "current_a": f.current_a, "temperature_c": f.temperature_c,
                        "error": f.error.byte(), "error_name": f.error.name(),
                    })
                })
                .map_err(|e| e.to_string()),
            8 => mit::decode_v3(frame, &o.v3_ranges)
                .map(|(id, c)| mit_command_json("mit_v3_command", id, &c))
                .map_err(|e| e.to_string()),
            _ => servo::decode_command(frame)
                .map(|(id, c)| {
                    let mut v = servo_command_json(&c);
                    v["driver_id"] = json!(id);
                    v
                })
                .map_err(|e| e.to_string()),
        };
    }
    if o.mode == ControlMode::Servo {
        return Err(format!(
            "{}: a standard frame, not a servo-mode frame (use --mode mit for legacy MIT)",
            format_candump(frame)
        ));
    }
    if let Some(special) = Special::of(frame.data()) {
        let name = match special {
            Special::Enter => "enter",
            Special::Exit => "exit",
            Special::SetZero => "set_zero",
        };
        return Ok(json!({"kind": "mit_special", "driver_id": frame.id(), "special": name}));
    }
    // Commands go to the driver's id; replies carry the driver in byte 0,
    // often on identifier 0, and old firmware's are 6 bytes.
    if frame.id() == 0 || frame.data().len() == 6 {
        return mit::decode_legacy_reply(frame, &o.legacy_ranges, o.temperature)
            .map(|r| {
                json!({
                    "kind": "mit_reply", "driver_id": r.driver_id,
                    "position_rad": r.position_rad, "velocity_rad_s": r.velocity_rad_s,
                    "torque_nm": r.torque_nm, "temperature_c": r.temperature_c,
                    "error": r.error.map(|e| e.byte()),
                })
            })
            .map_err(|e| e.to_string());
    }
    mit::decode_legacy(frame, &o.legacy_ranges)
        .map(|(id, c)| mit_command_json("mit_command", id, &c))
        .map_err(|e| e.to_string())
}

/// What `decode` went through.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeCounts {
    /// Frames decoded (one JSON line each).
    pub decoded: u64,
    /// Lines or frames not understood (one stderr line each).
    pub not_understood: u64,
}

/// Decodes every line of `input`: one JSON object per decoded frame to
/// `out`; every line or frame it does not understand to `err`, with its
/// line number.
pub fn decode(
    input: impl BufRead,
    out: &mut dyn Write,
    err: &mut dyn Write,
    o: &DecodeOptions,
) -> std::io::Result<DecodeCounts> {
    let mut counts = DecodeCounts::default();
    for (i, line) in input.lines().enumerate() {
        let number = i + 1;
        let line = match line {
            Ok(l) => l,
            // A line past the reader's cap ends the input (`/dev/zero`).
            Err(e) if e.kind() == std::io::ErrorKind::FileTooLarge => return Err(e),
            Err(e) => {
                writeln!(err, "line {number}: not text: {e}")?;
                counts.not_understood += 1;
                continue;
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        let parsed = match parse_candump_line(&line) {
            Ok(p) => p,
            Err(e) => {
                writeln!(err, "line {number}: {e}")?;
                counts.not_understood += 1;
                continue;
            }
        };
        match decode_frame(&parsed.frame, o) {
            Ok(mut v) => {
                v["line"] = json!(number);
                v["t_s"] = json!(parsed.timestamp_s);
                v["interface"] = json!(parsed.interface);
                v["frame"] = json!(format_candump(&parsed.frame));
                writeln!(out, "{v}")?;
                counts.decoded += 1;
            }
            Err(why) => {
                writeln!(err, "line {number}: {why}")?;
                counts.not_understood += 1;
            }
        }
    }
    Ok(counts)
}

/// The decode options a profile's motor section implies: the framing its
/// mode says, the firmware's position side, temperature byte and MIT
/// ranges. Reads only `[motor.LEG]` (the rest of the profile need not load
/// in this build), which must name the ak60 plugin.
pub fn options_from_profile(
    spec: &str,
    leg: exohal_core::Leg,
    dir: Option<&std::path::Path>,
) -> Result<DecodeOptions, String> {
    use crate::plugin::Ak60Params;
    let (origin, text) = exohal_hal::profile::find(spec, dir).map_err(|e| e.to_string())?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| format!("{origin}: {e}"))?;
    let key = format!("motor.{}", leg.name());
    let mut section = table
        .get("motor")
        .and_then(|m| m.get(leg.name()))
        .and_then(|s| s.as_table())
        .cloned()
        .ok_or_else(|| format!("{origin}: no [{key}] section"))?;
    match section.remove("plugin").as_ref().and_then(|p| p.as_str()) {
        Some("ak60") => {}
        other => {
            return Err(format!(
                "{origin}: [{key}] plugin is {other:?}, not \"ak60\""
            ));
        }
    }
    let (_, checked) =
        Ak60Params::read(&key, &section).map_err(|e| format!("{origin}: [{key}] {e}"))?;
    let d = checked.driver;
    let mut o = DecodeOptions {
        // V3 MIT frames are extended: its standard frames are servo's.
        mode: if d.firmware == Firmware::MitLegacy {
            ControlMode::Mit
        } else {
            ControlMode::Servo
        },
        position_side: d.position_side,
        temperature: d.temperature,
        ..DecodeOptions::default()
    };
    match d.firmware {
        Firmware::MitLegacy => o.legacy_ranges = d.ranges,
        Firmware::MitV3 => o.v3_ranges = d.ranges,
        Firmware::Servo => {}
    }
    Ok(o)
}

/// The frame `fields` (`name=value`) describe, for driver `id`.
pub fn encode(
    mode: ControlMode,
    firmware: MitFraming,
    id: u8,
    fields: &[String],
) -> Result<CanFrame, String> {
    let mut map = std::collections::BTreeMap::new();
    for f in fields {
        let (k, v) = f
            .split_once('=')
            .ok_or_else(|| format!("{f:?}: expected FIELD=VALUE"))?;
        if map
            .insert(k.trim().to_string(), v.trim().to_string())
            .is_some()
        {
            return Err(format!("{k} given twice"));
        }
    }
    let mut take = |k: &str| map.remove(k);
    let number = |k: &str, v: String| {
        v.parse::<f64>()
            .map_err(|_| format!("{k}={v}: not a number"))
    };
    let frame = match mode {
        ControlMode::Servo => {
            let command = if let Some(v) = take("origin") {
                ServoCommand::SetOrigin {
                    permanent: match v.as_str() {
                        "permanent" => true,
                        "temporary" => false,
                        _ => return Err(format!("origin={v}: expected temporary or permanent")),
                    },
                }
            } else if let Some(v) = take("duty") {
                ServoCommand::Duty {
                    duty: number("duty", v)?,
                }
            } else if let Some(v) = take("current_a") {
                ServoCommand::Current {
                    amps: number("current_a", v)?,
                }
            } else if let Some(v) = take("brake_current_a") {
                ServoCommand::CurrentBrake {
                    amps: number("brake_current_a", v)?,
                }
            } else if let Some(p) = take("position_rad") {
                let rad = number("position_rad", p)?;
                match (take("velocity_rad_s"), take("acceleration_rad_s2")) {
                    (None, None) => ServoCommand::Position { rad },
                    (Some(v), Some(a)) => ServoCommand::PositionSpeed {
                        rad,
                        rad_s: number("velocity_rad_s", v)?,
                        rad_s2: number("acceleration_rad_s2", a)?,
                    },
                    _ => {
                        return Err(
                            "position with speed takes both velocity_rad_s and acceleration_rad_s2"
                                .into(),
                        );
                    }
                }
            } else if let Some(v) = take("velocity_rad_s") {
                ServoCommand::Speed {
                    rad_s: number("velocity_rad_s", v)?,
                }
            } else {
                return Err("servo mode takes one of duty, current_a, brake_current_a, velocity_rad_s, position_rad (with velocity_rad_s and acceleration_rad_s2 for position+speed), origin".into());
            };
            servo::encode_command(id, &command).map_err(|e| e.to_string())?
        }
        ControlMode::Mit => {
            if let Some(s) = take("special") {
                if firmware == MitFraming::V3 {
                    return Err("V3 firmware has no special frames".into());
                }
                let special = match s.as_str() {
                    "enter" => Special::Enter,
                    "exit" => Special::Exit,
                    "zero" | "set_zero" => Special::SetZero,
                    _ => return Err(format!("special={s}: expected enter, exit or zero")),
                };
                mit::encode_special(id, special)
            } else {
                let mut field = |k: &str| take(k).map_or(Ok(0.0), |v| number(k, v));
                let c = MitCommand {
                    position_rad: field("position_rad")?,
                    velocity_rad_s: field("velocity_rad_s")?,
                    kp: field("kp")?,
                    kd: field("kd")?,
                    torque_nm: field("torque_nm")?,
                };
                match firmware {
                    MitFraming::Legacy => {
                        mit::encode_legacy(id, &c, &MitRanges::DRIVER_MANUAL_V1_0_18)
                    }
                    MitFraming::V3 => mit::encode_v3(id, &c, &MitRanges::AKA_V3),
                }
                .map_err(|e| e.to_string())?
            }
        }
    };
    if let Some(k) = map.keys().next() {
        return Err(format!("{k}: not a field of this command"));
    }
    Ok(frame)
}
