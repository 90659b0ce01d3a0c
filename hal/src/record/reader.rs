//! Reading a recording back: the messages of [`crate::record`] in the order
//! they were written, typed by topic.
//!
//! [`RecordingReader`] streams the file forward in one pass, record by
//! record, holding one chunk at a time (the recorder closes a chunk at
//! least every second of run time), so memory does not grow with the
//! recording's length: replay, eval and the replay devices read through it.
//! The profile and the other metadata come first in the file (the recorder
//! writes them before any message), so they are known before the first
//! message; the summary section, when the file has one, gives the message
//! count and time range up front ([`summary_of`]). A file whose writer was
//! killed (no summary, maybe half a chunk at the end) reads up to its last
//! complete chunk; what follows is reported as [`RecordingReader::truncated`],
//! never a panic. Bytes that are not MCAP, a message that does not parse as
//! its topic's type, or a topic this version does not know are errors naming
//! the file, the topic and the log time. [`Recording`] is the whole file in
//! memory, for tests and small files.

use crate::record::{
    CommandMessage, FrameTruth, LegMessage, PROFILE_METADATA, SafetyEventMessage, TickMessage,
    topic,
};
use exohal_core::{Classification, ImuSample, MotorState};
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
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
pub struct RecordedMessage {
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
    pub messages: Vec<RecordedMessage>,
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
    /// Not an MCAP file, or records that do not hold together.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong, and where.
        message: String,
    },
    /// Damage inside the file (a chunk whose CRC does not match, a record
    /// that does not parse with more of the file after it): not a file cut
    /// short, which reads to its last whole chunk with a note.
    #[error("{path}: damaged after {messages} messages (byte {at} of the file): {what}")]
    Damaged {
        /// The file.
        path: String,
        /// Messages read before the damage.
        messages: u64,
        /// How far the reader had read, bytes.
        at: u64,
        /// What is damaged.
        what: String,
    },
    /// A message whose payload is not what its topic carries.
    #[error("{path}: {topic} message at log time {log_ns} ns: {source}")]
    Message {
        /// The file.
        path: String,
        /// The topic.
        topic: String,
        /// Its log time, ns.
        log_ns: u64,
        /// Why it does not decode.
        #[source]
        source: MessageError,
    },
}

/// Why one message's payload does not decode.
#[derive(Debug, thiserror::Error)]
pub enum MessageError {
    /// Not the JSON of the topic's schema.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A camera image in another format than JPEG.
    #[error("format {0:?}, expected \"jpeg\"")]
    ImageFormat(String),
    /// A camera image whose data is not base64.
    #[error("data: {0}")]
    Base64(#[from] base64::DecodeError),
    /// A topic exohal does not record.
    #[error("unknown topic {0:?}")]
    UnknownTopic(String),
}

impl Recording {
    /// Reads the file at `path`, frames' JPEG included.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        Self::read_with(path, Pixels::Decode)
    }

    /// Reads the file at `path`; `pixels` says whether frames' JPEG is
    /// decoded from base64 or left empty (analysis and re-runs need only
    /// the frame times). The whole file ends up in memory: streaming
    /// readers use [`RecordingReader`].
    pub fn read_with(path: &Path, pixels: Pixels) -> Result<Self, ReadError> {
        RecordingReader::open(path, pixels)?.collect_all()
    }

    /// Parses a recording held in memory, frames' JPEG included.
    pub fn parse(bytes: &[u8]) -> Result<Self, ReadError> {
        Self::parse_with(bytes, Pixels::Decode)
    }

    /// Parses a recording held in memory (see [`Recording::read_with`]);
    /// errors name it `(memory)`.
    pub fn parse_with(bytes: &[u8], pixels: Pixels) -> Result<Self, ReadError> {
        RecordingReader::new(bytes, Some(bytes.len() as u64), pixels, "(memory)")
            .and_then(RecordingReader::collect_all)
    }

