//! The serial transport: byte links to devices on UARTs.
//!
//! A driver talks to its device through [`ByteLink`], which the OS transport
//! ([`SerialLink`], a real port opened with `serialport`) implements, and so
//! does the master side of a pseudo-terminal pair ([`pty_pair`]) that
//! emulators and tests serve devices on. Every error names the port.

use exohal_core::{DeviceError, ErrorKind};
use serialport::{ClearBuffer, SerialPort, TTYPort};
use std::io::{self, Read, Write};
use std::time::Duration;

/// A byte stream to one device, with timeouts.
pub trait ByteLink: Send {
    /// The port's name (`/dev/ttyUSB0`), for messages.
    fn name(&self) -> &str;
    /// Writes every byte of `bytes`, then waits until they are handed to the
    /// OS driver.
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), DeviceError>;
    /// Reads what arrives into `buffer`, waiting at most `timeout` for the
    /// first byte; `Ok(0)` means nothing came in time.
    fn read(&mut self, buffer: &mut [u8], timeout: Duration) -> Result<usize, DeviceError>;
    /// Drops every byte received and not yet read.
    fn discard_input(&mut self) -> Result<(), DeviceError>;
    /// Another handle on the same port, so that one thread may read while
    /// another writes. Links that cannot be shared say so.
    fn try_clone(&self) -> Result<Box<dyn ByteLink>, DeviceError> {
        Err(DeviceError::new(
            ErrorKind::Unsupported,
            format!(
                "{}: this link cannot be shared between threads",
                self.name()
            ),
        ))
    }
}

/// A serial port of the OS (a USB adapter, an on-board UART, or the slave
/// side of a pseudo-terminal), 8N1 without flow control.
pub struct SerialLink {
    port: TTYPort,
    name: String,
}

impl std::fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialLink")
            .field("name", &self.name)
            .finish()
    }
}

impl SerialLink {
    /// Opens `path` at `baud`, 8N1, exclusively.
    pub fn open(path: &str, baud: u32) -> Result<Self, DeviceError> {
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(100))
            .open_native()
            .map_err(|e| open_error(path, &e))?;
        Ok(Self {
            port,
            name: path.to_string(),
        })
    }

    fn error(&self, what: &str, e: &io::Error) -> DeviceError {
        io_error(&self.name, what, e)
    }
}

fn open_error(path: &str, e: &serialport::Error) -> DeviceError {
    let kind = match e.kind() {
        serialport::ErrorKind::NoDevice => ErrorKind::Disconnected,
        serialport::ErrorKind::InvalidInput => ErrorKind::Config,
        serialport::ErrorKind::Io(io::ErrorKind::NotFound) => ErrorKind::Disconnected,
        serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied) => ErrorKind::Config,
        _ => ErrorKind::Other,
    };
    let hint = match e.kind() {
        serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied) => {
            " (is the user in the port's group, usually dialout? see docs/hardware.md)"
        }
        serialport::ErrorKind::NoDevice | serialport::ErrorKind::Io(io::ErrorKind::NotFound) => {
            " (is the adapter plugged in? `ls /dev/serial/by-id/` lists them)"
        }
        _ => "",
    };
    DeviceError::new(kind, format!("{path}: cannot open: {e}{hint}"))
}

fn io_error(name: &str, what: &str, e: &io::Error) -> DeviceError {
    let kind = match e.kind() {
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => {
            ErrorKind::Timeout
        }
        // A pseudo-terminal whose other side closed reads EIO; a USB adapter
        // that was unplugged reads EIO or ENXIO, or reports a hang-up.
        _ => ErrorKind::Disconnected,
    };
    DeviceError::new(kind, format!("{name}: {what}: {e}"))
}

impl ByteLink for SerialLink {
    fn name(&self) -> &str {
        &self.name
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), DeviceError> {
        self.port
            .write_all(bytes)
            .and_then(|()| self.port.flush())
            .map_err(|e| self.error("write", &e))
    }

