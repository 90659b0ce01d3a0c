//! Reading text inputs that may be hostile: a file named as a CSV or a
//! candump log may be `/dev/zero`, or one line of gigabytes. [`LineCapped`]
//! refuses a line longer than its cap with an error naming the line,
//! instead of buffering it until the allocator aborts the process.

use std::io::{self, Read};

/// The longest line read from a CSV or a log, bytes: rows of these files
/// are under 200 bytes.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// A reader that fails once a line (bytes between newlines) grows past
/// `cap` bytes: [`io::ErrorKind::FileTooLarge`], naming the line's number;
/// every read after that fails the same way (a reader of lines that skips
/// bad lines must not skip this one forever).
pub struct LineCapped<R> {
    inner: R,
    cap: usize,
    /// Bytes of the current line read so far.
    current: usize,
    /// The current line's number, from 1.
    line: u64,
    /// Whether a line went past the cap.
    failed: bool,
}

impl<R: Read> LineCapped<R> {
    /// `inner` with lines capped at `cap` bytes.
    pub fn new(inner: R, cap: usize) -> Self {
        Self {
            inner,
            cap,
            current: 0,
            line: 1,
            failed: false,
        }
    }
}

impl<R> LineCapped<R> {
    fn too_long(&self) -> io::Error {
        io::Error::new(
            io::ErrorKind::FileTooLarge,
            format!(
                "line {} is longer than {} bytes: not a text file of rows",
                self.line, self.cap
            ),
        )
    }
}

impl<R: Read> Read for LineCapped<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.failed {
            return Err(self.too_long());
        }
        // Never more than the rest of the line's allowance past the last
        // newline seen, so that an endless line stops at its cap.
        let room = buf.len().min(self.cap + 1 - self.current.min(self.cap));
        let n = self.inner.read(&mut buf[..room.max(1)])?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.line += 1;
                self.current = 0;
            } else {
                self.current += 1;
                if self.current > self.cap {
                    self.failed = true;
                    return Err(self.too_long());
                }
            }
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_within_the_cap_pass_unchanged() {
        let text = b"a,b\n1,2\n\n333,4";
        let mut out = Vec::new();
        LineCapped::new(&text[..], 5).read_to_end(&mut out).unwrap();
        assert_eq!(out, text);
    }

    #[test]
    fn an_endless_line_stops_at_its_cap_naming_it() {
        let mut out = Vec::new();
        let e = LineCapped::new(b"ok\n".chain(io::repeat(0)), 1000)
            .read_to_end(&mut out)
            .unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::FileTooLarge);
        assert!(
            e.to_string().contains("line 2 is longer than 1000 bytes"),
            "{e}"
        );
        assert!(out.len() < 2100, "{} bytes buffered", out.len());
    }
}