    /// The resolved profile the run was recorded with (TOML), if recorded.
    pub fn profile_toml(&self) -> Option<&str> {
        self.metadata
            .get(PROFILE_METADATA)
            .and_then(|m| m.get("toml"))
            .map(String::as_str)
    }
}

/// A recorded profile as the run that made it had it: a `[safety]` key
/// added since (a new check) that the recording lacks is set to
/// [`exohal_core::control::safety::LEGACY_SAFETY_DEFAULTS`]'s value, off,
/// and a missing `assist.decision` to `paper` (the only rule before it), so
/// that a recording made before replays bit for bit and evaluates the
/// same. A profile written since has every key (the resolved
/// profile is recorded whole) and is left as it is.
pub fn with_legacy_defaults(toml: &mut String) {
    let Ok(mut table) = toml.parse::<toml::Table>() else {
        return;
    };
    let mut changed = false;
    if let Some(safety) = table.get_mut("safety").and_then(toml::Value::as_table_mut) {
        for (key, value) in exohal_core::control::safety::LEGACY_SAFETY_DEFAULTS {
            if !safety.contains_key(key) {
                safety.insert(key.to_string(), toml::Value::Float(value));
                changed = true;
            }
        }
    }
    // Before `assist.decision`, every step was decided by Eq. (10)'s vote.
    // (exohal records the resolved profile whole, `[assist]` included; a
    // profile without one was not written by `exohal run` and is left be.)
    if let Some(assist) = table.get_mut("assist").and_then(toml::Value::as_table_mut)
        && !assist.contains_key("decision")
    {
        let paper = exohal_core::assist::DecisionRule::Paper.name();
        assist.insert("decision".into(), toml::Value::String(paper.into()));
        changed = true;
    }
    if changed && let Ok(text) = toml::to_string(&table) {
        *toml = text;
    }
}

/// A recording read forward, one message at a time (see the module doc).
pub struct RecordingReader<R> {
    source: R,
    origin: String,
    reader: mcap::sans_io::LinearReader,
    pixels: Pixels,
    topics: BTreeMap<u16, String>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The first message, read while the metadata before it was.
    pending: Option<RecordedMessage>,
    /// Bytes taken from `source`, and its length when known.
    bytes_read: u64,
    bytes_total: Option<u64>,
    messages: u64,
    truncated: Option<String>,
    done: bool,
    /// Whether a read found the end of the file.
    at_end: bool,
}

impl RecordingReader<std::io::BufReader<std::fs::File>> {
    /// Opens the file at `path` and reads up to its first message: the
    /// metadata (the profile) is then known.
    pub fn open(path: &Path, pixels: Pixels) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        Self::new(
            std::io::BufReader::with_capacity(1 << 16, file),
            Some(len),
            pixels,
            &path.display().to_string(),
        )
    }
}

