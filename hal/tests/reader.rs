//! The streaming reader: the same messages as reading the whole file, the
//! metadata known before the first message, the summary read from the end,
//! and every cut of a file read up to its last complete chunk, never a
//! panic.

use exohal_hal::record::reader::{Pixels, Recording, RecordingReader, summary_of};
use exohal_hal::record::{LogLevel, PROFILE_METADATA, RecordMode, Recorder};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exohal-reader-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path
}

/// Twelve seconds of log lines, every 10 ms, with a profile as metadata:
/// a dozen chunks (the recorder closes one every second).
fn recording(name: &str) -> PathBuf {
    let path = temp(name);
    let metadata = BTreeMap::from([("toml".to_string(), "[run]\nseed = 7\n".to_string())]);
    let recorder = Recorder::create(
        &path,
        RecordMode::BackPressure,
        64,
        &[(PROFILE_METADATA, metadata)],
    )
    .unwrap();
    let sink = recorder.sink();
    for k in 0..1200u64 {
        sink.log(k * 10_000_000, LogLevel::Info, format!("line {k}"));
    }
    drop(sink);
    recorder.finish().unwrap();
    path
}

#[test]
fn streaming_reads_what_reading_whole_reads() {
    let path = recording("whole.mcap");
    let whole = Recording::read(&path).unwrap();
    let mut reader = RecordingReader::open(&path, Pixels::Decode).unwrap();
    // The profile is there before any message is taken.
    assert_eq!(reader.profile_toml(), Some("[run]\nseed = 7\n"));
    let mut streamed = Vec::new();
    while let Some(m) = reader.next_message().unwrap() {
        streamed.push(m);
    }
    assert_eq!(streamed, whole.messages);
    assert_eq!(streamed.len(), 1200);
    assert!(reader.is_done());
    assert_eq!(reader.truncated(), None);
    assert!((reader.progress() - 1.0).abs() < 1e-9);
    let summary = summary_of(&path).unwrap();
    assert_eq!(summary.messages, 1200);
    assert_eq!((summary.start_ns, summary.end_ns), (0, 11_990_000_000));
}

#[test]
fn every_cut_reads_to_its_last_complete_chunk() {
    let path = recording("cut.mcap");
    let bytes = std::fs::read(&path).unwrap();
    let whole = Recording::parse(&bytes).unwrap().messages;
    let mut previous = 0;
    // Cuts across the whole file, growing: each reads a prefix of the
    // messages, at least as long as the cut before.
    for cut in (9..bytes.len()).step_by(997) {
        let file = temp("cut-at.mcap");
        std::fs::write(&file, &bytes[..cut]).unwrap();
        assert_eq!(summary_of(&file), None, "a cut file has no summary");
        let mut reader = match RecordingReader::open(&file, Pixels::Decode) {
            Ok(reader) => reader,
            Err(e) => panic!("cut at {cut}: {e}"),
        };
        let mut got = Vec::new();
        while let Some(m) = reader.next_message().unwrap() {
            got.push(m);
        }
        assert_eq!(got[..], whole[..got.len()], "cut at {cut}");
        assert!(got.len() >= previous, "cut at {cut}");
        assert!(reader.truncated().is_some(), "cut at {cut}");
        previous = got.len();
    }
    assert!(
        previous > 1000,
        "the last cut keeps nearly everything: {previous}"
    );

    // Bytes after the end of the file are reported, not read.
    let file = temp("longer.mcap");
    let mut longer = bytes.clone();
    longer.extend_from_slice(b"trailing");
    std::fs::write(&file, &longer).unwrap();
    let read = RecordingReader::open(&file, Pixels::Decode)
        .unwrap()
        .collect_all()
        .unwrap();
    assert_eq!(read.messages, whole);
    assert!(
        read.truncated
            .as_deref()
            .is_some_and(|t| t.contains("8 bytes after the end")),
        "{:?}",
        read.truncated
    );
}

#[test]
fn what_is_not_a_recording_is_named() {
    let file = temp("text.mcap");
    std::fs::write(&file, b"hello").unwrap();
    let error = RecordingReader::open(&file, Pixels::Skip)
        .err()
        .unwrap()
        .to_string();
    assert!(error.contains("text.mcap: not an MCAP file"), "{error}");
    let error = RecordingReader::open(&temp("none.mcap"), Pixels::Skip)
        .err()
        .unwrap()
        .to_string();
    assert!(error.contains("none.mcap: No such file"), "{error}");
}

/// A byte flipped inside a chunk, or a chunk header that lies about its
/// size, is damage: an error naming it, never messages silently changed
/// or dropped, and never mistaken for a file cut short.
#[test]
fn damage_inside_the_file_is_an_error_not_a_short_file() {
    let path = recording("damaged.mcap");
    let bytes = std::fs::read(&path).unwrap();
    // The chunks: opcode 0x06, then the record's length (u64 LE), then
    // message start and end times, uncompressed size, uncompressed CRC,
    // compression (a string) and the compressed records.
    let chunks: Vec<usize> = (8..bytes.len() - 9)
        .filter(|&i| {
            bytes[i] == 0x06 && {
                let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap());
                (100..bytes.len() as u64).contains(&len) && i + 9 + len as usize <= bytes.len()
            }
        })
        .collect();
    assert!(chunks.len() >= 6, "chunks at {chunks:?}");
    let middle = chunks[chunks.len() / 2];
    let length = u64::from_le_bytes(bytes[middle + 1..middle + 9].try_into().unwrap()) as usize;
    // One byte of a middle chunk's compressed data, flipped.
    let mut flipped = bytes.clone();
    flipped[middle + 9 + length - 10] ^= 0x40;
    // The same chunk's uncompressed size set to 0.
    let mut zero = bytes.clone();
    zero[middle + 9 + 16..middle + 9 + 24].copy_from_slice(&0u64.to_le_bytes());
    for (name, damaged) in [("flipped", flipped), ("size-zero", zero)] {
        let file = temp(&format!("{name}.mcap"));
        std::fs::write(&file, &damaged).unwrap();
        let e = Recording::read(&file).expect_err(name);
        let message = e.to_string();
        assert!(
            matches!(e, exohal_hal::record::reader::ReadError::Damaged { .. }),
            "{name}: {message}"
        );
        assert!(message.contains("damaged after"), "{name}: {message}");
    }
}
