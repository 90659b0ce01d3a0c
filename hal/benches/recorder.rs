//! The recorder's cost per second of run: 30 fps camera frames already
//! JPEG-encoded (as the C920 delivers MJPEG), 100 Hz ticks with both legs'
//! telemetry, IMU samples, motor feedback and commands, and a classification
//! every frame. A minute of that is pushed through the recorder as fast as
//! it takes it; the recorder thread's busy time over the minute is the share
//! of one core it needs at run time. Then the drop-when-full mode (as the
//! real-time runner uses it) is fed at the real rate for a few seconds and
//! must drop nothing. The sim's own JPEG encoding of a 400x400 frame is
//! timed separately.
//!
//!     cargo bench -p exohal-hal --bench recorder

use exohal_core::control::{FaultSet, SafetyState, SafetyTelemetry};
use exohal_core::{
    CalibrationStatus, Classification, Frame, ImuSample, LegTelemetry, MotorCommand, MotorFault,
    MotorState, PixelFormat, Terrain, TickInput, TickOutput,
};
use exohal_hal::record::{RecordMode, Recorder, TickEvents, TickView};
use std::time::{Duration, Instant};

const RUN_S: u64 = 60;

/// A picture with the texture of a camera frame (gradients and noise), so
/// that its JPEG has a realistic size.
fn picture(width: u32, height: u32, seed: u32) -> Vec<u8> {
    let mut state = seed.wrapping_mul(2_654_435_761).max(1);
    let mut data = Vec::with_capacity((width * height * 3) as usize);
    for y in 0..height {
        for x in 0..width {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let noise = (state % 24) as u8;
            let base = ((x / 8 + y / 8) % 2) as u8 * 60;
            data.extend_from_slice(&[
                (x * 255 / width) as u8 / 2 + base + noise,
                (y * 255 / height) as u8 / 2 + noise,
                100 + base / 2 + noise,
            ]);
        }
    }
    data
}

fn jpeg(width: u32, height: u32, seed: u32) -> Vec<u8> {
    let mut out = Vec::new();
    jpeg_encoder::Encoder::new(&mut out, 85)
        .encode(
            &picture(width, height, seed),
            width as u16,
            height as u16,
            jpeg_encoder::ColorType::Rgb,
        )
        .unwrap();
    out
}

fn safety() -> SafetyTelemetry {
    SafetyTelemetry {
        state: SafetyState::Active,
        scale: 1.0,
        active: FaultSet::default(),
        new: FaultSet::default(),
        latched: FaultSet::default(),
        trip_ns: None,
        vision_ok: true,
        standing: false,
    }
}

/// Feeds `seconds` of run to `mode`; `paced` waits for each tick's real
/// time. Returns (recorder stats, wall time, bytes per frame).
fn feed(mode: RecordMode, seconds: u64, paced: bool) -> (exohal_hal::RecordStats, Duration) {
    let path = std::env::temp_dir().join(format!(
        "exohal-bench-recorder-{}-{paced}.mcap",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&path);
    // A handful of distinct 640x480 frames, as the C920's MJPEG.
    let frames: Vec<Vec<u8>> = (0..8).map(|s| jpeg(640, 480, s + 1)).collect();
    let recorder = Recorder::create(&path, mode, 512, &[]).unwrap();
    let sink = recorder.sink();
    let started = Instant::now();
    let mut telemetry = LegTelemetry::default();
    for k in 0..seconds * 100 {
        let t_ns = k * 10_000_000;
        if paced {
            let due = Duration::from_nanos(t_ns);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let mut classifications = Vec::new();
        if k % 10 == 0 || k % 10 == 3 || k % 10 == 7 {
            let data = frames[(k as usize / 3) % frames.len()].clone();
            sink.frame(&Frame {
                t_ns,
                width: 640,
                height: 480,
                format: PixelFormat::Jpeg,
                data,
                truth: Some(Terrain::LevelGround),
                truth_changes: None,
            });
            classifications.push(Classification {
                t_ns,
                terrain: Terrain::LevelGround,
                confidence: 0.93,
                probabilities: [0.04, 0.93, 0.03],
            });
        }
        let t = t_ns as f64 * 1e-9;
        telemetry.theta_rad = 0.4 * t.sin();
        telemetry.theta_hat_rad = 0.39 * t.sin();
        telemetry.phase_rad = (t * 6.0) % std::f64::consts::TAU;
        telemetry.theta_ref_rad = 0.3 * (t * 6.0).sin();
        let imu = Some(ImuSample {
            t_ns,
            hip_flexion_rad: 0.4 * t.sin(),
            hip_velocity_rad_s: 0.4 * t.cos(),
            calibration: CalibrationStatus::FULL,
        });
        let motor = Some(MotorState {
            t_ns,
            position_rad: 0.3 * t.sin(),
            velocity_rad_s: 0.3 * t.cos(),
            current_a: 1.5,
            temperature_c: 35.0,
            fault: MotorFault::NoFault,
        });
        let input = TickInput {
            t_ns,
            imu: [imu, imu],
            motor: [motor, motor],
            classifications: &classifications,
        };
        let output = TickOutput {
            t_ns,
            commands: [MotorCommand::Velocity {
                velocity_rad_s: 0.5 * t.cos(),
            }; 2],
            legs: [telemetry; 2],
            safety: safety(),
            rejected_classifications: 0,
        };
        sink.tick(&TickView {
            input: &input,
            output: &output,
            truth: [Some(Terrain::LevelGround); 2],
            distance_m: Some(1.2 * t),
            events: TickEvents::default(),
            sent: output
                .commands
                .map(|c| Some(exohal_core::SentCommand::as_given(c))),
        });
    }
    drop(sink);
    let stats = recorder.finish().unwrap();
    let wall = started.elapsed();
    let _ = std::fs::remove_file(&path);
    (stats, wall)
}

fn main() {
    let frame_bytes = jpeg(640, 480, 1).len();
    let (stats, wall) = feed(RecordMode::BackPressure, RUN_S, false);
    let busy = stats.write_s + stats.jpeg_encode_s;
    println!(
        "recorder, {RUN_S} s of run (30 fps pre-encoded 640x480 JPEG of {} KB, 100 Hz ticks): \
         {} messages, {:.1} MB, written in {:.2} s wall; recorder thread busy {:.2} s \
         = {:.1} % of one core at run time (target < 15 %)",
        frame_bytes / 1024,
        stats.messages,
        stats.bytes as f64 / 1e6,
        wall.as_secs_f64(),
        busy,
        100.0 * busy / RUN_S as f64
    );
    let (paced, _) = feed(RecordMode::DropWhenFull, 5, true);
    println!(
        "drop-when-full at the real rate for 5 s: {} messages, {} dropped",
        paced.messages, paced.dropped
    );
    // The sim's cost: encoding its raw 400x400 frames.
    let raw = picture(400, 400, 7);
    let mut out = Vec::new();
    let runs = 100;
    let started = Instant::now();
    for _ in 0..runs {
        out.clear();
        jpeg_encoder::Encoder::new(&mut out, 85)
            .encode(&raw, 400, 400, jpeg_encoder::ColorType::Rgb)
            .unwrap();
    }
    let each = started.elapsed().as_secs_f64() / runs as f64;
    println!(
        "JPEG encoding of a raw 400x400 sim frame: {:.2} ms each ({} KB), {:.1} % of one core at 30 fps",
        each * 1e3,
        out.len() / 1024,
        100.0 * each * 30.0
    );
}
