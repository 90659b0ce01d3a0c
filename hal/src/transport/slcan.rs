//! slcan (LAWICEL serial-line CAN), as CANable- and USBtin-class USB
//! adapters speak it: a [`CanTransport`] over a serial [`ByteLink`].
//!
//! Every command and every received frame is a line of ASCII ended by CR;
//! the adapter answers a command with CR (done) or BEL (refused), and some
//! acknowledge a transmitted frame with `z` / `Z`.
//!
//! * `Sn` sets the bitrate (`S8` = 1 Mbit/s), `O` opens the channel, `C`
//!   closes it.
//! * `tIIILDD…` is a standard frame (3 hex digits of identifier, the length,
//!   the data), `TIIIIIIIILDD…` an extended one (8 hex digits).

use crate::transport::can::CanFrame;
use crate::transport::can_bus::CanTransport;
use crate::transport::serial::ByteLink;
use exohal_core::{DeviceError, ErrorKind};
use std::time::{Duration, Instant};

/// The `Sn` command of a bitrate, if slcan has one.
pub fn bitrate_command(bitrate: u32) -> Option<&'static str> {
    Some(match bitrate {
        10_000 => "S0",
        20_000 => "S1",
        50_000 => "S2",
        100_000 => "S3",
        125_000 => "S4",
        250_000 => "S5",
        500_000 => "S6",
        800_000 => "S7",
        1_000_000 => "S8",
        _ => return None,
    })
}

/// The longest line [`encode_line`] writes: `T`, 8 identifier digits, the
/// length, 16 data digits and the CR.
pub const MAX_LINE: usize = 27;

/// Writes the line that sends `frame`, CR included, into `out` without
/// allocating (the control loop sends through this); returns its length.
pub fn encode_line(frame: &CanFrame, out: &mut [u8; MAX_LINE]) -> usize {
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    let (kind, digits) = if frame.is_extended() {
        (b'T', 8)
    } else {
        (b't', 3)
    };
    out[0] = kind;
    for i in 0..digits {
        out[1 + i] = HEX[((frame.id() >> (4 * (digits - 1 - i))) & 0xF) as usize];
    }
    let mut n = 1 + digits;
    out[n] = b'0' + frame.data().len() as u8;
    n += 1;
    for &b in frame.data() {
        out[n] = HEX[(b >> 4) as usize];
        out[n + 1] = HEX[(b & 0xF) as usize];
        n += 2;
    }
    out[n] = b'\r';
    n + 1
}

/// The line (without its CR) that sends `frame`.
pub fn encode_frame(frame: &CanFrame) -> String {
    let mut line = [0u8; MAX_LINE];
    let n = encode_line(frame, &mut line);
    String::from_utf8_lossy(&line[..n - 1]).into_owned()
}

/// One line from an adapter.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SlcanLine {
    /// A frame received from the bus.
    Frame(CanFrame),
    /// CR alone: the last command was done.
    Ok,
    /// BEL: the last command was refused.
    Refused,
    /// `z` or `Z`: a transmitted frame was acknowledged.
    Sent,
    /// Anything else (a version, serial number or status reply).
    Other(String),
}

/// A frame line (`t`/`T`) that does not read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("slcan line {line:?}: {fault}")]
pub struct SlcanLineError {
    /// The line, without its terminator.
    pub line: String,
    /// What is wrong with it.
    pub fault: LineFault,
}

/// What is wrong with a frame line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LineFault {
    /// Fewer characters than the identifier and length need.
    #[error("too short for a frame")]
    TooShort,
    /// The identifier's digits are not hex.
    #[error("identifier is not hex")]
    IdentifierNotHex,
    /// The length digit is not 0-8.
    #[error("length is not 0-8")]
    Length,
    /// The data digits are not twice the length (or that and a 4-digit
    /// timestamp).
    #[error("{announced} data bytes announced, {digits} hex digits follow")]
    DataLength {
        /// Bytes the length digit says.
        announced: usize,
        /// Hex digits after it.
        digits: usize,
    },
    /// The data digits are not hex.
    #[error("data is not hex")]
    DataNotHex,
    /// An identifier beyond 11 (`t`) or 29 (`T`) bits.
    #[error("identifier out of range")]
    IdentifierRange,
}

