//! The MCAP writer: a thread behind a bounded queue that encodes each
//! queued message and writes it, zstd chunks written whole; a full disk
//! stops the writing and is reported, never the run. Its pair is
//! [`super::reader`].

use super::*;

/// How the queue behaves when it is full.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordMode {
    /// The sender waits (virtual time: nothing is ever dropped).
    BackPressure,
    /// The message is dropped and counted (real time: the loop never waits).
    DropWhenFull,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file exists; recordings are never overwritten.
    #[error("{0}: the file exists; a recording is never overwritten, choose another path")]
    Exists(PathBuf),
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The recording.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: writing MCAP: {message}")]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// What the writer said.
        message: String,
    },
    /// The file was removed (or its folder) while the run wrote it: what
    /// was written is gone.
    #[error(
        "{0}: removed during the run (the file or its folder is gone): nothing of the recording is left"
    )]
    Removed(PathBuf),
}

/// What a finished recording holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordStats {
    /// Messages written, all channels.
    pub messages: u64,
    /// Camera frames written.
    pub frames: u64,
    /// Messages dropped because the queue was full (real time only).
    pub dropped: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// Time the recorder thread spent JPEG-encoding raw frames, s.
    pub jpeg_encode_s: f64,
    /// Time the recorder thread spent serialising and writing, s (JPEG
    /// encoding excluded).
    pub write_s: f64,
    /// Camera frames not recorded because their buffer was not what their
    /// header said (each is a warning in `/log`).
    pub defective_frames: u64,
}

/// The recording's file: writes go straight to it, and fail with ENOSPC
/// once an injected disk-full fault is due.
pub(crate) struct RecordFile {
    file: File,
    full: Arc<AtomicBool>,
}

impl std::io::Write for RecordFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.full.load(Ordering::Relaxed) {
            return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
        }
        self.file.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl std::io::Seek for RecordFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

/// A recording in progress: the writer thread and the first sink.
pub struct Recorder {
    sink: RecordSink,
    thread: JoinHandle<Result<RecordStats, RecordError>>,
    path: PathBuf,
    disk_full_at_ns: Arc<AtomicU64>,
    /// The created file's device and inode.
    identity: Option<(u64, u64)>,
}

impl Recorder {
    /// Creates `path` (never overwriting it), writes the header, the
    /// channels and the metadata `profile` (name, then key-value pairs), and
    /// starts the writer thread with a queue of `queue_len` entries.
    pub fn create(
        path: &Path,
        mode: RecordMode,
        queue_len: usize,
        metadata: &[(&str, BTreeMap<String, String>)],
    ) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::AlreadyExists => RecordError::Exists(path.to_path_buf()),
                _ => io(e),
            })?;
        let full = Arc::new(AtomicBool::new(false));
        let file = RecordFile {
            file,
            full: full.clone(),
        };
        let identity = file_identity(path);
        // A recording whose header cannot be written leaves no empty file
        // behind to block the retry.
        let opened = ChannelWriter::new(file, path).and_then(|mut writer| {
            for (name, entries) in metadata {
                writer.metadata(name, entries)?;
            }
            Ok(writer)
        });
        let writer = match opened {
            Ok(writer) => writer,
            Err(e) => {
                let _ = std::fs::remove_file(path);
                return Err(e);
            }
        };
        let (sender, receiver) = sync_channel(queue_len.max(1));
        let sink = RecordSink::new(sender, mode, 0);
        let disk_full_at_ns = Arc::new(AtomicU64::new(u64::MAX));
        let thread = {
            let (failed, disk_full_at_ns) = (sink.failed.clone(), disk_full_at_ns.clone());
            std::thread::Builder::new()
                .name("exohal-recorder".into())
                .spawn(move || writer.run(receiver, &failed, &full, &disk_full_at_ns))
                .map_err(io)?
        };
        Ok(Self {
            sink,
            thread,
            path: path.to_path_buf(),
            disk_full_at_ns,
            identity,
        })
    }

    /// Injects a full disk (`recorder:disk-full`): from the first entry
    /// whose log time is `at_ns` or later, every write fails with ENOSPC.
    /// The file keeps the chunks written before.
    pub fn inject_disk_full(&self, at_ns: u64) {
        self.disk_full_at_ns.store(at_ns, Ordering::Relaxed);
    }

    /// A sink that feeds this recording.
    pub fn sink(&self) -> RecordSink {
        self.sink.clone()
    }

    /// The recording's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Closes the queue (every other sink must have been dropped, or the
    /// thread waits for them), writes what is left and the summary section.
    pub fn finish(self) -> Result<RecordStats, RecordError> {
        let dropped = self.sink.dropped.clone();
        drop(self.sink);
        let mut stats = match self.thread.join() {
            Ok(result) => result?,
            Err(_) => {
                return Err(RecordError::Mcap {
                    path: self.path,
                    message: "the recorder thread panicked".into(),
                });
            }
        };
        stats.dropped = dropped.load(Ordering::Relaxed);
        // The file written is still the file at the path: else it (or its
        // folder) was removed while the run went on.
        if self.identity.is_some() && file_identity(&self.path) != self.identity {
            return Err(RecordError::Removed(self.path));
        }
        Ok(stats)
    }
}

