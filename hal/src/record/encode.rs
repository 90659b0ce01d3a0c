//! The one encoding of queued messages into the channels' JSON, which
//! the writer and the live server share.

use super::*;

pub(crate) fn foxglove_time(t_ns: u64) -> serde_json::Value {
    serde_json::json!({ "sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000 })
}

/// One message as it goes on a channel: JSON of the channel's schema.
#[derive(Clone, Copy, Debug)]
pub struct Encoded<'a> {
    /// The channel.
    pub channel: Channel,
    /// Log time, ns: the tick it entered or left the controller.
    pub log_ns: u64,
    /// Publish time, ns: when the data was acquired.
    pub publish_ns: u64,
    /// The JSON.
    pub data: &'a [u8],
}

/// Why a queued message could not be encoded, or what the receiver of its
/// encoded messages said.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// A channel's value did not serialize.
    #[error("{topic}: {source}")]
    Json {
        /// The channel's topic.
        topic: &'static str,
        /// What serde_json said.
        source: serde_json::Error,
    },
    /// A raw frame larger than JPEG's 65,535 pixels a side.
    #[error("frame at {t_ns} ns is {width}x{height}, too large for JPEG")]
    TooLargeForJpeg {
        /// The frame's time, ns.
        t_ns: u64,
        /// Its width, pixels.
        width: u32,
        /// Its height, pixels.
        height: u32,
    },
    /// The JPEG encoder refused a raw frame.
    #[error("JPEG-encoding the frame at {t_ns} ns: {source}")]
    Jpeg {
        /// The frame's time, ns.
        t_ns: u64,
        /// What the encoder said.
        source: jpeg_encoder::EncodingError,
    },
    /// The receiver of the encoded messages (the MCAP writer, a live
    /// server) failed, with the causes it gave.
    #[error("{0}")]
    Sink(String),
}

/// What encoding one queued message did besides its messages.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EncodeStats {
    /// Camera frames encoded.
    pub frames: u64,
    /// Camera frames left out because their buffer was not what their
    /// header said (each a warning on `/log`).
    pub defective_frames: u64,
    /// Time spent JPEG-encoding raw frames, s.
    pub jpeg_encode_s: f64,
}

/// Turns queued messages into the channels' JSON: the recorder writes what
/// it makes to the file, a live server sends the same to its clients. Its
/// buffers are reused from message to message.
#[derive(Default)]
pub struct Encoder {
    jpeg: Vec<u8>,
    json: Vec<u8>,
}