/// Parses one line (without its terminator); `Err` names what is wrong.
pub fn parse_line(line: &str) -> Result<SlcanLine, SlcanLineError> {
    let bad = |fault| SlcanLineError {
        line: line.to_string(),
        fault,
    };
    let Some(kind) = line.chars().next() else {
        return Ok(SlcanLine::Ok);
    };
    let id_digits = match kind {
        't' => 3,
        'T' => 8,
        'z' | 'Z' if line.len() == 1 => return Ok(SlcanLine::Sent),
        _ => return Ok(SlcanLine::Other(line.to_string())),
    };
    if !line.is_ascii() || line.len() < 1 + id_digits + 1 {
        return Err(bad(LineFault::TooShort));
    }
    let id = u32::from_str_radix(&line[1..1 + id_digits], 16)
        .map_err(|_| bad(LineFault::IdentifierNotHex))?;
    let len = line[1 + id_digits..2 + id_digits]
        .parse::<usize>()
        .ok()
        .filter(|l| *l <= 8)
        .ok_or_else(|| bad(LineFault::Length))?;
    let data = &line[2 + id_digits..];
    // Some adapters append a 4-digit timestamp (`Z1`): accept and ignore it.
    if data.len() != 2 * len && data.len() != 2 * len + 4 {
        return Err(bad(LineFault::DataLength {
            announced: len,
            digits: data.len(),
        }));
    }
    let mut bytes = [0u8; 8];
    for (i, b) in bytes.iter_mut().enumerate().take(len) {
        *b = u8::from_str_radix(&data[2 * i..2 * i + 2], 16)
            .map_err(|_| bad(LineFault::DataNotHex))?;
    }
    CanFrame::new(id, id_digits == 8, &bytes[..len])
        .map(SlcanLine::Frame)
        .ok_or_else(|| bad(LineFault::IdentifierRange))
}

/// A CAN bus behind an slcan adapter.
pub struct SlcanLink {
    link: Box<dyn ByteLink>,
    name: String,
    pending: Vec<u8>,
    /// Commands answered so far (for a command's reply among frames).
    lines: std::collections::VecDeque<SlcanLine>,
}

impl SlcanLink {
    /// Opens the channel at `bitrate` on the adapter behind `link`: closes
    /// it first (it may be open from an earlier run), sets the bitrate,
    /// opens. Each step that the adapter refuses is an error naming the
    /// port and the command.
    pub fn open(link: Box<dyn ByteLink>, bitrate: u32) -> Result<Self, DeviceError> {
        let name = link.name().to_string();
        let command = bitrate_command(bitrate).ok_or_else(|| {
            DeviceError::new(
                ErrorKind::Config,
                format!("{name}: slcan has no bitrate {bitrate} bit/s (10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k or 1M)"),
            )
        })?;
        let mut s = Self {
            link,
            name,
            pending: Vec::with_capacity(64),
            lines: Default::default(),
        };
        s.link.discard_input()?;
        // A closed channel refuses C: either answer is fine here.
        s.command("C", true)?;
        s.command(command, false)?;
        s.command("O", false)?;
        Ok(s)
    }

    fn write_line(&mut self, line: &str) -> Result<(), DeviceError> {
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\r');
        self.link.write_all(&bytes)
    }

