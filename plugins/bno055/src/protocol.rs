//! The BNO055's UART framing (datasheet §4.7), without I/O.
//!
//! * Write: `AA 00 reg len data…`; the sensor answers `EE status`.
//! * Read: `AA 01 reg len`; the sensor answers `BB len data…`, or
//!   `EE status` when it could not.
//!
//! [`parse_reply`] finds the reply to one request in whatever bytes came
//! back: it skips garbage before the reply (line noise, the tail of an
//! earlier reply), rejects a `BB` whose length is not the one asked for and
//! an `EE` whose status is not one the sensor sends, and says how much it
//! skipped, so that a driver resynchronises without guessing.

use crate::registers::{MAX_TRANSFER, Status};

/// First byte of every request.
pub const REQUEST_START: u8 = 0xAA;
/// Second byte of a write request.
pub const WRITE: u8 = 0x00;
/// Second byte of a read request.
pub const READ: u8 = 0x01;
/// First byte of a read reply carrying data.
pub const READ_REPLY: u8 = 0xBB;
/// First byte of a status reply.
pub const STATUS_REPLY: u8 = 0xEE;

/// A read request for `len` bytes (1-128) from `register`.
pub fn read_request(register: u8, len: u8) -> [u8; 4] {
    [REQUEST_START, READ, register, len]
}

/// A write request, at most 4 + 128 bytes, held inline.
#[derive(Clone, Copy, Debug)]
pub struct WriteRequest {
    bytes: [u8; 4 + MAX_TRANSFER],
    len: usize,
}

impl WriteRequest {
    /// A write of `data` (1-128 bytes; longer is cut at 128) from `register`.
    pub fn new(register: u8, data: &[u8]) -> WriteRequest {
        let n = data.len().min(MAX_TRANSFER);
        let mut bytes = [0u8; 4 + MAX_TRANSFER];
        bytes[..4].copy_from_slice(&[REQUEST_START, WRITE, register, n as u8]);
        bytes[4..4 + n].copy_from_slice(&data[..n]);
        WriteRequest { bytes, len: 4 + n }
    }

    /// The bytes on the wire.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

/// What reply a request expects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Expect {
    /// `BB len data` with this many data bytes, or `EE` and an error status.
    Read(u8),
    /// `EE` and a status.
    Write,
}

/// A reply the parser found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply<'a> {
    /// The data of a read.
    Data(&'a [u8]),
    /// A status: WRITE_SUCCESS after a write, or why the request failed.
    Status(Status),
}

/// The outcome of parsing the bytes received so far.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parsed<'a> {
    /// No complete reply yet; `garbage` leading bytes are known not to be
    /// one.
    Incomplete {
        /// Leading bytes that are not a reply.
        garbage: usize,
    },
    /// A reply, after `garbage` bytes that were not one; it ends at
    /// `consumed`.
    Reply {
        /// The reply.
        reply: Reply<'a>,
        /// Bytes skipped before it.
        garbage: usize,
        /// Index just past the reply.
        consumed: usize,
    },
}

/// Whether `byte` is a status the sensor sends after `expect`.
fn plausible_status(byte: u8, expect: Expect) -> bool {
    match expect {
        // After a read, WRITE_SUCCESS would be nonsense.
        Expect::Read(_) => (0x02..=0x0A).contains(&byte),
        Expect::Write => (0x01..=0x0A).contains(&byte),
    }
}

/// Finds the reply to a request that expects `expect` in `received`.
pub fn parse_reply(received: &[u8], expect: Expect) -> Parsed<'_> {
    let mut i = 0;
    while i < received.len() {
        match received[i] {
            STATUS_REPLY => match received.get(i + 1) {
                None => return Parsed::Incomplete { garbage: i },
                Some(&code) if plausible_status(code, expect) => {
                    return Parsed::Reply {
                        reply: Reply::Status(Status::from_byte(code)),
                        garbage: i,
                        consumed: i + 2,
                    };
                }
                Some(_) => i += 1,
            },
            READ_REPLY => match (expect, received.get(i + 1)) {
                (Expect::Read(_), None) => return Parsed::Incomplete { garbage: i },
                (Expect::Read(len), Some(&n)) if n == len && len > 0 => {
                    let end = i + 2 + len as usize;
                    if received.len() < end {
                        return Parsed::Incomplete { garbage: i };
                    }
                    return Parsed::Reply {
                        reply: Reply::Data(&received[i + 2..end]),
                        garbage: i,
                        consumed: end,
                    };
                }
                _ => i += 1,
            },
            _ => i += 1,
        }
    }
    Parsed::Incomplete { garbage: i }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_the_datasheet_bytes() {
        assert_eq!(read_request(0x00, 1), [0xAA, 0x01, 0x00, 0x01]);
        assert_eq!(
            WriteRequest::new(0x3D, &[0x0C]).as_bytes(),
            &[0xAA, 0x00, 0x3D, 0x01, 0x0C]
        );
        assert_eq!(WriteRequest::new(0x55, &[0u8; 200]).as_bytes().len(), 132);
    }

    #[test]
    fn a_read_reply_is_found_after_garbage() {
        let bytes = [0x13, 0xBB, 0x07, 0xEE, 0xBB, 0x02, 0xA0, 0xFB, 0x99];
        assert_eq!(
            parse_reply(&bytes, Expect::Read(2)),
            Parsed::Reply {
                reply: Reply::Data(&[0xA0, 0xFB]),
                garbage: 4,
                consumed: 8
            },
            "BB with the wrong length and EE with no plausible status are skipped"
        );
    }

    #[test]
    fn statuses_and_partial_replies() {
        assert_eq!(
            parse_reply(&[0xEE, 0x07], Expect::Read(8)),
            Parsed::Reply {
                reply: Reply::Status(Status::BusOverRun),
                garbage: 0,
                consumed: 2
            }
        );
        assert_eq!(
            parse_reply(&[0xEE, 0x01], Expect::Write),
            Parsed::Reply {
                reply: Reply::Status(Status::WriteSuccess),
                garbage: 0,
                consumed: 2
            }
        );
        assert_eq!(
            parse_reply(&[0xEE, 0x01], Expect::Read(1)),
            Parsed::Incomplete { garbage: 2 },
            "WRITE_SUCCESS cannot answer a read"
        );
        assert_eq!(
            parse_reply(&[0x00, 0xBB, 0x04, 1, 2], Expect::Read(4)),
            Parsed::Incomplete { garbage: 1 }
        );
        assert_eq!(
            parse_reply(&[], Expect::Write),
            Parsed::Incomplete { garbage: 0 }
        );
    }
}
