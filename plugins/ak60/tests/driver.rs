//! The AK60-6 driver against emulated drives on an in-process bus, with a
//! third node listening to the wire: what the driver sends is checked
//! frame by frame, not taken from its own report.

use exohal_ak60::driver::{Ak60Motor, DriverConfig, Opener, Received, classify, command_frame};
use exohal_ak60::emulated_bus::{EmulatedDrive, WithEmulatedDrive};
use exohal_ak60::emulator::{Ak60Emulator, EmulatorConfig};
use exohal_ak60::faults::DriveFaults;
use exohal_ak60::firmware::Firmware;
use exohal_ak60::mit::{self, MitRanges, Special};
use exohal_ak60::servo::{self, PositionSide, ServoCommand};
use exohal_core::{ErrorKind, Motor, MotorCommand, MotorFault, MotorState};
use exohal_hal::RunClock;
use exohal_hal::transport::can::CanFrame;
use exohal_hal::transport::can_bus::{BusEndpoint, CanTransport, InProcessBus};
use std::time::{Duration, Instant};

/// A bus with one emulated drive, a driver for it, and a listener.
struct Bench {
    bus: InProcessBus,
    listener: BusEndpoint,
    motor: Ak60Motor,
}

fn bench(driver: DriverConfig, drive: EmulatorConfig, faults: &[&str]) -> Bench {
    let bus = InProcessBus::new("test-can", 7);
    let listener = bus.endpoint();
    let faults = DriveFaults::parse(&faults.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        .expect("faults");
    let opener: Opener = {
        let bus = bus.clone();
        Box::new(move || {
            let emulated =
                EmulatedDrive::spawn(&bus, Ak60Emulator::new(drive), faults, 3, RunClock::new())
                    .map_err(|e| exohal_core::DeviceError::new(ErrorKind::Other, e))?;
            Ok(
                Box::new(WithEmulatedDrive::new(Box::new(bus.endpoint()), emulated))
                    as Box<dyn CanTransport>,
            )
        })
    };
    Bench {
        motor: Ak60Motor::new(driver, opener, RunClock::new()),
        bus,
        listener,
    }
}

fn servo(id: u8) -> (DriverConfig, EmulatorConfig) {
    (
        DriverConfig::servo("motor.left", id),
        EmulatorConfig {
            driver_id: id,
            ..EmulatorConfig::default()
        },
    )
}

fn mit(id: u8, firmware: Firmware) -> (DriverConfig, EmulatorConfig) {
    (
        DriverConfig {
            firmware,
            ranges: firmware.default_ranges(),
            mit_kd: 0.5,
            ..DriverConfig::servo("motor.right", id)
        },
        EmulatorConfig {
            driver_id: id,
            firmware,
            ..EmulatorConfig::default()
        },
    )
}

/// Runs a 100 Hz loop for `seconds`, sending `command`; returns the newest
/// state and how many arrived.
fn drive(motor: &mut Ak60Motor, command: MotorCommand, seconds: f64) -> (Option<MotorState>, u32) {
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    let (mut last, mut n) = (None, 0);
    while Instant::now() < until {
        if let Some(s) = motor.read().expect("read") {
            last = Some(s);
            n += 1;
        }
        motor.write(command).expect("write");
        std::thread::sleep(Duration::from_millis(10));
    }
    (last, n)
}

/// Every frame the listener heard so far.
fn heard(listener: &mut BusEndpoint) -> Vec<CanFrame> {
    let mut frames = Vec::new();
    while let Some(f) = listener.recv(Duration::from_millis(5)).unwrap() {
        frames.push(f);
    }
    frames
}

fn commands(frames: &[CanFrame]) -> Vec<CanFrame> {
    frames
        .iter()
        .filter(|f| !(f.is_extended() && f.id() >> 8 == servo::FEEDBACK_CODE))
        .copied()
        .collect()
}

#[test]
fn servo_mode_tracks_a_velocity_and_releases_at_stop() {
    let (d, e) = servo(5);
    let mut b = bench(d, e, &[]);
    b.motor.start().expect("start");
    let (state, n) = drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: 6.0,
        },
        0.6,
    );
    let state = state.expect("feedback");
    assert!((state.velocity_rad_s - 6.0).abs() < 0.3, "{state:?}");
    assert!(state.position_rad > 1.5, "moved: {state:?}");
    assert!((15..=40).contains(&n), "about 50 Hz of feedback: {n}");
    assert_eq!(state.fault, MotorFault::NoFault);
    b.motor.stop().expect("stop");
    let sent = commands(&heard(&mut b.listener));
    let first = servo::decode_command(&sent[0]).unwrap();
    assert_eq!(
        first,
        (5, ServoCommand::Current { amps: 0.0 }),
        "start releases"
    );
    let speeds = sent
        .iter()
        .filter(|f| {
            matches!(
                servo::decode_command(f),
                Ok((5, ServoCommand::Speed { .. }))
            )
        })
        .count();
    assert!(speeds >= 50, "{speeds} speed commands");
    assert_eq!(
        servo::decode_command(sent.last().unwrap()).unwrap(),
        (5, ServoCommand::Current { amps: 0.0 }),
        "the last word is 0 A"
    );
}