    fn read(&mut self, buffer: &mut [u8], timeout: Duration) -> Result<usize, DeviceError> {
        if buffer.is_empty() {
            return Ok(0);
        }
        self.port
            .set_timeout(timeout.max(Duration::from_micros(1)))
            .map_err(|e| DeviceError::new(ErrorKind::Other, format!("{}: {e}", self.name)))?;
        match self.port.read(buffer) {
            Ok(0) => Err(DeviceError::new(
                ErrorKind::Disconnected,
                format!("{}: read: end of stream", self.name),
            )),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(self.error("read", &e)),
        }
    }

    fn discard_input(&mut self) -> Result<(), DeviceError> {
        self.port
            .clear(ClearBuffer::Input)
            .map_err(|e| DeviceError::new(ErrorKind::Disconnected, format!("{}: {e}", self.name)))
    }

    fn try_clone(&self) -> Result<Box<dyn ByteLink>, DeviceError> {
        let port = self.port.try_clone_native().map_err(|e| {
            DeviceError::new(ErrorKind::Other, format!("{}: clone: {e}", self.name))
        })?;
        Ok(Box::new(SerialLink {
            port,
            name: self.name.clone(),
        }))
    }
}

/// The master side of a pseudo-terminal: what an emulator serves a device
/// on. Whatever opens the slave path talks to it as to a serial port.
pub struct PtyMaster {
    port: TTYPort,
    slave_path: String,
}

impl PtyMaster {
    /// The path clients open (`/dev/pts/N`).
    pub fn slave_path(&self) -> &str {
        &self.slave_path
    }

    /// Reads what the client sent, waiting at most `timeout`; `Ok(0)` when
    /// nothing came. An error means the pseudo-terminal is gone.
    pub fn read(&mut self, buffer: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.port
            .set_timeout(timeout.max(Duration::from_micros(1)))
            .map_err(io::Error::other)?;
        match self.port.read(buffer) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// Sends `bytes` to the client.
    pub fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)?;
        self.port.flush()
    }
}

/// A new pseudo-terminal pair: the master, and the slave held open so that
/// clients may come and go without the master seeing a hang-up. Both sides
/// are raw (no echo, no line editing).
pub fn pty_pair() -> io::Result<(PtyMaster, PtyKeepAlive)> {
    // The slave comes without TIOCEXCL or a lock, so clients may open it
    // (exclusively, as `SerialLink` does) while this handle keeps it alive.
    let (master, slave) = TTYPort::pair().map_err(io::Error::other)?;
    let slave_path = slave
        .name()
        .ok_or_else(|| io::Error::other("pseudo-terminal without a name"))?;
    Ok((
        PtyMaster {
            port: master,
            slave_path,
        },
        PtyKeepAlive { _slave: slave },
    ))
}

/// The emulator's own handle on the slave side of a pseudo-terminal; while
/// it lives, a client closing its handle is not a hang-up for the master.
/// Dropping it (with every client handle) hangs the line up.
pub struct PtyKeepAlive {
    _slave: TTYPort,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pseudo_terminal_carries_bytes_both_ways() {
        let (mut master, _keep) = pty_pair().expect("pty");
        let mut link = SerialLink::open(master.slave_path(), 115_200).expect("open slave");
        link.write_all(&[0xAA, 0x01, 0x00, 0x01]).expect("write");
        let mut got = [0u8; 8];
        let n = master.read(&mut got, Duration::from_secs(1)).expect("read");
        assert_eq!(&got[..n], &[0xAA, 0x01, 0x00, 0x01]);
        master.write_all(&[0xBB, 0x01, 0xA0]).expect("reply");
        let mut reply = [0u8; 8];
        let mut n = 0;
        while n < 3 {
            let k = link
                .read(&mut reply[n..], Duration::from_secs(1))
                .expect("read reply");
            assert!(k > 0, "reply timed out");
            n += k;
        }
        assert_eq!(&reply[..3], &[0xBB, 0x01, 0xA0]);
        assert_eq!(
            link.read(&mut reply, Duration::from_millis(20))
                .expect("idle"),
            0,
            "no more bytes: a timeout"
        );
    }

    #[test]
    fn opening_a_missing_port_names_it() {
        let e = SerialLink::open("/dev/exohal-no-such-port", 115_200).unwrap_err();
        assert!(e.message.contains("/dev/exohal-no-such-port"), "{e}");
        assert!(!e.retryable());
    }
}