impl Encoder {
    /// Encodes `message` into its channels' messages (a tick makes up to
    /// 18, in the order of the module doc), each handed to `out`; stops at
    /// the first error `out` returns. Err names what could not be encoded
    /// or what `out` said.
    pub fn encode(
        &mut self,
        message: &Message,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<EncodeStats, EncodeError> {
        let mut stats = EncodeStats::default();
        match &message.0 {
            Entry::Frame(frame) => self.frame(frame, &mut stats, out)?,
            Entry::Tick(tick) => self.tick(tick, out)?,
            Entry::Safety(event) => {
                let t_ns = event.t_ns();
                let (level, line) = event.log_line();
                self.log_line(t_ns, level, &line, out)?;
                let mut written = Ok(());
                event.describe(&mut |_, line| {
                    if written.is_ok() {
                        let message = SafetyEventMessage {
                            t_ns,
                            device: line.device.into(),
                            kind: line.kind.into(),
                            action: line.action.into(),
                            state: line.state.into_owned(),
                            client: line.client.map(str::to_string),
                        };
                        written = self.value(Channel::Safety, t_ns, t_ns, &message, out);
                    }
                });
                written?;
            }
            Entry::Log {
                t_ns,
                level,
                message,
            } => self.log_line(*t_ns, *level, message, out)?,
        }
        Ok(stats)
    }

    fn value<T: Serialize>(
        &mut self,
        channel: Channel,
        log_ns: u64,
        publish_ns: u64,
        value: &T,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        self.json.clear();
        serde_json::to_writer(&mut self.json, value).map_err(|source| EncodeError::Json {
            topic: channel.topic(),
            source,
        })?;
        out(Encoded {
            channel,
            log_ns,
            publish_ns,
            data: &self.json,
        })
    }

    fn log_line(
        &mut self,
        t_ns: u64,
        level: LogLevel,
        message: &str,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        let value = serde_json::json!({
            "timestamp": foxglove_time(t_ns),
            "level": level as u8,
            "message": message,
            "name": "exohal",
            "file": "",
            "line": 0,
        });
        self.value(Channel::Log, t_ns, t_ns, &value, out)
    }

    /// One frame, JPEG-encoding raw pixels.
    fn frame(
        &mut self,
        frame: &Frame,
        stats: &mut EncodeStats,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        if let Err(defect) = frame.check() {
            // A broken frame is no reason to stop recording everything else:
            // it is noted where it would have been.
            stats.defective_frames += 1;
            let message = format!("camera frame at {} ns not recorded: {defect}", frame.t_ns);
            return self.log_line(frame.t_ns, LogLevel::Warning, &message, out);
        }
        let jpeg: &[u8] = match frame.format {
            PixelFormat::Jpeg => &frame.data,
            PixelFormat::Rgb8 => {
                let started = Instant::now();
                self.jpeg.clear();
                let (Ok(w), Ok(h)) = (u16::try_from(frame.width), u16::try_from(frame.height))
                else {
                    return Err(EncodeError::TooLargeForJpeg {
                        t_ns: frame.t_ns,
                        width: frame.width,
                        height: frame.height,
                    });
                };
                jpeg_encoder::Encoder::new(&mut self.jpeg, JPEG_QUALITY)
                    .encode(&frame.data, w, h, jpeg_encoder::ColorType::Rgb)
                    .map_err(|source| EncodeError::Jpeg {
                        t_ns: frame.t_ns,
                        source,
                    })?;
                stats.jpeg_encode_s += started.elapsed().as_secs_f64();
                &self.jpeg
            }
        };
        let value = serde_json::json!({
            "timestamp": foxglove_time(frame.t_ns),
            "frame_id": "camera",
            "data": base64::engine::general_purpose::STANDARD.encode(jpeg),
            "format": "jpeg",
        });
        self.value(Channel::Camera, frame.t_ns, frame.t_ns, &value, out)?;
        stats.frames += 1;
        if let Some(terrain) = frame.truth {
            let truth = FrameTruth {
                t_ns: frame.t_ns,
                terrain,
            };
            self.value(Channel::CameraTruth, frame.t_ns, frame.t_ns, &truth, out)?;
        }
        Ok(())
    }

    fn tick(
        &mut self,
        tick: &TickEntry,
        out: &mut dyn FnMut(Encoded<'_>) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        let t = tick.message.t_ns;
        for leg in 0..2 {
            if let Some(sample) = tick.imu[leg] {
                self.value(Channel::Imu(leg), t, sample.t_ns, &sample, out)?;
            }
            if let Some(state) = tick.motor[leg] {
                self.value(Channel::MotorState(leg), t, state.t_ns, &state, out)?;
            }
        }
        for c in tick.classifications.iter().flatten() {
            self.value(Channel::Classification, t, c.t_ns, c, out)?;
        }
        self.value(Channel::Tick, t, t, &tick.message, out)?;
        for leg in 0..2 {
            let telemetry = LegMessage {
                t_ns: t,
                telemetry: tick.legs[leg],
            };
            self.value(Channel::Controller(leg), t, t, &telemetry, out)?;
            if let Some(sent) = tick.sent[leg] {
                let command = CommandMessage {
                    t_ns: t,
                    command: tick.commands[leg],
                    sent: Some(sent),
                };
                self.value(Channel::MotorCommand(leg), t, t, &command, out)?;
            }
        }
        Ok(())
    }
}
