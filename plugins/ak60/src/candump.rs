//! The AK60-6's CAN frames from and to candump's notation, in output-side
//! SI units: a log decoded into one JSON object per frame, a command
//! encoded from `FIELD=VALUE` pairs (`exohal ak60 decode` and `encode`).

use crate::CodecError;
use crate::firmware::{ControlMode, Firmware, MitFraming};
use crate::mit::{self, MitCommand, MitRanges, Special, TemperatureByte};
use crate::servo::{self, PositionSide, ServoCommand};
use exohal_hal::ParamError;
use exohal_hal::transport::can::{CanFrame, format_candump, parse_candump_line};
use serde_json::{Value, json};
use std::io::{BufRead, Write};

/// Why a frame is not an AK60 frame as `decode_frame` reads it.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NotUnderstood {
    /// The framing refused it (a wrong length, an unknown command code).
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// A standard (11-bit) frame read in servo mode, where every AK60
    /// frame is extended.
    #[error("{frame}: a standard frame, not a servo-mode frame (use --mode mit for legacy MIT)")]
    StandardInServoMode {
        /// The frame, as candump writes it.
        frame: String,
    },
}

/// Why a profile gives no decode options.
#[derive(Debug, thiserror::Error)]
pub enum ProfileOptionsError {
    /// The profile is not TOML.
    #[error("{origin}: {source}")]
    Toml {
        /// Where the profile was read from.
        origin: String,
        /// What the TOML parser said.
        source: toml::de::Error,
    },
    /// It has no such motor section.
    #[error("{origin}: no [{key}] section")]
    NoSection {
        /// Where the profile was read from.
        origin: String,
        /// `motor.left` or `motor.right`.
        key: String,
    },
    /// The section names another plugin.
    #[error("{origin}: [{key}] plugin is {plugin:?}, not \"ak60\"")]
    NotAk60 {
        /// Where the profile was read from.
        origin: String,
        /// The section.
        key: String,
        /// The plugin it names, if any.
        plugin: Option<String>,
    },
    /// A parameter of the section the ak60 plugin refuses.
    #[error("{origin}: [{key}] {source}")]
    Param {
        /// Where the profile was read from.
        origin: String,
        /// The section.
        key: String,
        /// What the plugin said.
        source: ParamError,
    },
}