#[test]
fn reversed_flips_commands_and_feedback_and_zero_is_the_start_position() {
    let (mut d, e) = servo(2);
    d.reversed = true;
    let mut b = bench(d, e, &[]);
    b.motor.start().unwrap();
    let (state, _) = drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: 4.0,
        },
        0.5,
    );
    let state = state.unwrap();
    assert!(
        (state.velocity_rad_s - 4.0).abs() < 0.3,
        "ours positive: {state:?}"
    );
    let sent = commands(&heard(&mut b.listener));
    let Ok((2, ServoCommand::Speed { rad_s })) = servo::decode_command(sent.last().unwrap()) else {
        panic!("{:?}", sent.last())
    };
    assert!((rad_s + 4.0).abs() < 0.01, "the drive's negative: {rad_s}");
    b.motor.stop().unwrap();
    // A restart zeroes at the new position.
    b.motor.start().unwrap();
    let (state, _) = drive(&mut b.motor, MotorCommand::Release, 0.1);
    assert!(state.unwrap().position_rad.abs() < 0.05, "{state:?}");
    b.motor.stop().unwrap();
}

#[test]
fn legacy_mit_enters_commands_with_damping_and_exits_at_stop() {
    let (d, e) = mit(3, Firmware::MitLegacy);
    let mut b = bench(d, e, &[]);
    b.motor.start().unwrap();
    let (state, n) = drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: 3.0,
        },
        0.6,
    );
    let state = state.unwrap();
    assert!(n >= 40, "a reply to each command: {n}");
    assert!(state.velocity_rad_s > 2.0, "{state:?}");
    b.motor.stop().unwrap();
    let frames = heard(&mut b.listener);
    let from_driver: Vec<&CanFrame> = frames
        .iter()
        .filter(|f| f.data()[0] != 3 || Special::of(f.data()).is_some())
        .collect();
    assert_eq!(Special::of(from_driver[0].data()), Some(Special::Enter));
    let last = from_driver.last().unwrap();
    assert_eq!(
        Special::of(last.data()),
        Some(Special::Exit),
        "exit MIT mode last"
    );
    let before_exit = from_driver[from_driver.len() - 2];
    let (_, release) = mit::decode_legacy(before_exit, &MitRanges::DRIVER_MANUAL_V1_0_18).unwrap();
    assert!(release.kp == 0.0 && release.kd == 0.0, "{release:?}");
    assert!(release.torque_nm.abs() < 0.01, "{release:?}");
}