impl<R: Read> RecordingReader<R> {
    /// Reads `source` (`len` bytes long, when known), named `origin` in
    /// errors, up to its first message.
    pub fn new(
        mut source: R,
        len: Option<u64>,
        pixels: Pixels,
        origin: &str,
    ) -> Result<Self, ReadError> {
        let format = |message: String| ReadError::Format {
            path: origin.to_string(),
            message,
        };
        let mut magic = [0u8; 8];
        let mut got = 0;
        while got < magic.len() {
            match source.read(&mut magic[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(ReadError::Io {
                        path: origin.to_string(),
                        source: e,
                    });
                }
            }
        }
        if got < magic.len() || magic[..] != *mcap::MAGIC {
            return Err(format(
                "not an MCAP file (no MCAP magic at the start)".into(),
            ));
        }
        // The sans-io reader with a record length limit: a corrupt chunk
        // header that claims gigabytes is refused instead of allocated
        // (mcap 0.26's MessageStream sets no limit). No honest chunk of a
        // file is larger than the file times any compression ratio seen in
        // practice.
        let limit = len
            .map_or(usize::MAX, |l| usize::try_from(l).unwrap_or(usize::MAX))
            .saturating_mul(64)
            .clamp(1 << 20, 1 << 30);
        // Each chunk's CRC checked before any of its messages is yielded: a
        // flipped byte is damage, never a changed camera frame.
        let mut reader = mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default()
                .with_record_length_limit(limit)
                .with_prevalidate_chunk_crcs(true),
        );
        reader.insert(magic.len()).copy_from_slice(&magic);
        reader.notify_read(magic.len());
        let mut this = Self {
            source,
            origin: origin.to_string(),
            reader,
            pixels,
            topics: BTreeMap::new(),
            metadata: BTreeMap::new(),
            pending: None,
            bytes_read: magic.len() as u64,
            bytes_total: len,
            messages: 0,
            truncated: None,
            done: false,
            at_end: false,
        };
        this.pending = this.read_message()?;
        Ok(this)
    }

    /// Metadata records by name (those before the first message: the
    /// recorder writes them all there).
    pub fn metadata(&self) -> &BTreeMap<String, BTreeMap<String, String>> {
        &self.metadata
    }

    /// The resolved profile the run was recorded with (TOML), if recorded.
    pub fn profile_toml(&self) -> Option<&str> {
        self.metadata
            .get(PROFILE_METADATA)
            .and_then(|m| m.get("toml"))
            .map(String::as_str)
    }

    /// Why reading stopped before the end of the file, once it has (a
    /// killed writer, a damaged file): everything before it was read.
    pub fn truncated(&self) -> Option<&str> {
        self.truncated.as_deref()
    }

    /// Messages read so far.
    pub fn messages_read(&self) -> u64 {
        self.messages
    }

    /// The share of the file read so far, 0 to 1 (0 when its length is not
    /// known).
    pub fn progress(&self) -> f64 {
        match self.bytes_total {
            Some(total) if total > 0 => (self.bytes_read as f64 / total as f64).min(1.0),
            _ => 0.0,
        }
    }

    /// Whether the last message has been read.
    pub fn is_done(&self) -> bool {
        self.done && self.pending.is_none()
    }

    /// The next message, `None` after the last one.
    pub fn next_message(&mut self) -> Result<Option<RecordedMessage>, ReadError> {
        if let Some(message) = self.pending.take() {
            return Ok(Some(message));
        }
        self.read_message()
    }

    /// Every message that is left, with the metadata, as one [`Recording`].
    pub fn collect_all(mut self) -> Result<Recording, ReadError> {
        let mut messages = Vec::new();
        while let Some(message) = self.next_message()? {
            messages.push(message);
        }
        Ok(Recording {
            messages,
            metadata: self.metadata,
            truncated: self.truncated,
        })
    }

    /// The error for damage met now.
    fn damaged(&mut self, e: &dyn std::fmt::Display) -> ReadError {
        self.done = true;
        ReadError::Damaged {
            path: self.origin.clone(),
            messages: self.messages,
            at: self.bytes_read,
            what: e.to_string(),
        }
    }

    fn read_message(&mut self) -> Result<Option<RecordedMessage>, ReadError> {
        let format = |origin: &str, message: String| ReadError::Format {
            path: origin.to_string(),
            message,
        };
        while !self.done {
            let stopped = |messages: u64, e: &dyn std::fmt::Display| {
                format!("reading stopped after {messages} messages: {e}")
            };
            let (opcode, data) = match self.reader.next_event() {
                None => {
                    self.done = true;
                    // Bytes past the end magic: the reader stops at it.
                    let mut rest = [0u8; 1];
                    if self.truncated.is_none()
                        && matches!(self.source.read(&mut rest), Ok(n) if n > 0)
                    {
                        let more = self.bytes_total.map_or(String::from("some"), |t| {
                            t.saturating_sub(self.bytes_read).to_string()
                        });
                        self.truncated = Some(format!(
                            "{more} bytes after the end of the file were not read"
                        ));
                    }
                    break;
                }
                Some(Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need))) => {
                    let buffer = self.reader.insert(need);
                    let n = loop {
                        match self.source.read(buffer) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                            Err(e) => {
                                return Err(ReadError::Io {
                                    path: self.origin.clone(),
                                    source: e,
                                });
                            }
                        }
                    };
                    self.reader.notify_read(n);
                    self.bytes_read += n as u64;
                    self.at_end |= n == 0;
                    continue;
                }
                Some(Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data })) => (opcode, data),
                // Where the file ended first, it was cut short (a killed
                // writer): a note. Otherwise the file is damaged: an error.
                Some(Err(e)) if self.at_end => {
                    self.truncated = Some(stopped(self.messages, &e));
                    self.done = true;
                    break;
                }
                Some(Err(e)) => return Err(self.damaged(&e)),
            };
            let record = match mcap::parse_record(opcode, data) {
                Ok(record) => record,
                Err(e) => return Err(self.damaged(&e)),
            };
            match record {
                mcap::records::Record::Channel(c) => {
                    self.topics.insert(c.id, c.topic);
                }
                mcap::records::Record::Metadata(mut m) => {
                    if m.name == PROFILE_METADATA
                        && let Some(toml) = m.metadata.get_mut("toml")
                    {
                        with_legacy_defaults(toml);
                    }
                    self.metadata.insert(m.name, m.metadata);
                }
                mcap::records::Record::Message { header, data } => {
                    let log_ns = header.log_time;
                    let Some(topic) = self.topics.get(&header.channel_id).cloned() else {
                        return Err(format(
                            &self.origin,
                            format!(
                                "message at log time {log_ns} ns on channel {}, which no channel record declared",
                                header.channel_id
                            ),
                        ));
                    };
                    let recorded = decode(&topic, &data, self.pixels).map_err(|source| {
                        ReadError::Message {
                            path: self.origin.clone(),
                            topic: topic.clone(),
                            log_ns,
                            source,
                        }
                    })?;
                    // A frame's JSON is its base64 JPEG again: kept once, decoded.
                    let json = if topic == topic::CAMERA {
                        Vec::new()
                    } else {
                        data.into_owned()
                    };
                    self.messages += 1;
                    return Ok(Some(RecordedMessage {
                        topic,
                        log_ns,
                        json,
                        recorded,
                    }));
                }
                _ => {}
            }
        }
        Ok(None)
    }
}

