//! Register access over the UART link: one request, one reply, with the
//! retries, resynchronisation and timeouts a real UART needs.
//!
//! Each transaction drops stale input, sends the request and parses the
//! reply out of whatever arrives before the deadline ([`parse_reply`]).
//! Transient statuses (BUS_OVER_RUN above all, which the sensor sends while
//! the fusion is busy), timeouts and replies lost in garbage are retried a
//! bounded number of times; address, permission and length errors are not.
//! Every error names the port, the register and the status.

use crate::protocol::{Expect, Parsed, Reply, WriteRequest, parse_reply, read_request};
use crate::registers::{MAX_TRANSFER, Status};
use exohal_core::{DeviceError, ErrorKind};
use exohal_hal::transport::serial::ByteLink;
use std::time::{Duration, Instant};

/// How a link retries and waits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkPolicy {
    /// Resends after the first attempt.
    pub retries: u32,
    /// How long a read waits for its reply.
    pub read_timeout: Duration,
    /// How long a write waits for its status.
    pub write_timeout: Duration,
}

impl Default for LinkPolicy {
    /// Adafruit's timeouts (100 ms for reads, 250 ms for writes) and five
    /// attempts: bring-up settings. Streaming shortens the read timeout.
    fn default() -> Self {
        Self {
            retries: 4,
            read_timeout: Duration::from_millis(100),
            write_timeout: Duration::from_millis(250),
        }
    }
}

/// What the link went through, for diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Requests sent (retries included).
    pub requests: u64,
    /// Resends after a transient status, a timeout or a garbled reply.
    pub retries: u64,
    /// BUS_OVER_RUN_ERROR replies.
    pub overruns: u64,
    /// Attempts that got no reply in time.
    pub timeouts: u64,
    /// Bytes skipped while resynchronising.
    pub garbage_bytes: u64,
}

/// A BNO055 on a byte link.
pub struct Bno055Link {
    link: Box<dyn ByteLink>,
    policy: LinkPolicy,
    stats: LinkStats,
    received: Vec<u8>,
}

/// The request a message is about; formatted only when there is an error,
/// so the sampling loop formats nothing.
#[derive(Clone, Copy, Debug)]
struct Op {
    write: bool,
    register: u8,
    len: usize,
}

impl std::fmt::Display for Op {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let op = if self.write { "write" } else { "read" };
        write!(f, "{op} 0x{:02X} ({} bytes)", self.register, self.len)
    }
}

/// Why one attempt failed.
enum Attempt {
    Status(Status),
    Timeout,
}

impl Bno055Link {
    /// Wraps `link`.
    pub fn new(link: Box<dyn ByteLink>, policy: LinkPolicy) -> Self {
        Self {
            link,
            policy,
            stats: LinkStats::default(),
            received: Vec::with_capacity(2 * MAX_TRANSFER),
        }
    }

    /// The port's name.
    pub fn port(&self) -> &str {
        self.link.name()
    }

    /// What the link went through so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Starts the statistics afresh (streaming after bring-up).
    pub fn reset_stats(&mut self) {
        self.stats = LinkStats::default();
    }

    /// The retry policy.
    pub fn policy(&self) -> LinkPolicy {
        self.policy
    }

    /// Changes the retry policy (bring-up polls with short timeouts).
    pub fn set_policy(&mut self, policy: LinkPolicy) {
        self.policy = policy;
    }

    fn error(&self, kind: ErrorKind, what: Op, detail: impl std::fmt::Display) -> DeviceError {
        DeviceError::new(kind, format!("bno055 on {}: {what}: {detail}", self.port()))
    }

    /// Reads `buffer.len()` bytes from `register` (of the selected page);
    /// longer reads are split into transfers of 128.
    pub fn read(&mut self, register: u8, buffer: &mut [u8]) -> Result<(), DeviceError> {
        let mut offset = 0;
        while offset < buffer.len() {
            let n = (buffer.len() - offset).min(MAX_TRANSFER);
            let at = register.wrapping_add(offset as u8);
            self.read_chunk(at, &mut buffer[offset..offset + n])?;
            offset += n;
        }
        Ok(())
    }

    /// Reads one register.
    pub fn read_u8(&mut self, register: u8) -> Result<u8, DeviceError> {
        let mut b = [0u8];
        self.read(register, &mut b)?;
        Ok(b[0])
    }

    fn read_chunk(&mut self, register: u8, out: &mut [u8]) -> Result<(), DeviceError> {
        let len = out.len() as u8;
        let what = Op {
            write: false,
            register,
            len: len as usize,
        };
        let request = read_request(register, len);
        let timeout = self.policy.read_timeout;
        self.transact(what, &request, Expect::Read(len), timeout, Some(out))
    }