    /// Sends a command and waits for its CR (or BEL), keeping frames that
    /// arrive meanwhile.
    fn command(&mut self, command: &str, refusal_ok: bool) -> Result<(), DeviceError> {
        self.write_line(command)?;
        let deadline = Instant::now() + Duration::from_millis(500);
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(DeviceError::new(
                    ErrorKind::Timeout,
                    format!(
                        "{}: the slcan adapter did not answer {command:?} within 500 ms (is it an slcan adapter, at this port?)",
                        self.name
                    ),
                ));
            }
            match self.next_line(deadline - now)? {
                Some(SlcanLine::Ok) => return Ok(()),
                Some(SlcanLine::Refused) if refusal_ok => return Ok(()),
                Some(SlcanLine::Refused) => {
                    return Err(DeviceError::new(
                        ErrorKind::Config,
                        format!("{}: the slcan adapter refused {command:?}", self.name),
                    ));
                }
                Some(frame @ SlcanLine::Frame(_)) => self.lines.push_back(frame),
                Some(_) | None => {}
            }
        }
    }

    /// The next complete line, waiting at most `timeout`.
    fn next_line(&mut self, timeout: Duration) -> Result<Option<SlcanLine>, DeviceError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(end) = self.pending.iter().position(|&b| b == b'\r' || b == 0x07) {
                let terminator = self.pending[end];
                let line: Vec<u8> = self.pending.drain(..=end).collect();
                if terminator == 0x07 {
                    return Ok(Some(SlcanLine::Refused));
                }
                let text = String::from_utf8_lossy(&line[..line.len() - 1]).into_owned();
                return match parse_line(&text) {
                    Ok(l) => Ok(Some(l)),
                    Err(why) => Err(DeviceError::new(
                        ErrorKind::BadFrame,
                        format!("{}: {why}", self.name),
                    )),
                };
            }
            if self.pending.len() > 256 {
                let garbage = self.pending.len();
                self.pending.clear();
                return Err(DeviceError::new(
                    ErrorKind::BadFrame,
                    format!(
                        "{}: {garbage} bytes without a line end: not slcan",
                        self.name
                    ),
                ));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let mut chunk = [0u8; 128];
            let n = self.link.read(&mut chunk, deadline - now)?;
            self.pending.extend_from_slice(&chunk[..n]);
        }
    }
}

impl CanTransport for SlcanLink {
    fn name(&self) -> &str {
        &self.name
    }

    /// Closes the channel (`C`).
    fn close(&mut self) -> Result<(), DeviceError> {
        self.command("C", true)
    }

