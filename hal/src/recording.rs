//! Reading a recording back: the messages of [`crate::record`] in the order
//! they were written, typed by topic.
//!
//! The reader streams the data section record by record, so a file whose
//! writer was killed (no summary, maybe half a chunk at the end) reads up to
//! its last complete chunk; what follows is reported as
//! [`Recording::truncated`], never a panic. Bytes that are not MCAP, a
//! message that does not parse as its topic's type, or a topic this version
//! does not know are errors naming the file, the topic and the log time.

use crate::record::{
    CommandMessage, FrameTruth, LegMessage, PROFILE_METADATA, SafetyEventMessage, TickMessage,
    topic,
};
use exohal_core::{Classification, ImuSample, MotorState};
use std::collections::BTreeMap;
use std::path::Path;

/// Whether frames' pixels are decoded when a recording is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pixels {
    /// Decode each frame's JPEG from its base64.
    Decode,
    /// Leave [`Recorded::Frame::jpeg`] empty (the frame's time is read).
    Skip,
}

/// One recorded message, decoded.
#[derive(Clone, Debug, PartialEq)]
pub enum Recorded {
    /// `/camera`: a JPEG frame.
    Frame {
        /// Acquisition time, ns.
        t_ns: u64,
        /// The JPEG bitstream.
        jpeg: Vec<u8>,
    },
    /// `/camera/truth`.
    FrameTruth(FrameTruth),
    /// `/classification`, delivered at `log_ns`.
    Classification(Classification),
    /// `/imu/left|right`.
    Imu(usize, ImuSample),
    /// `/motor/left|right/state`.
    MotorState(usize, MotorState),
    /// `/tick`.
    Tick(TickMessage),
    /// `/controller/left|right`.
    Leg(usize, LegMessage),
    /// `/motor/left|right/command`.
    Command(usize, CommandMessage),
    /// `/log`: level and text.
    Log(u8, String),
    /// `/safety`.
    Safety(SafetyEventMessage),
}

/// A recorded message with its header.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    /// The topic.
    pub topic: String,
    /// Log time, ns (the tick at which it entered or left the controller).
    pub log_ns: u64,
    /// The raw JSON, for exact comparisons (empty for `/camera`, whose
    /// JPEG is in [`Recorded::Frame`]).
    pub json: Vec<u8>,
    /// The decoded message.
    pub recorded: Recorded,
}

/// A whole recording, read.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// Messages in file order.
    pub messages: Vec<Message>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped before the end of the file, if it did (a killed
    /// writer, a damaged file): everything before it was read.
    pub truncated: Option<String>,
}

/// Why a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Not an MCAP file, or a message that does not decode.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong, and where.
        message: String,
    },
}

impl Recording {
    /// Reads the file at `path`, frames' JPEG included.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        Self::read_with(path, Pixels::Decode)
    }

    /// Reads the file at `path`; `pixels` says whether frames' JPEG is
    /// decoded from base64 or left empty (analysis and re-runs need only
    /// the frame times).
    pub fn read_with(path: &Path, pixels: Pixels) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse_with(&bytes, pixels).map_err(|message| ReadError::Format {
            path: path.display().to_string(),
            message,
        })
    }

    /// Parses a recording held in memory, frames' JPEG included.
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        Self::parse_with(bytes, Pixels::Decode)
    }

    /// Parses a recording held in memory (see [`Recording::read_with`]).
    pub fn parse_with(bytes: &[u8], pixels: Pixels) -> Result<Self, String> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err("not an MCAP file (no MCAP magic at the start)".into());
        }
        let mut recording = Recording::default();
        // The sans-io reader with a record length limit: a corrupt chunk
        // header that claims gigabytes is refused instead of allocated
        // (mcap 0.26's MessageStream sets no limit). No honest chunk of a
        // file is larger than the file times any compression ratio seen in
        // practice.
        let limit = bytes.len().saturating_mul(64).clamp(1 << 20, 1 << 30);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(limit),
        );
        let mut topics: BTreeMap<u16, String> = BTreeMap::new();
        let mut rest = bytes;
        let stopped = |recording: &Recording, e: &dyn std::fmt::Display| {
            format!(
                "reading stopped after {} messages: {e}",
                recording.messages.len()
            )
        };
        while let Some(event) = reader.next_event() {
            let (opcode, data) = match event {
                Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                    continue;
                }
                Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data }) => (opcode, data),
                Err(e) => {
                    recording.truncated = Some(stopped(&recording, &e));
                    break;
                }
            };
            let record = match mcap::parse_record(opcode, data) {
                Ok(record) => record,
                Err(e) => {
                    recording.truncated = Some(stopped(&recording, &e));
                    break;
                }
            };
            match record {
                mcap::records::Record::Channel(c) => {
                    topics.insert(c.id, c.topic);
                }
                mcap::records::Record::Metadata(m) => {
                    recording.metadata.insert(m.name, m.metadata);
                }
                mcap::records::Record::Message { header, data } => {
                    let log_ns = header.log_time;
                    let Some(topic) = topics.get(&header.channel_id).cloned() else {
                        return Err(format!(
                            "message at log time {log_ns} ns on channel {}, which no channel record declared",
                            header.channel_id
                        ));
                    };
                    let recorded = decode(&topic, &data, pixels)
                        .map_err(|e| format!("{topic} message at log time {log_ns} ns: {e}"))?;
                    // A frame's JSON is its base64 JPEG again: kept once, decoded.
                    let json = if topic == topic::CAMERA {
                        Vec::new()
                    } else {
                        data.into_owned()
                    };
                    recording.messages.push(Message {
                        topic,
                        log_ns,
                        json,
                        recorded,
                    });
                }
                _ => {}
            }
        }
        if recording.truncated.is_none() && !rest.is_empty() {
            recording.truncated = Some(format!(
                "{} bytes after the end of the file were not read",
                rest.len()
            ));
        }
        Ok(recording)
    }

    /// The resolved profile the run was recorded with (TOML), if recorded.
    pub fn profile_toml(&self) -> Option<&str> {
        self.metadata
            .get(PROFILE_METADATA)
            .and_then(|m| m.get("toml"))
            .map(String::as_str)
    }
}