/// A file's device and inode, if it exists.
pub(crate) fn file_identity(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// The writer thread's state.
pub(crate) struct ChannelWriter {
    mcap: mcap::Writer<RecordFile>,
    path: PathBuf,
    /// Channel ids, by [`Channel::index`].
    channels: [u16; Channel::ALL.len()],
    sequence: [u32; Channel::ALL.len()],
    last_flush_ns: u64,
    stats: RecordStats,
    encoder: Encoder,
}

/// An error and what caused it (the MCAP writer's I/O errors carry the OS's
/// reason, ENOSPC say, only as their source).
pub(crate) fn with_causes(e: &dyn std::error::Error) -> String {
    let mut message = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        message.push_str(": ");
        message.push_str(&c.to_string());
        cause = c.source();
    }
    message
}

impl ChannelWriter {
    fn new(file: RecordFile, path: &Path) -> Result<Self, RecordError> {
        let mcap_error = |e: mcap::McapError| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("exohal")
            .library(concat!("exohal ", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .create(file)
            .map_err(mcap_error)?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = [0u16; Channel::ALL.len()];
        let none = BTreeMap::new();
        for channel in Channel::ALL {
            let name = channel.schema_name();
            let schema = match schemas.get(name) {
                Some(id) => *id,
                None => {
                    let id = mcap
                        .add_schema(name, "jsonschema", &channel.schema())
                        .map_err(mcap_error)?;
                    schemas.insert(name, id);
                    id
                }
            };
            channels[channel.index()] = mcap
                .add_channel(schema, channel.topic(), "json", &none)
                .map_err(mcap_error)?;
        }
        Ok(Self {
            mcap,
            path: path.to_path_buf(),
            channels,
            sequence: [0; Channel::ALL.len()],
            last_flush_ns: 0,
            stats: RecordStats::default(),
            encoder: Encoder::default(),
        })
    }

    fn mcap_error(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    fn metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.mcap
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: entries.clone(),
            })
            .map_err(|e| self.mcap_error(e))
    }

    fn run(
        mut self,
        receiver: Receiver<Entry>,
        failed: &AtomicBool,
        full: &AtomicBool,
        disk_full_at_ns: &AtomicU64,
    ) -> Result<RecordStats, RecordError> {
        let mut result = Ok(());
        for entry in receiver.iter() {
            if result.is_err() {
                // Keep draining so that senders never block on a dead
                // recorder, without writing; report the failure at the end.
                continue;
            }
            if entry.log_time() >= disk_full_at_ns.load(Ordering::Relaxed) {
                full.store(true, Ordering::Relaxed);
            }
            if let Err(e) = self.entry(&Message(entry)) {
                failed.store(true, Ordering::Relaxed);
                result = Err(e);
            }
        }
        if let Err(e) = result {
            // Nothing more can be written: the file ends with its last
            // complete chunk, which a streaming reader reads (the writer's
            // drop tries to close it and fails quietly).
            return Err(e);
        }
        let finished = self
            .mcap
            .finish()
            .map_err(|e| self.mcap_error(with_causes(&e)));
        result?;
        finished?;
        self.stats.bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        Ok(self.stats)
    }

    fn entry(&mut self, message: &Message) -> Result<(), RecordError> {
        let started = Instant::now();
        let Self {
            mcap,
            path,
            channels,
            sequence,
            stats,
            encoder,
            ..
        } = self;
        let encoded = encoder
            .encode(message, &mut |m| {
                let i = m.channel.index();
                sequence[i] = sequence[i].wrapping_add(1);
                let header = mcap::records::MessageHeader {
                    channel_id: channels[i],
                    sequence: sequence[i],
                    log_time: m.log_ns,
                    publish_time: m.publish_ns,
                };
                mcap.write_to_known_channel(&header, m.data)
                    .map_err(|e| EncodeError::Sink(with_causes(&e)))?;
                stats.messages += 1;
                Ok(())
            })
            .map_err(|e| RecordError::Mcap {
                path: path.clone(),
                message: e.to_string(),
            })?;
        stats.frames += encoded.frames;
        stats.defective_frames += encoded.defective_frames;
        let log_time = message.log_time();
        if log_time >= self.last_flush_ns.saturating_add(FLUSH_INTERVAL_NS) {
            self.last_flush_ns = log_time;
            self.mcap
                .flush()
                .map_err(|e| self.mcap_error(with_causes(&e)))?;
        }
        self.stats.jpeg_encode_s += encoded.jpeg_encode_s;
        self.stats.write_s += started.elapsed().as_secs_f64() - encoded.jpeg_encode_s;
        Ok(())
    }
}
