//! The body of the fuzz target `bno055`: the UART parsers on both sides
//! of the line, the driver's reply parser and the emulator's request parser.
//!
//! Each body must return normally for any input: an error is fine, a
//! panic is a bug. `fuzz/fuzz_targets/NAME.rs` is a one-line wrapper of
//! one; this crate's tests replay the committed corpus through them
//! (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under the
//! `fuzzing` feature only, never into the shipped library.

/// Target `bno055`: the BNO055 UART parsers on both sides of the line.
/// The first byte picks what the driver's reply parser expects (0: a write
/// status; n: a read of n bytes), the rest is what came back; its claims
/// are checked (a reply lies inside the input, after the garbage it
/// reports, and a read's data has the length asked for). The same bytes are
/// then fed to the emulator's request parser in two pieces.
pub fn bno055(data: &[u8]) {
    use crate::protocol::{Expect, Parsed, Reply, parse_reply};
    let Some((&selector, received)) = data.split_first() else {
        return;
    };
    let expect = match selector % 129 {
        0 => Expect::Write,
        n => Expect::Read(n),
    };
    match parse_reply(received, expect) {
        Parsed::Incomplete { garbage } => assert!(garbage <= received.len()),
        Parsed::Reply {
            reply,
            garbage,
            consumed,
        } => {
            assert!(garbage < consumed && consumed <= received.len());
            match (reply, expect) {
                (Reply::Data(d), Expect::Read(n)) => {
                    assert_eq!(d.len(), n as usize);
                    assert_eq!(consumed - garbage, 2 + n as usize);
                }
                (Reply::Status(_), _) => assert_eq!(consumed - garbage, 2),
                (Reply::Data(_), Expect::Write) => panic!("data answered a write"),
            }
        }
    }
    let mut emulator = crate::emulator::Emulator::new(
        crate::emulator::EmulatorConfig::default(),
        Box::new(crate::emulator::Swing {
            offset_rad: 0.1,
            amplitude_rad: 0.5,
            frequency_hz: 1.0,
        }),
    );
    let mut out = Vec::new();
    let (a, b) = received.split_at(received.len() / 2);
    emulator.receive(a, 1_000_000, &mut out);
    emulator.receive(b, 30_000_000, &mut out);
    emulator.poll(200_000_000, &mut out);
    for reply in &out {
        assert!(
            matches!(reply.bytes.first(), Some(0xBB | 0xEE)),
            "{:02X?}",
            reply.bytes
        );
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("bno055", bno055)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }
}