#[test]
fn v3_mit_commands_velocity_and_reads_the_periodic_feedback() {
    let (d, e) = mit(4, Firmware::MitV3);
    let mut b = bench(d, e, &[]);
    b.motor.start().unwrap();
    let (state, n) = drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: -3.0,
        },
        0.6,
    );
    assert!((15..=40).contains(&n), "{n}");
    assert!(state.unwrap().velocity_rad_s < -2.0, "{state:?}");
    b.motor.stop().unwrap();
    let sent = commands(&heard(&mut b.listener));
    let (id, last) = mit::decode_v3(sent.last().unwrap(), &MitRanges::AKA_V3).unwrap();
    assert_eq!(id, 4);
    assert!(last.kp == 0.0 && last.kd == 0.0, "released: {last:?}");
}

#[test]
fn a_silent_drive_fails_start_naming_what_to_check_and_ids_heard() {
    // The drive is id 9; the profile says 8.
    let (d, _) = servo(8);
    let (_, e) = servo(9);
    let mut b = bench(
        DriverConfig {
            start_timeout: Duration::from_millis(300),
            ..d
        },
        e,
        &[],
    );
    let err = b.motor.start().unwrap_err();
    assert_eq!(err.kind, ErrorKind::Timeout);
    for needle in ["0x2908", "driver id(s) 9", "UART", "ak60 id 8", "test-can"] {
        assert!(err.message.contains(needle), "{needle:?} in {err}");
    }
    // It sent a release on the way out and nothing else.
    let sent = commands(&heard(&mut b.listener));
    assert!(
        sent.iter()
            .all(|f| servo::decode_command(f) == Ok((8, ServoCommand::Current { amps: 0.0 }))),
        "{sent:?}"
    );
}

#[test]
fn feedback_that_stops_is_an_error_of_read_within_the_timeout() {
    let (d, e) = servo(1);
    let mut b = bench(d, e, &["silent=0.3"]);
    b.motor.start().unwrap();
    let started = Instant::now();
    let err = loop {
        match b.motor.read() {
            Ok(_) => {}
            Err(e) => break e,
        }
        b.motor
            .write(MotorCommand::Velocity {
                velocity_rad_s: 1.0,
            })
            .unwrap();
        assert!(started.elapsed() < Duration::from_secs(3), "no watchdog");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(err.kind, ErrorKind::Timeout);
    assert!(err.message.contains("no feedback for"), "{err}");
    let t = started.elapsed();
    assert!(
        t > Duration::from_millis(300) && t < Duration::from_millis(1000),
        "{t:?}"
    );
    let stop = b.motor.stop().unwrap_err();
    assert!(stop.message.contains("release sent"), "{stop}");
}

#[test]
fn a_drive_error_code_is_reported_and_every_command_after_it_is_a_release() {
    let (d, e) = servo(1);
    let mut b = bench(d, e, &["over-current=0.3"]);
    b.motor.start().unwrap();
    let (state, _) = drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: 2.0,
        },
        0.6,
    );
    assert_eq!(state.unwrap().fault, MotorFault::OverCurrent);
    let _ = heard(&mut b.listener);
    drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: 2.0,
        },
        0.2,
    );
    let sent = commands(&heard(&mut b.listener));
    assert!(!sent.is_empty());
    assert!(
        sent.iter()
            .all(|f| servo::decode_command(f) == Ok((1, ServoCommand::Current { amps: 0.0 }))),
        "{sent:?}"
    );
    b.motor.stop().unwrap();
}

#[test]
fn an_injected_over_temperature_is_reported() {
    let (d, e) = servo(1);
    let mut b = bench(d, e, &["over-temperature=0.2"]);
    b.motor.start().unwrap();
    let (state, _) = drive(&mut b.motor, MotorCommand::Release, 0.4);
    assert_eq!(state.unwrap().fault, MotorFault::OverTemperature);
    b.motor.stop().unwrap();
}