/// Why `FIELD=VALUE` pairs describe no command.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// A field without `=`.
    #[error("{0:?}: expected FIELD=VALUE")]
    NotFieldValue(String),
    /// A field given twice.
    #[error("{0} given twice")]
    Twice(String),
    /// A value that is not a number.
    #[error("{field}={value}: not a number")]
    NotANumber {
        /// The field.
        field: String,
        /// Its value.
        value: String,
    },
    /// A value that is none of the field's words.
    #[error("{field}={value}: expected {expected}")]
    NotAChoice {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// The words it takes.
        expected: &'static str,
    },
    /// Fields that name no command of the mode, or only half of one.
    #[error("{0}")]
    NoCommand(&'static str),
    /// A field the command has no use for.
    #[error("{0}: not a field of this command")]
    NotAField(String),
    /// The framing refused a value.
    #[error(transparent)]
    Codec(#[from] CodecError),
}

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
pub fn decode_frame(frame: &CanFrame, o: &DecodeOptions) -> Result<Value, NotUnderstood> {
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
                .map_err(NotUnderstood::from),
            8 => mit::decode_v3(frame, &o.v3_ranges)
                .map(|(id, c)| mit_command_json("mit_v3_command", id, &c))
                .map_err(NotUnderstood::from),
            _ => servo::decode_command(frame)
                .map(|(id, c)| {
                    let mut v = servo_command_json(&c);
                    v["driver_id"] = json!(id);
                    v
                })
                .map_err(NotUnderstood::from),
        };
    }
    if o.mode == ControlMode::Servo {
        return Err(NotUnderstood::StandardInServoMode {
            frame: format_candump(frame),
        });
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
            .map_err(NotUnderstood::from);
    }
    mit::decode_legacy(frame, &o.legacy_ranges)
        .map(|(id, c)| mit_command_json("mit_command", id, &c))
        .map_err(NotUnderstood::from)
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
/// ranges. Reads only `[motor.LEG]` of the profile `text` (the rest of it
/// need not load in this build), which must name the ak60 plugin; errors
/// name `origin`.
pub fn options_from_profile(
    origin: &str,
    text: &str,
    leg: exohal_core::Leg,
) -> Result<DecodeOptions, ProfileOptionsError> {
    use crate::plugin::Ak60Params;
    let table: toml::Table = toml::from_str(text).map_err(|source| ProfileOptionsError::Toml {
        origin: origin.to_string(),
        source,
    })?;
    let key = format!("motor.{}", leg.name());
    let mut section = table
        .get("motor")
        .and_then(|m| m.get(leg.name()))
        .and_then(|s| s.as_table())
        .cloned()
        .ok_or_else(|| ProfileOptionsError::NoSection {
            origin: origin.to_string(),
            key: key.clone(),
        })?;
    match section.remove("plugin").as_ref().and_then(|p| p.as_str()) {
        Some("ak60") => {}
        other => {
            return Err(ProfileOptionsError::NotAk60 {
                origin: origin.to_string(),
                key,
                plugin: other.map(str::to_string),
            });
        }
    }
    let (_, checked) =
        Ak60Params::read(&key, &section).map_err(|source| ProfileOptionsError::Param {
            origin: origin.to_string(),
            key: key.clone(),
            source,
        })?;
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
) -> Result<CanFrame, EncodeError> {
    let mut map = std::collections::BTreeMap::new();
    for f in fields {
        let (k, v) = f
            .split_once('=')
            .ok_or_else(|| EncodeError::NotFieldValue(f.clone()))?;
        if map
            .insert(k.trim().to_string(), v.trim().to_string())
            .is_some()
        {
            return Err(EncodeError::Twice(k.to_string()));
        }
    }
    let mut take = |k: &str| map.remove(k);
    let number = |k: &str, v: String| {
        v.parse::<f64>().map_err(|_| EncodeError::NotANumber {
            field: k.to_string(),
            value: v.clone(),
        })
    };
    let frame = match mode {
        ControlMode::Servo => {
            let command = if let Some(v) = take("origin") {
                ServoCommand::SetOrigin {
                    permanent: match v.as_str() {
                        "permanent" => true,
                        "temporary" => false,
                        _ => {
                            return Err(EncodeError::NotAChoice {
                                field: "origin",
                                value: v,
                                expected: "temporary or permanent",
                            });
                        }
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
                        return Err(EncodeError::NoCommand(
                            "position with speed takes both velocity_rad_s and acceleration_rad_s2",
                        ));
                    }
                }
            } else if let Some(v) = take("velocity_rad_s") {
                ServoCommand::Speed {
                    rad_s: number("velocity_rad_s", v)?,
                }
            } else {
                return Err(EncodeError::NoCommand(
                    "servo mode takes one of duty, current_a, brake_current_a, velocity_rad_s, position_rad (with velocity_rad_s and acceleration_rad_s2 for position+speed), origin",
                ));
            };
            servo::encode_command(id, &command)?
        }
        ControlMode::Mit => {
            if let Some(s) = take("special") {
                if firmware == MitFraming::V3 {
                    return Err(EncodeError::NoCommand("V3 firmware has no special frames"));
                }
                let special = match s.as_str() {
                    "enter" => Special::Enter,
                    "exit" => Special::Exit,
                    "zero" | "set_zero" => Special::SetZero,
                    _ => {
                        return Err(EncodeError::NotAChoice {
                            field: "special",
                            value: s,
                            expected: "enter, exit or zero",
                        });
                    }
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
                }?
            }
        }
    };
    if let Some(k) = map.keys().next() {
        return Err(EncodeError::NotAField(k.clone()));
    }
    Ok(frame)
}