impl<R: Read> Iterator for RecordingReader<R> {
    type Item = Result<RecordedMessage, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_message().transpose()
    }
}

/// Messages in file order, with what is known about their file: a
/// [`RecordingReader`] streaming one, or a [`Recording`] in memory
/// ([`Recording::cursor`]). Replay and eval read through it.
pub trait MessageSource {
    /// The next message, `None` after the last one.
    fn next_message(&mut self) -> Result<Option<RecordedMessage>, ReadError>;
    /// The resolved profile the run was recorded with (TOML), if recorded.
    fn profile_toml(&self) -> Option<&str>;
    /// Why reading stopped before the end of the file, once it has.
    fn truncated(&self) -> Option<&str>;
    /// The share of the file read so far, 0 to 1.
    fn progress(&self) -> f64;
}

impl<R: Read> MessageSource for RecordingReader<R> {
    fn next_message(&mut self) -> Result<Option<RecordedMessage>, ReadError> {
        RecordingReader::next_message(self)
    }
    fn profile_toml(&self) -> Option<&str> {
        RecordingReader::profile_toml(self)
    }
    fn truncated(&self) -> Option<&str> {
        RecordingReader::truncated(self)
    }
    fn progress(&self) -> f64 {
        RecordingReader::progress(self)
    }
}