    /// Writes `data` from `register` (of the selected page).
    pub fn write(&mut self, register: u8, data: &[u8]) -> Result<(), DeviceError> {
        for (k, chunk) in data.chunks(MAX_TRANSFER).enumerate() {
            let at = register.wrapping_add((k * MAX_TRANSFER) as u8);
            let what = Op {
                write: true,
                register: at,
                len: chunk.len(),
            };
            let request = WriteRequest::new(at, chunk);
            let timeout = self.policy.write_timeout;
            self.transact(what, request.as_bytes(), Expect::Write, timeout, None)?;
        }
        Ok(())
    }

    /// Writes one register.
    pub fn write_u8(&mut self, register: u8, value: u8) -> Result<(), DeviceError> {
        self.write(register, &[value])
    }

    /// Sends a write whose reply may never come (a reset): a missing reply
    /// is not an error.
    pub fn write_unanswered(&mut self, register: u8, value: u8) -> Result<(), DeviceError> {
        match self.write(register, &[value]) {
            Ok(()) => Ok(()),
            Err(e) if e.kind == ErrorKind::Timeout => Ok(()),
            Err(e) => Err(e),
        }
    }

    fn transact(
        &mut self,
        what: Op,
        request: &[u8],
        expect: Expect,
        timeout: Duration,
        mut out: Option<&mut [u8]>,
    ) -> Result<(), DeviceError> {
        let mut last = Attempt::Timeout;
        for attempt in 0..=self.policy.retries {
            if attempt > 0 {
                self.stats.retries += 1;
            }
            let outcome = self
                .attempt(request, expect, timeout, out.as_deref_mut())
                .map_err(|e| DeviceError::new(e.kind, format!("bno055 {what}: {}", e.message)))?;
            match outcome {
                None => return Ok(()),
                Some(Attempt::Status(s)) if !s.transient() => {
                    return Err(self.error(
                        ErrorKind::DeviceFault,
                        what,
                        format!("the sensor answered {s}"),
                    ));
                }
                Some(failed) => {
                    if matches!(failed, Attempt::Status(Status::BusOverRun)) {
                        // The fusion is busy for a few milliseconds.
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    last = failed;
                }
            }
        }
        let attempts = self.policy.retries + 1;
        Err(match last {
            Attempt::Status(s) => self.error(
                ErrorKind::Busy,
                what,
                format!("the sensor answered {s} to all {attempts} attempts"),
            ),
            Attempt::Timeout => self.error(
                ErrorKind::Timeout,
                what,
                format!(
                    "no valid reply within {} ms to any of {attempts} attempts (last bytes received: {})",
                    timeout.as_millis(),
                    hex(&self.received)
                ),
            ),
        })
    }

    /// One request and its reply: `Ok(None)` on success, `Ok(Some(why))` for
    /// a failure worth a resend, `Err` when the link itself failed.
    fn attempt(
        &mut self,
        request: &[u8],
        expect: Expect,
        timeout: Duration,
        out: Option<&mut [u8]>,
    ) -> Result<Option<Attempt>, DeviceError> {
        self.link.discard_input()?;
        self.received.clear();
        self.stats.requests += 1;
        self.link.write_all(request)?;
        let deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 2 * MAX_TRANSFER];
        loop {
            let now = Instant::now();
            if now >= deadline {
                self.stats.timeouts += 1;
                self.stats.garbage_bytes += self.received.len() as u64;
                return Ok(Some(Attempt::Timeout));
            }
            let n = self.link.read(&mut chunk, deadline - now)?;
            if n == 0 {
                continue;
            }
            self.received.extend_from_slice(&chunk[..n]);
            match parse_reply(&self.received, expect) {
                Parsed::Incomplete { .. } => continue,
                Parsed::Reply { reply, garbage, .. } => {
                    self.stats.garbage_bytes += garbage as u64;
                    return Ok(match (reply, expect) {
                        (Reply::Data(data), _) => {
                            if let Some(out) = out {
                                out.copy_from_slice(data);
                            }
                            None
                        }
                        (Reply::Status(Status::WriteSuccess), Expect::Write) => None,
                        (Reply::Status(s), _) => {
                            if s == Status::BusOverRun {
                                self.stats.overruns += 1;
                            }
                            Some(Attempt::Status(s))
                        }
                    });
                }
            }
        }
    }
}

/// Up to 16 bytes as hex, for messages.
pub(crate) fn hex(bytes: &[u8]) -> String {
    if bytes.is_empty() {
        return "none".into();
    }
    let mut s: Vec<String> = bytes.iter().take(16).map(|b| format!("{b:02X}")).collect();
    if bytes.len() > 16 {
        s.push(format!("… ({} bytes)", bytes.len()));
    }
    s.join(" ")
}