fn leg_of(topics: [&str; 2], topic: &str) -> Option<usize> {
    topics.iter().position(|t| *t == topic)
}

fn decode(topic_name: &str, data: &[u8], pixels: Pixels) -> Result<Recorded, String> {
    fn json<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, String> {
        serde_json::from_slice(data).map_err(|e| e.to_string())
    }
    if let Some(leg) = leg_of(topic::IMU, topic_name) {
        return Ok(Recorded::Imu(leg, json(data)?));
    }
    if let Some(leg) = leg_of(topic::MOTOR_STATE, topic_name) {
        return Ok(Recorded::MotorState(leg, json(data)?));
    }
    if let Some(leg) = leg_of(topic::CONTROLLER, topic_name) {
        return Ok(Recorded::Leg(leg, json(data)?));
    }
    if let Some(leg) = leg_of(topic::MOTOR_COMMAND, topic_name) {
        return Ok(Recorded::Command(leg, json(data)?));
    }
    match topic_name {
        topic::TICK => Ok(Recorded::Tick(json(data)?)),
        topic::SAFETY => Ok(Recorded::Safety(json(data)?)),
        topic::CLASSIFICATION => Ok(Recorded::Classification(json(data)?)),
        topic::CAMERA_TRUTH => Ok(Recorded::FrameTruth(json(data)?)),
        topic::CAMERA => {
            #[derive(serde::Deserialize)]
            struct Time {
                sec: u64,
                nsec: u64,
            }
            #[derive(serde::Deserialize)]
            struct Image<'a> {
                timestamp: Time,
                #[serde(borrow)]
                data: std::borrow::Cow<'a, str>,
                #[serde(borrow)]
                format: std::borrow::Cow<'a, str>,
            }
            let image: Image = serde_json::from_slice(data).map_err(|e| e.to_string())?;
            if image.format != "jpeg" {
                return Err(format!("format {:?}, expected \"jpeg\"", image.format));
            }
            let jpeg = match pixels {
                Pixels::Decode => {
                    use base64::Engine;
                    base64::engine::general_purpose::STANDARD
                        .decode(image.data.as_bytes())
                        .map_err(|e| format!("data: {e}"))?
                }
                Pixels::Skip => Vec::new(),
            };
            Ok(Recorded::Frame {
                t_ns: image
                    .timestamp
                    .sec
                    .saturating_mul(1_000_000_000)
                    .saturating_add(image.timestamp.nsec),
                jpeg,
            })
        }
        topic::LOG => {
            #[derive(serde::Deserialize)]
            struct Log {
                level: u8,
                message: String,
            }
            let log: Log = json(data)?;
            Ok(Recorded::Log(log.level, log.message))
        }
        other => Err(format!("unknown topic {other:?}")),
    }
}