    /// Another handle on the adapter's port; it reads lines of its own, so
    /// one handle should receive while the other sends.
    fn try_clone(&self) -> Result<Box<dyn CanTransport>, DeviceError> {
        Ok(Box::new(SlcanLink {
            link: self.link.try_clone()?,
            name: self.name.clone(),
            pending: Vec::with_capacity(64),
            lines: Default::default(),
        }))
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), DeviceError> {
        let mut line = [0u8; MAX_LINE];
        let n = encode_line(frame, &mut line);
        self.link.write_all(&line[..n])
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, DeviceError> {
        if let Some(SlcanLine::Frame(f)) = self.lines.pop_front() {
            return Ok(Some(f));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            match self.next_line(deadline.saturating_duration_since(now))? {
                Some(SlcanLine::Frame(f)) => return Ok(Some(f)),
                Some(SlcanLine::Refused) => {
                    return Err(DeviceError::new(
                        ErrorKind::BadFrame,
                        format!(
                            "{}: the slcan adapter refused a frame (bus-off, or its buffer full)",
                            self.name
                        ),
                    ));
                }
                Some(_) => {}
                None => return Ok(None),
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::serial::{SerialLink, pty_pair};

    #[test]
    fn frames_are_the_lawicel_lines() {
        let ext = CanFrame::new(0x2903, true, &[0x00, 0x4B, 0, 0, 0, 0, 0x21, 0]).unwrap();
        assert_eq!(encode_frame(&ext), "T000029038004B000000002100");
        let std = CanFrame::new(0x068, false, &[0xFF; 8]).unwrap();
        assert_eq!(encode_frame(&std), "t0688FFFFFFFFFFFFFFFF");
        for f in [ext, std, CanFrame::new(0x7FF, false, &[]).unwrap()] {
            assert_eq!(parse_line(&encode_frame(&f)), Ok(SlcanLine::Frame(f)));
        }
        assert_eq!(
            parse_line("t12321122ABCD"),
            Ok(SlcanLine::Frame(
                CanFrame::new(0x123, false, &[0x11, 0x22]).unwrap()
            )),
            "with a timestamp"
        );
        assert_eq!(parse_line("z"), Ok(SlcanLine::Sent));
        assert_eq!(parse_line("V1013"), Ok(SlcanLine::Other("V1013".into())));
        for (bad, fault) in [
            ("t12", LineFault::TooShort),
            ("t1239", LineFault::Length),
            (
                "t1232AA",
                LineFault::DataLength {
                    announced: 2,
                    digits: 2,
                },
            ),
            ("T1FFFFFFFF0", LineFault::Length),
            ("T3FFFFFFF0", LineFault::IdentifierRange),
            ("tXYZ0", LineFault::IdentifierNotHex),
            ("t1231GG", LineFault::DataNotHex),
        ] {
            assert_eq!(
                parse_line(bad),
                Err(SlcanLineError {
                    line: bad.into(),
                    fault
                }),
                "{bad}"
            );
        }
    }

    /// A minimal adapter on a pseudo-terminal: answers CR to commands,
    /// `z` to frames, and sends one frame after `O`.
    #[test]
    fn opens_sends_and_receives_through_an_adapter_on_a_pseudo_terminal() {
        let (mut master, keep) = pty_pair().unwrap();
        let path = master.slave_path().to_string();
        // The adapter keeps its side open until the client is done: a
        // master closed while the client's write drains makes `tcdrain`
        // fail with EIO, which CI once hit.
        let (client_done, wait_for_client) = std::sync::mpsc::channel::<()>();
        let adapter = std::thread::spawn(move || {
            let mut seen = Vec::new();
            let mut line = Vec::new();
            let mut buf = [0u8; 64];
            let until = Instant::now() + Duration::from_secs(3);
            while Instant::now() < until && !seen.iter().any(|l: &String| l.starts_with('t')) {
                let n = master
                    .read(&mut buf, Duration::from_millis(10))
                    .unwrap_or(0);
                for &b in &buf[..n] {
                    if b != b'\r' {
                        line.push(b);
                        continue;
                    }
                    let text = String::from_utf8_lossy(&line).into_owned();
                    line.clear();
                    match text.as_str() {
                        "C" => master.write_all(b"\x07").unwrap(), // closed already
                        "S8" => master.write_all(b"\r").unwrap(),
                        "O" => master.write_all(b"\rT0000290380000000000000000\r").unwrap(),
                        t if t.starts_with('t') => master.write_all(b"z\r").unwrap(),
                        _ => master.write_all(b"\x07").unwrap(),
                    }
                    seen.push(text);
                }
            }
            let _ = wait_for_client.recv_timeout(Duration::from_secs(3));
            drop(keep);
            seen
        });
        let link = SerialLink::open(&path, 115_200).unwrap();
        let mut bus = SlcanLink::open(Box::new(link), 1_000_000).expect("open");
        let got = bus.recv(Duration::from_secs(1)).unwrap().expect("a frame");
        assert_eq!(got.id(), 0x2903);
        bus.send(&CanFrame::new(0x001, false, &[0xFF; 8]).unwrap())
            .unwrap();
        client_done.send(()).unwrap();
        let seen = adapter.join().unwrap();
        assert_eq!(seen, ["C", "S8", "O", "t0018FFFFFFFFFFFFFFFF"]);
    }

    #[test]
    fn a_bitrate_slcan_lacks_is_named() {
        let (master, _keep) = pty_pair().unwrap();
        let link = SerialLink::open(master.slave_path(), 115_200).unwrap();
        let e = SlcanLink::open(Box::new(link), 1_234).err().unwrap();
        assert!(e.message.contains("1234"), "{e}");
    }
}
