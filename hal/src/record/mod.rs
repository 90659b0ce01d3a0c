//! The run recorder (docs/design.md §5): one MCAP file per run, written by its own
//! thread from a bounded queue, in zstd-compressed chunks.
//!
//! # Channels
//!
//! Every message is JSON (`message_encoding = "json"`) under a JSON Schema
//! (`jsonschema`): Foxglove opens them all, Python's `mcap` reads them with
//! the standard library's `json`, and the floats survive bit for bit (the
//! shortest representation that parses back to the same `f64`), which the
//! deterministic re-run (`exohal replay --check`) relies on.
//!
//! | topic | schema | one message per |
//! |---|---|---|
//! | `/camera` | `foxglove.CompressedImage` (JPEG) | camera frame |
//! | `/camera/truth` | `exohal.FrameTruth` | camera frame, when the source knows the terrain ahead |
//! | `/classification` | `exohal.Classification` | classification delivered to the controller |
//! | `/imu/left`, `/imu/right` | `exohal.ImuSample` | IMU sample fed to the controller |
//! | `/motor/left/state`, `/motor/right/state` | `exohal.MotorState` | motor feedback fed to the controller |
//! | `/tick` | `exohal.Tick` | control tick: safety decision, operator events, truth under each leg |
//! | `/controller/left`, `/controller/right` | `exohal.LegTelemetry` | control tick: every stage of that leg |
//! | `/motor/left/command`, `/motor/right/command` | `exohal.MotorCommand` | control tick |
//! | `/log` | `foxglove.Log` | log line (run start and end, every warning) |
//! | `/safety` | `exohal.SafetyEvent` | safety event: a fault (one per fault), vision lost or restored, a re-arm, an operator's change or call (with its client) |
//!
//! Log time is the control tick at which a message entered or left the
//! controller (for a frame, its acquisition time); publish time is when the
//! data was acquired. Within one tick the inputs come first, then `/tick`,
//! then the outputs. The resolved profile is the metadata record
//! `exohal.profile` (`toml`, `origin`, `exohal_version`).
//!
//! [`Channel`] is the one table of these channels and [`Encoder`] the one
//! encoding of what a run queues: the live server (`exohal-live`) serves
//! the same channels from a second queue ([`message_queue`]) that the
//! operator's taps feed ([`Sinks`]).
//!
//! # Losing nothing, and saying so
//!
//! The queue is bounded. In virtual time the sender blocks when it is full
//! ([`RecordMode::BackPressure`]): the run slows down to the recorder and
//! nothing is dropped. In real time the control loop never waits
//! ([`RecordMode::DropWhenFull`]): a message that does not fit is dropped and
//! counted ([`RecordStats::dropped`]), and the summary reports the count.
//!
//! # Surviving a kill
//!
//! Chunks are built in memory and written whole (the writer does not seek
//! back into a chunk it is streaming), straight to the file with no user-space
//! buffer in between, and a chunk is closed at least every
//! [`FLUSH_INTERVAL_NS`] of log time. A run killed with SIGKILL leaves a file
//! whose complete chunks a streaming reader reads; it loses at most the last
//! second. An existing file is never overwritten: [`Recorder::create`] fails
//! and names it.

mod channel;
mod encode;
mod queue;
pub mod reader;
mod safety_event;
mod writer;

pub use channel::*;
pub use encode::*;
pub use queue::*;
pub use safety_event::{OperatorNote, SafetyEvent, SafetyEventLine};
pub use writer::*;

use base64::Engine;
use exohal_core::control::SafetyTelemetry;
use exohal_core::{
    Classification, Frame, ImuSample, LegTelemetry, MotorCommand, MotorState, PixelFormat,
    SentCommand, Terrain, TickInput, TickOutput,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Instant;

/// Name of the metadata record that holds the resolved profile.
pub const PROFILE_METADATA: &str = "exohal.profile";

/// A chunk is closed at least this often (log time), so that a killed run
/// loses at most this much.
pub const FLUSH_INTERVAL_NS: u64 = 1_000_000_000;

/// Most classifications one tick carries into the recording; more are
/// counted as dropped (the vote accepts far fewer per tick in practice).
pub const MAX_CLASSIFICATIONS_PER_TICK: usize = 8;

/// JPEG quality of frames the recorder encodes itself (raw RGB sources).
pub const JPEG_QUALITY: u8 = 85;