#[test]
fn bus_off_is_an_error_that_says_so() {
    let (d, e) = servo(1);
    let mut b = bench(d, e, &[]);
    b.motor.start().unwrap();
    drive(&mut b.motor, MotorCommand::Release, 0.1);
    b.bus.set_bus_off(true);
    std::thread::sleep(Duration::from_millis(30));
    let read = b.motor.read().unwrap_err();
    assert_eq!(read.kind, ErrorKind::Disconnected);
    assert!(read.message.contains("bus-off"), "{read}");
    let write = b.motor.write(MotorCommand::Release).unwrap_err();
    assert!(
        write.message.contains("bus-off") && write.message.contains("ak60 id 1"),
        "{write}"
    );
    assert!(
        b.motor.stop().is_err(),
        "a release that cannot be sent is reported"
    );
    b.bus.set_bus_off(false);
}

#[test]
fn old_firmware_quirks_replies_on_id_zero_and_six_bytes() {
    let (d, mut e) = mit(6, Firmware::MitLegacy);
    e.reply_on_id_zero = true;
    e.six_byte_replies = true;
    let mut b = bench(d, e, &[]);
    b.motor.start().unwrap();
    let (state, n) = drive(
        &mut b.motor,
        MotorCommand::Velocity {
            velocity_rad_s: 2.0,
        },
        0.4,
    );
    assert!(n >= 25, "{n}");
    let state = state.unwrap();
    assert!(state.velocity_rad_s > 1.0, "{state:?}");
    assert_eq!(state.fault, MotorFault::NoFault);
    b.motor.stop().unwrap();
}

