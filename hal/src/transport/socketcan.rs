//! The socketcan transport: a CAN interface of the Linux kernel (`can0`),
//! one raw socket per driver.
//!
//! The socket is non-blocking: a send that finds the transmit queue full
//! fails at once (ENOBUFS, the cue to raise `txqueuelen`), as
//! [`CanTransport::send`] promises. Error frames for bus-off, controller
//! problems and restarts are subscribed to; bus-off becomes an error of
//! `recv` (and the kernel's ENETDOWN one of `send`), the others are counted.
//! Clones share the socket, so a frame sent on one is not received by the
//! other (socketcan does not echo a socket's own frames to it).

use crate::transport::can::CanFrame;
use crate::transport::can_bus::CanTransport;
use exohal_core::{DeviceError, ErrorKind};
use socketcan::{EmbeddedFrame, ExtendedId, Socket, SocketOptions, StandardId};
use std::io;
use std::sync::Arc;
use std::time::Duration;

/// A CAN interface of the kernel.
pub struct SocketCan {
    socket: Arc<socketcan::CanSocket>,
    name: String,
    /// Error frames other than bus-off seen so far.
    pub controller_errors: u64,
}

/// What an error frame of the kernel says, by its class bits
/// (`linux/can/error.h`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorFrameClass {
    /// The controller went bus-off.
    BusOff,
    /// The controller restarted after bus-off (restart-ms, or by hand).
    Restarted,
    /// Anything else: error counters, lost arbitration, protocol errors.
    Other,
}

/// The class of an error frame's identifier bits.
pub fn classify_error_frame(error_bits: u32) -> ErrorFrameClass {
    if error_bits & libc::CAN_ERR_BUSOFF != 0 {
        ErrorFrameClass::BusOff
    } else if error_bits & libc::CAN_ERR_RESTARTED != 0 {
        ErrorFrameClass::Restarted
    } else {
        ErrorFrameClass::Other
    }
}

impl SocketCan {
    /// Opens a raw socket on `interface` (`can0`, `vcan0`).
    pub fn open(interface: &str) -> Result<Self, DeviceError> {
        let socket =
            socketcan::CanSocket::open(interface).map_err(|e| open_error(interface, &e))?;
        let setup = |r: io::Result<()>, what: &str| {
            r.map_err(|e| DeviceError::new(ErrorKind::Other, format!("{interface}: {what}: {e}")))
        };
        setup(socket.set_nonblocking(true), "non-blocking mode")?;
        setup(
            socket.set_error_filter(
                libc::CAN_ERR_BUSOFF
                    | libc::CAN_ERR_RESTARTED
                    | libc::CAN_ERR_CRTL
                    | libc::CAN_ERR_TX_TIMEOUT,
            ),
            "error filter",
        )?;
        Ok(Self {
            socket: Arc::new(socket),
            name: interface.to_string(),
            controller_errors: 0,
        })
    }
}

fn open_error(interface: &str, e: &io::Error) -> DeviceError {
    let (kind, hint) = match e.raw_os_error() {
        Some(libc::ENODEV) => (
            ErrorKind::Disconnected,
            " (no such CAN interface: `ip -details link show type can` lists them; see docs/hardware.md)",
        ),
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => (
            ErrorKind::Unsupported,
            " (this kernel has no SocketCAN: load can and can_raw, or use an slcan adapter with bus = \"slcan:/dev/ttyACM0\")",
        ),
        Some(libc::EPERM) | Some(libc::EACCES) => (ErrorKind::Config, ""),
        _ if e.kind() == io::ErrorKind::NotFound => (
            ErrorKind::Disconnected,
            " (no such CAN interface: `ip -details link show type can` lists them)",
        ),
        _ => (ErrorKind::Other, ""),
    };
    DeviceError::new(kind, format!("{interface}: cannot open: {e}{hint}"))
}

fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    if frame.is_extended() {
        socketcan::CanFrame::new(ExtendedId::new(frame.id())?, frame.data())
    } else {
        socketcan::CanFrame::new(StandardId::new(frame.id() as u16)?, frame.data())
    }
}

fn from_socketcan(frame: &socketcan::CanDataFrame) -> Option<CanFrame> {
    let (id, extended) = match frame.id() {
        socketcan::Id::Standard(id) => (id.as_raw() as u32, false),
        socketcan::Id::Extended(id) => (id.as_raw(), true),
    };
    CanFrame::new(id, extended, frame.data())
}