/// A [`Recording`] in memory read as a [`MessageSource`] (each message
/// cloned out).
pub struct RecordingCursor<'a> {
    recording: &'a Recording,
    next: usize,
}

impl Recording {
    /// Its messages as a [`MessageSource`].
    pub fn cursor(&self) -> RecordingCursor<'_> {
        RecordingCursor {
            recording: self,
            next: 0,
        }
    }
}

impl MessageSource for RecordingCursor<'_> {
    fn next_message(&mut self) -> Result<Option<RecordedMessage>, ReadError> {
        let message = self.recording.messages.get(self.next).cloned();
        self.next += usize::from(message.is_some());
        Ok(message)
    }
    fn profile_toml(&self) -> Option<&str> {
        self.recording.profile_toml()
    }
    fn truncated(&self) -> Option<&str> {
        // Known from the start: the recording was read whole.
        self.recording.truncated.as_deref()
    }
    fn progress(&self) -> f64 {
        self.next as f64 / self.recording.messages.len().max(1) as f64
    }
}

/// What a recording's summary section says, read from its end without
/// reading the rest: `None` for a file without one (a killed writer's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Summary {
    /// Messages in the file.
    pub messages: u64,
    /// Log time of the first and the last message, ns.
    pub start_ns: u64,
    /// See `start_ns`.
    pub end_ns: u64,
}

/// The summary of the file at `path` (see [`Summary`]); `None` where the
/// file has no summary or its end is not an MCAP footer.
pub fn summary_of(path: &Path) -> Option<Summary> {
    // The end of a file: Footer record (opcode, u64 length 20, summary
    // start, summary offset start, CRC), then the magic.
    const FOOTER_LEN: u64 = 1 + 8 + 20 + 8;
    let mut file = std::fs::File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    if len < FOOTER_LEN + 8 {
        return None;
    }
    let mut footer = [0u8; FOOTER_LEN as usize];
    file.seek(SeekFrom::Start(len - FOOTER_LEN)).ok()?;
    file.read_exact(&mut footer).ok()?;
    if footer[0] != mcap::records::op::FOOTER || footer[29..] != *mcap::MAGIC {
        return None;
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().ok()?);
    if summary_start == 0 || summary_start >= len - FOOTER_LEN {
        return None;
    }
    let mut section = vec![0u8; usize::try_from(len - FOOTER_LEN - summary_start).ok()?];
    file.seek(SeekFrom::Start(summary_start)).ok()?;
    file.read_exact(&mut section).ok()?;
    let mut at = 0usize;
    while at + 9 <= section.len() {
        let opcode = section[at];
        let length =
            usize::try_from(u64::from_le_bytes(section[at + 1..at + 9].try_into().ok()?)).ok()?;
        let body = section.get(at + 9..at + 9 + length)?;
        if opcode == mcap::records::op::STATISTICS
            && let Ok(mcap::records::Record::Statistics(s)) = mcap::parse_record(opcode, body)
        {
            return Some(Summary {
                messages: s.message_count,
                start_ns: s.message_start_time,
                end_ns: s.message_end_time,
            });
        }
        at += 9 + length;
    }
    None
}

fn leg_of(topics: [&str; 2], topic: &str) -> Option<usize> {
    topics.iter().position(|t| *t == topic)
}

fn decode(topic_name: &str, data: &[u8], pixels: Pixels) -> Result<Recorded, MessageError> {
    fn json<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, MessageError> {
        Ok(serde_json::from_slice(data)?)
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
            let image: Image = serde_json::from_slice(data)?;
            if image.format != "jpeg" {
                return Err(MessageError::ImageFormat(image.format.into_owned()));
            }
            let jpeg = match pixels {
                Pixels::Decode => {
                    use base64::Engine;
                    base64::engine::general_purpose::STANDARD.decode(image.data.as_bytes())?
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
        other => Err(MessageError::UnknownTopic(other.to_string())),
    }
}
