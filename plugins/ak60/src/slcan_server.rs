//! An emulated AK60-6 behind an emulated slcan adapter, served on a
//! pseudo-terminal: whatever opens the slave path talks LAWICEL to it, as
//! to a CANable or USBtin with one motor on its bus.
//!
//! The adapter answers `C`, `Sn`, `O`, `V`, `N`, `F` and `Zn` with CR (and
//! a version, serial number or status where those ask), refuses anything
//! else and any frame while the channel is closed with BEL, acknowledges a
//! sent frame with `z` / `Z`, and forwards the drive's frames as `T` / `t`
//! lines while the channel is open.

use crate::emulator::Ak60Emulator;
use crate::faults::{DriveFaults, FaultTimeline};
use exohal_hal::transport::can::CanFrame;
use exohal_hal::transport::serial::{PtyKeepAlive, PtyMaster};
use exohal_hal::transport::slcan::{SlcanLine, encode_frame, parse_line};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The adapter's side of the LAWICEL protocol, without I/O.
struct Adapter {
    open: bool,
    bus_off: bool,
    line: Vec<u8>,
}

impl Adapter {
    /// Handles one command line; returns the reply bytes and the frame for
    /// the bus, if it was one.
    fn command(&mut self, line: &str) -> (Vec<u8>, Option<CanFrame>) {
        let ok = b"\r".to_vec();
        let refuse = b"\x07".to_vec();
        match line.chars().next() {
            Some('C') if line.len() == 1 => {
                let was = self.open;
                self.open = false;
                (if was { ok } else { refuse }, None)
            }
            Some('S')
                if line.len() == 2
                    && !self.open
                    && ('0'..='8').contains(&line.as_bytes()[1].into()) =>
            {
                (ok, None)
            }
            Some('O') if line.len() == 1 && !self.open => {
                self.open = true;
                (ok, None)
            }
            Some('V') if line.len() == 1 => (b"V1013\r".to_vec(), None),
            Some('N') if line.len() == 1 => (b"NEXAK\r".to_vec(), None),
            // Status flags: bit 5 (0x20) is the bus error (bus-off) flag.
            Some('F') if line.len() == 1 && self.bus_off => (b"F20\r".to_vec(), None),
            Some('F') if line.len() == 1 => (b"F00\r".to_vec(), None),
            Some('t' | 'T') if self.bus_off => (refuse, None),
            Some('Z') if line.len() == 2 => (ok, None),
            Some('t' | 'T') if self.open => match parse_line(line) {
                Ok(SlcanLine::Frame(f)) => {
                    let ack = if f.is_extended() {
                        b"Z\r".to_vec()
                    } else {
                        b"z\r".to_vec()
                    };
                    (ack, Some(f))
                }
                _ => (refuse, None),
            },
            _ => (refuse, None),
        }
    }
}

/// Serves `drive` on `master` until `stop` is set.
pub fn serve(
    mut master: PtyMaster,
    keep_alive: PtyKeepAlive,
    mut drive: Ak60Emulator,
    faults: DriveFaults,
    seed: u64,
    stop: Arc<AtomicBool>,
) -> std::io::Result<()> {
    let started = Instant::now();
    let now_ns = || started.elapsed().as_nanos() as u64;
    let mut adapter = Adapter {
        open: false,
        bus_off: false,
        line: Vec::new(),
    };
    let mut timeline = FaultTimeline::new(faults, seed);
    let mut buffer = [0u8; 256];
    while !stop.load(Ordering::Relaxed) {
        let n = master.read(&mut buffer, Duration::from_millis(1))?;
        let now = now_ns();
        let effects = timeline.apply(&mut drive, Some(now));
        // After bus-off the adapter's controller refuses to send, as a real
        // adapter's does until it is reopened.
        adapter.bus_off = effects.bus_off;
        let mut out: Vec<CanFrame> = drive.advance(now);
        for &b in &buffer[..n] {
            if b != b'\r' {
                adapter.line.push(b);
                if adapter.line.len() > 64 {
                    adapter.line.clear();
                    master.write_all(b"\x07")?;
                }
                continue;
            }
            let text = String::from_utf8_lossy(&adapter.line).into_owned();
            adapter.line.clear();
            let (reply, frame) = adapter.command(&text);
            master.write_all(&reply)?;
            if let Some(frame) = frame {
                out.extend(drive.receive(&frame, now));
            }
        }
        if adapter.open && !effects.silent && !effects.bus_off {
            for frame in out {
                if timeline.drops_frame() {
                    continue;
                }
                let mut line = encode_frame(&frame).into_bytes();
                line.push(b'\r');
                master.write_all(&line)?;
            }
        }
    }
    drop(master);
    drop(keep_alive);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::EmulatorConfig;
    use crate::servo::{PositionSide, ServoCommand, decode_feedback, encode_command};
    use exohal_hal::transport::can_bus::CanTransport;
    use exohal_hal::transport::serial::{SerialLink, pty_pair};
    use exohal_hal::transport::slcan::SlcanLink;

    #[test]
    fn our_slcan_transport_drives_the_served_motor() {
        let (master, keep) = pty_pair().unwrap();
        let path = master.slave_path().to_string();
        let stop = Arc::new(AtomicBool::new(false));
        let server = {
            let stop = stop.clone();
            let drive = Ak60Emulator::new(EmulatorConfig::default());
            std::thread::spawn(move || serve(master, keep, drive, DriveFaults::default(), 1, stop))
        };
        let link = SerialLink::open(&path, 115_200).unwrap();
        let mut bus = SlcanLink::open(Box::new(link), 1_000_000).expect("open");
        bus.send(&encode_command(1, &ServoCommand::Speed { rad_s: 8.0 }).unwrap())
            .unwrap();
        let until = Instant::now() + Duration::from_millis(800);
        let mut last = None;
        let mut count = 0;
        while Instant::now() < until {
            if let Some(f) = bus.recv(Duration::from_millis(50)).unwrap() {
                last = Some(decode_feedback(&f, PositionSide::Output).unwrap());
                count += 1;
            }
        }
        let last = last.expect("feedback");
        assert!((last.velocity_rad_s - 8.0).abs() < 0.2, "{last:?}");
        assert!((30..=45).contains(&count), "about 50 Hz for 0.8 s: {count}");
        stop.store(true, Ordering::Relaxed);
        server.join().unwrap().unwrap();
    }

    #[test]
    fn the_adapter_refuses_frames_while_closed_and_unknown_commands() {
        let mut a = Adapter {
            open: false,
            bus_off: false,
            line: Vec::new(),
        };
        assert_eq!(a.command("t0018FFFFFFFFFFFFFFFD").0, b"\x07");
        assert_eq!(a.command("S8").0, b"\r");
        assert_eq!(a.command("O").0, b"\r");
        assert_eq!(a.command("S8").0, b"\x07", "no bitrate change while open");
        assert_eq!(a.command("Q").0, b"\x07");
        let (ack, frame) = a.command("T000003014000A");
        assert_eq!(
            ack, b"\x07",
            "announced 4 bytes, gave 3 hex digits: refused"
        );
        assert!(frame.is_none());
        let (ack, frame) = a.command("T00000301400000FA0");
        assert_eq!((ack, frame.map(|f| f.id())), (b"Z\r".to_vec(), Some(0x301)));
        a.bus_off = true;
        assert_eq!(
            a.command("T00000301400000FA0").0,
            b"\x07",
            "bus-off: refused"
        );
        assert_eq!(a.command("F").0, b"F20\r");
    }
}
