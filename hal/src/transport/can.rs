//! CAN frames and the `candump -L` log format.
//!
//! The frame is plain data (classic CAN: an 11-bit standard or 29-bit
//! extended identifier and up to 8 data bytes). [`parse_candump_line`] reads
//! one line of `candump -L` (`(1700000000.123456) can0 2903#004B000000002100`,
//! optionally followed by the direction, `R` or `T`, as python-can writes it)
//! and [`format_candump`] writes the `ID#DATA` part the same way `cansend`
//! takes it: three hex digits for a standard identifier, eight for an
//! extended one.

use std::fmt;

/// The largest standard identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// The largest extended identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// One classic CAN data frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame with identifier `id` (29-bit when `extended`) and `data` (at
    /// most 8 bytes); `None` if either is out of range.
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Option<CanFrame> {
        let max = if extended {
            MAX_EXTENDED_ID
        } else {
            MAX_STANDARD_ID
        };
        if id > max || data.len() > 8 {
            return None;
        }
        let mut bytes = [0u8; 8];
        bytes[..data.len()].copy_from_slice(data);
        Some(CanFrame {
            id,
            extended,
            len: data.len() as u8,
            data: bytes,
        })
    }

    /// The identifier.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Whether the identifier is 29-bit.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&format_candump(self))
    }
}

/// `ID#DATA` as `candump -L` prints it and `cansend` takes it.
pub fn format_candump(frame: &CanFrame) -> String {
    let mut s = if frame.extended {
        format!("{:08X}#", frame.id)
    } else {
        format!("{:03X}#", frame.id)
    };
    for b in frame.data() {
        s.push_str(&format!("{b:02X}"));
    }
    s
}

/// One line of a `candump -L` log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CandumpLine<'a> {
    /// The timestamp in parentheses, s.
    pub timestamp_s: f64,
    /// The interface (`can0`).
    pub interface: &'a str,
    /// The frame.
    pub frame: CanFrame,
}

/// Why a line is not a frame this reader understands.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CandumpError {
    /// Not `(timestamp) interface ID#DATA`.
    #[error("expected `(timestamp) interface ID#DATA`, got {0:?}")]
    Shape(String),
    /// The timestamp is not a number.
    #[error("timestamp {0:?} is not a number of seconds")]
    Timestamp(String),
    /// The identifier is not 3 (standard) or 8 (extended) hex digits in range.
    #[error("identifier {0:?} is not 3 hex digits (standard) or 8 (extended) in range")]
    Identifier(String),
    /// The data is not up to 8 bytes of hex.
    #[error("data {0:?} is not up to 8 bytes of hex digits")]
    Data(String),
    /// A remote, CAN FD or error frame, which classic data-frame readers
    /// do not take.
    #[error("{0} frames are not supported: {1:?}")]
    Unsupported(&'static str, String),
}

/// Parses a frame in `cansend` notation, `ID#DATA` (3 hex digits of
/// identifier for a standard frame, 8 for an extended one).
pub fn parse_frame(frame: &str) -> Result<CanFrame, CandumpError> {
    if frame.contains("##") {
        return Err(CandumpError::Unsupported("CAN FD", frame.to_string()));
    }
    let (id, data) = frame
        .split_once('#')
        .ok_or_else(|| CandumpError::Shape(frame.to_string()))?;
    if data.starts_with('R') {
        return Err(CandumpError::Unsupported("remote", frame.to_string()));
    }
    let extended = match id.len() {
        3 => false,
        8 => true,
        _ => return Err(CandumpError::Identifier(id.to_string())),
    };
    let id_value = u32::from_str_radix(id, 16)
        .ok()
        .filter(|_| id.bytes().all(|b| b.is_ascii_hexdigit()))
        .ok_or_else(|| CandumpError::Identifier(id.to_string()))?;
    if extended && id_value & 0x2000_0000 != 0 {
        return Err(CandumpError::Unsupported("error", frame.to_string()));
    }
    if data.len() % 2 != 0 || data.len() > 16 || !data.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(CandumpError::Data(data.to_string()));
    }
    let mut bytes = [0u8; 8];
    for (i, b) in bytes.iter_mut().enumerate().take(data.len() / 2) {
        *b = u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap_or(0);
    }
    CanFrame::new(id_value, extended, &bytes[..data.len() / 2])
        .ok_or_else(|| CandumpError::Identifier(id.to_string()))
}

/// Parses one `candump -L` line.
pub fn parse_candump_line(line: &str) -> Result<CandumpLine<'_>, CandumpError> {
    let shape = || CandumpError::Shape(line.to_string());
    let mut parts = line.split_whitespace();
    let (Some(stamp), Some(interface), Some(frame), direction, None) = (
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
    ) else {
        return Err(shape());
    };
    // python-can's writer (and newer can-utils) append the direction: R
    // received, T transmitted.
    if direction.is_some_and(|d| d != "R" && d != "T") {
        return Err(shape());
    }
    let stamp = stamp
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(shape)?;
    let timestamp_s = stamp
        .parse::<f64>()
        .ok()
        .filter(|t| t.is_finite())
        .ok_or_else(|| CandumpError::Timestamp(stamp.to_string()))?;
    let frame = parse_frame(frame).map_err(|e| match e {
        CandumpError::Shape(_) => shape(),
        other => other,
    })?;
    Ok(CandumpLine {
        timestamp_s,
        interface,
        frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_lines_candump_writes() {
        let l = parse_candump_line("(1700000000.123456) can0 00002903#004B000000002100").unwrap();
        assert_eq!(l.timestamp_s, 1_700_000_000.123456);
        assert_eq!(l.interface, "can0");
        assert_eq!(l.frame.id(), 0x2903);
        assert!(l.frame.is_extended());
        assert_eq!(l.frame.data(), &[0x00, 0x4B, 0, 0, 0, 0, 0x21, 0]);
        assert_eq!(format_candump(&l.frame), "00002903#004B000000002100");
        let s = parse_candump_line("(0.5) vcan0 068#FFFFFFFFFFFFFFFC").unwrap();
        assert!(!s.frame.is_extended());
        assert_eq!(format_candump(&s.frame), "068#FFFFFFFFFFFFFFFC");
        let empty = parse_candump_line("(1.0) can0 123#").unwrap();
        assert!(empty.frame.data().is_empty());
        let tagged = parse_candump_line("(1.0) can0 00000302#00000AF7 R").unwrap();
        assert_eq!(tagged.frame.id(), 0x302);
        assert!(parse_candump_line("(1.0) can0 123#00 X").is_err());
        assert_eq!(parse_frame("068#FFFFFFFFFFFFFFFC"), Ok(s.frame));
    }

    #[test]
    fn says_what_is_wrong_with_a_line() {
        for (line, needle) in [
            ("can0 123#00", "expected"),
            ("(x) can0 123#00", "timestamp"),
            ("(1) can0 12#00", "identifier"),
            ("(1) can0 800#00", "identifier"),
            ("(1) can0 123#0", "data"),
            ("(1) can0 123#001122334455667788", "data"),
            ("(1) can0 123#R", "remote"),
            ("(1) can0 123##0112233", "CAN FD"),
            ("(1) can0 20000080#0000000000000000", "error"),
        ] {
            let e = parse_candump_line(line).unwrap_err().to_string();
            assert!(e.contains(needle), "{line}: {e}");
        }
    }
}