#[test]
fn two_drives_share_a_bus_and_each_driver_hears_only_its_own() {
    let bus = InProcessBus::new("shared", 1);
    let mut motors: Vec<Ak60Motor> = [1u8, 2]
        .into_iter()
        .map(|id| {
            let bus = bus.clone();
            let opener: Opener = Box::new(move || {
                let drive = Ak60Emulator::new(EmulatorConfig {
                    driver_id: id,
                    ..EmulatorConfig::default()
                });
                let emulated =
                    EmulatedDrive::spawn(&bus, drive, DriveFaults::default(), 1, RunClock::new())
                        .unwrap();
                Ok(
                    Box::new(WithEmulatedDrive::new(Box::new(bus.endpoint()), emulated))
                        as Box<dyn CanTransport>,
                )
            });
            Ak60Motor::new(DriverConfig::servo("m", id), opener, RunClock::new())
        })
        .collect();
    for m in &mut motors {
        m.start().unwrap();
    }
    let until = Instant::now() + Duration::from_millis(500);
    let mut last = [None, None];
    while Instant::now() < until {
        for (i, m) in motors.iter_mut().enumerate() {
            if let Some(s) = m.read().unwrap() {
                last[i] = Some(s);
            }
            let v = if i == 0 { 5.0 } else { -5.0 };
            m.write(MotorCommand::Velocity { velocity_rad_s: v })
                .unwrap();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(last[0].unwrap().velocity_rad_s > 4.0, "{last:?}");
    assert!(last[1].unwrap().velocity_rad_s < -4.0, "{last:?}");
    for m in &mut motors {
        m.stop().unwrap();
    }
}

#[test]
fn the_decoder_sorts_frames_by_what_they_are_to_one_driver() {
    let (d, _) = servo(3);
    let ours = servo::encode_feedback(
        &servo::ServoFeedback {
            driver_id: 3,
            position_rad: 0.5,
            velocity_rad_s: 1.0,
            current_a: 2.0,
            temperature_c: 33.0,
            error: servo::MotorErrorCode::None,
        },
        PositionSide::Output,
    );
    let Received::Feedback(f) = classify(&ours, &d) else {
        panic!()
    };
    assert!((f.position_rad - 0.5).abs() < 0.002 && f.temperature_c == Some(33.0));
    // The public bring-up log's frame: driver 3, 7.5 deg, 33 deg C.
    let real = CanFrame::new(0x2903, true, &[0x00, 0x4B, 0, 0, 0, 0, 0x21, 0]).unwrap();
    let Received::Feedback(f) = classify(&real, &d) else {
        panic!()
    };
    assert!((f.position_rad - 7.5f64.to_radians()).abs() < 1e-9);
    let other = CanFrame::new(0x2904, true, &[0; 8]).unwrap();
    assert_eq!(classify(&other, &d), Received::OtherDrive(4));
    let short = CanFrame::new(0x2903, true, &[0; 6]).unwrap();
    assert_eq!(classify(&short, &d), Received::Malformed);
    let unrelated = CanFrame::new(0x123, false, &[1, 2]).unwrap();
    assert_eq!(classify(&unrelated, &d), Received::Unrelated);
    let (legacy, _) = mit(3, Firmware::MitLegacy);
    let echo = mit::encode_special(3, Special::Enter);
    assert_eq!(
        classify(&echo, &legacy),
        Received::Unrelated,
        "our own special frame"
    );
}

#[test]
fn non_finite_or_excessive_commands_are_clamped_or_released() {
    let (d, _) = servo(1);
    let f = command_frame(
        MotorCommand::Velocity {
            velocity_rad_s: f64::NAN,
        },
        &d,
    )
    .unwrap();
    assert_eq!(
        servo::decode_command(&f),
        Ok((1, ServoCommand::Current { amps: 0.0 }))
    );
    let f = command_frame(
        MotorCommand::Velocity {
            velocity_rad_s: 1e9,
        },
        &d,
    )
    .unwrap();
    let Ok((1, ServoCommand::Speed { rad_s })) = servo::decode_command(&f) else {
        panic!()
    };
    assert!((rad_s - d.max_velocity_rad_s).abs() < 0.01, "{rad_s}");
}

#[test]
fn a_drive_that_keeps_its_current_after_the_release_is_reported_at_stop() {
    // A drive that acknowledges frames and ignores them (as with the
    // vendor's UART cable plugged in), still carrying 3 A: a hand-made node
    // uploading that feedback at 50 Hz.
    let bus = InProcessBus::new("stuck", 1);
    let mut drive = bus.endpoint();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let uploader = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let frame = servo::encode_feedback(
                &servo::ServoFeedback {
                    driver_id: 1,
                    position_rad: 0.0,
                    velocity_rad_s: 2.0,
                    current_a: 3.0,
                    temperature_c: 30.0,
                    error: servo::MotorErrorCode::None,
                },
                PositionSide::Output,
            );
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                drive.send(&frame).unwrap();
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let opener: Opener = {
        let bus = bus.clone();
        Box::new(move || Ok(Box::new(bus.endpoint()) as Box<dyn CanTransport>))
    };
    let mut motor = Ak60Motor::new(DriverConfig::servo("m", 1), opener, RunClock::new());
    motor.start().unwrap();
    let e = motor.stop().unwrap_err();
    assert!(e.message.contains("still reports 3.00 A"), "{e}");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    uploader.join().unwrap();
}

#[test]
fn a_legacy_drive_is_not_silent_while_nothing_is_asked_of_it_but_is_when_it_stops_answering() {
    let (d, e) = mit(3, Firmware::MitLegacy);
    let mut b = bench(d, e, &["silent=1.0"]);
    b.motor.start().unwrap();
    // As while the run's other devices start: no commands, so no replies.
    std::thread::sleep(Duration::from_millis(400));
    assert!(b.motor.read().is_ok(), "nothing was asked yet");
    drive(&mut b.motor, MotorCommand::Release, 0.3);
    let started = Instant::now();
    let err = loop {
        b.motor.write(MotorCommand::Release).unwrap();
        std::thread::sleep(Duration::from_millis(10));
        if let Err(e) = b.motor.read() {
            break e;
        }
        assert!(started.elapsed() < Duration::from_secs(3), "no watchdog");
    };
    assert!(err.message.contains("stopped answering"), "{err}");
    let _ = b.motor.stop();
}
