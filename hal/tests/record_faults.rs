//! The recorder under faults: a full disk stops the writing, not the
//! sender, and leaves a file readable up to its last complete chunk; a
//! frame whose buffer is not what its header says is noted, not recorded,
//! and everything else goes on being recorded.

use exohal_core::{Frame, PixelFormat};
use exohal_hal::record::reader::{Recorded, Recording};
use exohal_hal::record::{LogLevel, RecordMode, Recorder};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exohal-record-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path
}

fn logs(recording: &Recording) -> Vec<(u64, String)> {
    recording
        .messages
        .iter()
        .filter_map(|m| match &m.recorded {
            Recorded::Log(_, text) => Some((m.log_ns, text.clone())),
            _ => None,
        })
        .collect()
}

#[test]
fn a_full_disk_stops_the_writing_and_keeps_what_was_written() {
    let path = temp("full.mcap");
    let recorder = Recorder::create(&path, RecordMode::BackPressure, 64, &[]).unwrap();
    recorder.inject_disk_full(2_500_000_000);
    let sink = recorder.sink();
    let mut failed_at = None;
    // Five seconds of log lines, one every 10 ms.
    for k in 0..500u64 {
        let t = k * 10_000_000;
        sink.log(t, LogLevel::Info, format!("line {k}"));
        if failed_at.is_none() && sink.failed() {
            failed_at = Some(t);
        }
    }
    // The writer thread may notice after the last send: wait for it.
    drop(sink);
    let error = recorder.finish().unwrap_err().to_string();
    assert!(error.contains("No space left on device"), "{error}");
    let recording = Recording::read(&path).unwrap();
    assert!(
        recording.truncated.is_some(),
        "the file ends where the disk filled"
    );
    let lines = logs(&recording);
    let last = lines.last().unwrap().0;
    // Chunks close every second of log time: what was in one that closed
    // before the disk filled is there, in order, without a gap.
    assert!(
        (1_000_000_000..2_500_000_000).contains(&last),
        "last line at {last} ns"
    );
    for (k, (t, text)) in lines.iter().enumerate() {
        assert_eq!(*t, k as u64 * 10_000_000);
        assert_eq!(text, &format!("line {k}"));
    }
    if let Some(t) = failed_at {
        assert!(t >= 2_500_000_000, "failed() turned true at {t} ns");
    }
}

#[test]
fn a_defective_frame_is_noted_and_the_rest_recorded() {
    let path = temp("frames.mcap");
    let recorder = Recorder::create(
        &path,
        RecordMode::BackPressure,
        64,
        &[("m", BTreeMap::new())],
    )
    .unwrap();
    let sink = recorder.sink();
    let frame = |t_ns: u64, bytes: usize| Frame {
        t_ns,
        width: 4,
        height: 2,
        format: PixelFormat::Rgb8,
        data: vec![128; bytes],
        truth: None,
        truth_changes: None,
    };
    sink.frame(&frame(0, 24));
    sink.frame(&frame(33_000_000, 12)); // cut short
    sink.frame(&frame(66_000_000, 24));
    let jpeg_without_eoi = Frame {
        format: PixelFormat::Jpeg,
        data: vec![0xFF, 0xD8, 0xFF, 0xE0, 1, 2, 3],
        ..frame(99_000_000, 0)
    };
    sink.frame(&jpeg_without_eoi);
    sink.log(100_000_000, LogLevel::Info, "after");
    drop(sink);
    let stats = recorder.finish().unwrap();
    assert_eq!((stats.frames, stats.defective_frames), (2, 2));
    let recording = Recording::read(&path).unwrap();
    assert!(recording.truncated.is_none());
    let lines = logs(&recording);
    assert!(
        lines[0]
            .1
            .contains("33000000 ns not recorded: an RGB frame needs 24 bytes and holds 12"),
        "{lines:?}"
    );
    assert!(lines[1].1.contains("not a complete JPEG"), "{lines:?}");
    assert_eq!(lines[2].1, "after");
}