impl CanTransport for SocketCan {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), DeviceError> {
        let raw = to_socketcan(frame).ok_or_else(|| {
            DeviceError::new(
                ErrorKind::BadFrame,
                format!("{}: cannot send {frame:?}", self.name),
            )
        })?;
        self.socket.write_frame(&raw).map_err(|e| {
            let (kind, what) = match e.raw_os_error() {
                Some(libc::ENOBUFS) | Some(libc::EAGAIN) => (
                    ErrorKind::Busy,
                    "the transmit queue is full (nobody acknowledges on the bus, or txqueuelen is too small: see docs/hardware.md)",
                ),
                Some(libc::ENETDOWN) => (
                    ErrorKind::Disconnected,
                    "the interface is down or bus-off (restart-ms brings it back: see docs/hardware.md)",
                ),
                _ => (ErrorKind::Other, "send failed"),
            };
            DeviceError::new(kind, format!("{}: {what}: {e}", self.name))
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, DeviceError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.socket.read_frame_timeout(left) {
                Ok(socketcan::CanFrame::Data(f)) => {
                    if let Some(frame) = from_socketcan(&f) {
                        return Ok(Some(frame));
                    }
                }
                Ok(socketcan::CanFrame::Remote(_)) => {}
                Ok(socketcan::CanFrame::Error(e)) => match classify_error_frame(e.error_bits()) {
                    ErrorFrameClass::BusOff => {
                        return Err(DeviceError::new(
                            ErrorKind::Disconnected,
                            format!(
                                "{}: bus-off: the controller stopped after too many errors (check wiring and termination; restart-ms restarts it)",
                                self.name
                            ),
                        ));
                    }
                    ErrorFrameClass::Restarted | ErrorFrameClass::Other => {
                        self.controller_errors += 1
                    }
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    return Err(DeviceError::new(
                        ErrorKind::Disconnected,
                        format!("{}: receive: {e}", self.name),
                    ));
                }
            }
            if std::time::Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn try_clone(&self) -> Result<Box<dyn CanTransport>, DeviceError> {
        Ok(Box::new(SocketCan {
            socket: self.socket.clone(),
            name: self.name.clone(),
            controller_errors: 0,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_frames_are_classified_by_their_class_bits() {
        assert_eq!(
            classify_error_frame(libc::CAN_ERR_BUSOFF | libc::CAN_ERR_CRTL),
            ErrorFrameClass::BusOff
        );
        assert_eq!(
            classify_error_frame(libc::CAN_ERR_RESTARTED),
            ErrorFrameClass::Restarted
        );
        assert_eq!(
            classify_error_frame(libc::CAN_ERR_CRTL),
            ErrorFrameClass::Other
        );
    }

    #[test]
    fn frames_convert_both_ways() {
        for f in [
            CanFrame::new(0x2903, true, &[0, 0x4B, 0, 0, 0, 0, 0x21, 0]).unwrap(),
            CanFrame::new(0x7FF, false, &[]).unwrap(),
            CanFrame::new(0x1FFF_FFFF, true, &[1, 2, 3]).unwrap(),
        ] {
            let raw = to_socketcan(&f).unwrap();
            let socketcan::CanFrame::Data(data) = raw else {
                panic!("{raw:?} is not a data frame")
            };
            assert_eq!(from_socketcan(&data), Some(f));
        }
    }

    /// Needs a CAN interface: `EXOHAL_CAN_INTERFACE` names one (a `vcan0`
    /// made with `ip link add dev vcan0 type vcan && ip link set up vcan0`
    /// will do); without it, or where this kernel has no SocketCAN, the test
    /// says it was skipped and why, unless `EXOHAL_REQUIRE_CAN=1` makes that
    /// a failure.
    #[test]
    fn two_sockets_on_an_interface_carry_a_frame() {
        let interface = std::env::var("EXOHAL_CAN_INTERFACE").unwrap_or_else(|_| "vcan0".into());
        let mut a = match SocketCan::open(&interface) {
            Ok(s) => s,
            Err(e) if std::env::var("EXOHAL_REQUIRE_CAN").as_deref() != Ok("1") => {
                eprintln!("SKIPPED two_sockets_on_an_interface_carry_a_frame: {e}");
                return;
            }
            Err(e) => panic!("EXOHAL_REQUIRE_CAN=1 but {e}"),
        };
        let mut b = SocketCan::open(&interface).expect("a second socket");
        let f = CanFrame::new(0x2901, true, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        a.send(&f).unwrap();
        assert_eq!(b.recv(Duration::from_secs(1)).unwrap(), Some(f));
        assert_eq!(
            a.recv(Duration::from_millis(20)).unwrap(),
            None,
            "no echo of its own frame"
        );
    }
}
