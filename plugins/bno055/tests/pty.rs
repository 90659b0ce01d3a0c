//! The driver against the emulator over real pseudo-terminals: bring-up,
//! sampling, remaps and units, calibration save and restore, and every
//! fault the emulator injects.

use exohal_bno055::client::{Bno055Link, LinkPolicy};
use exohal_bno055::driver::{Bno055Imu, DriverConfig};
use exohal_bno055::emulator::{BodyHip, Emulator, EmulatorConfig, Faults, Motion, Swing, serve};
use exohal_bno055::mounting::{Mounting, SignedAxis};
use exohal_bno055::plugin::chip_mounting;
use exohal_bno055::registers::{OperatingMode, page0};
use exohal_bno055::sensor::{
    AngleUnit, Bno055, CalibrationProfile, OrientationOutput, SensorConfig,
};
use exohal_core::{ErrorKind, Imu, Leg};
use exohal_hal::BodyMotion;
use exohal_hal::transport::clock::RunClock;
use exohal_hal::transport::serial::{SerialLink, pty_pair};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// An emulator served on a new pseudo-terminal; stopped when dropped.
struct Served {
    path: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<std::io::Result<()>>>,
}

impl Drop for Served {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve_emulator(config: EmulatorConfig, motion: Box<dyn Motion>) -> Served {
    let (master, keep) = pty_pair().expect("pseudo-terminal");
    let path = master.slave_path().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let emulator = Emulator::new(config, motion);
    let s = stop.clone();
    let thread = std::thread::spawn(move || serve(master, keep, emulator, s));
    Served {
        path,
        stop,
        thread: Some(thread),
    }
}

/// An emulator with the default mounting holding the hip at 0.3 rad.
fn serve_holding(faults: &str, seed: u64) -> Served {
    serve_emulator(
        emulator_config(SensorConfig::default().mounting, faults, seed),
        Box::new(HOLD),
    )
}

const HOLD: Swing = Swing {
    offset_rad: 0.3,
    amplitude_rad: 0.0,
    frequency_hz: 0.0,
};

fn sensor_on(path: &str, config: SensorConfig) -> Bno055 {
    let link = SerialLink::open(path, 115_200).expect("open the emulator's port");
    Bno055::new(
        Bno055Link::new(Box::new(link), LinkPolicy::default()),
        config,
    )
}

fn emulator_config(mounting: Mounting, faults: &str, seed: u64) -> EmulatorConfig {
    EmulatorConfig {
        mounting,
        heading_rad: 1.1,
        seed,
        faults: faults.parse().expect("faults"),
        fault_clock: None,
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exohal-bno055-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn brings_up_and_reads_the_hip_angle() {
    let config = SensorConfig::default();
    let served = serve_emulator(emulator_config(config.mounting, "", 1), Box::new(HOLD));
    let mut sensor = sensor_on(&served.path, config);
    let started = Instant::now();
    let info = sensor.bring_up(None).expect("bring-up");
    let took = started.elapsed();
    assert_eq!(info.chip_id, 0xA0);
    assert_eq!(info.sensor_ids, [0xFB, 0x32, 0x0F]);
    assert_eq!(info.software_revision, 0x0311);
    assert!(info.self_test_passed());
    // The reset alone keeps the sensor deaf for 600 ms; bring-up waits it out.
    assert!(took >= Duration::from_millis(600), "bring-up took {took:?}");
    let link = sensor.link_mut();
    assert_eq!(
        link.read_u8(page0::OPR_MODE).unwrap(),
        OperatingMode::Imu as u8
    );
    assert_eq!(
        link.read_u8(page0::UNIT_SEL).unwrap(),
        0x06,
        "rad, rad/s, m/s², °C"
    );
    assert_eq!(
        link.read_u8(page0::SYS_STATUS).unwrap(),
        5,
        "fusion running"
    );
    let reading = sensor.read().expect("sample");
    assert!(
        (reading.hip_flexion_rad - 0.3).abs() < 2e-3,
        "{}",
        reading.hip_flexion_rad
    );
    assert!(reading.hip_velocity_rad_s.abs() < 1e-2);
    assert_eq!(reading.temperature_c, 25);
    assert_eq!(
        sensor.link().stats().retries,
        0,
        "a clean line needs no retries"
    );
}

#[test]
fn remapped_axes_euler_output_and_degrees_give_the_same_angle() {
    // The board sits rotated; the profile's remap and mounting describe it.
    let remap: [SignedAxis; 3] = ["+y", "-x", "+z"].map(|a| a.parse().unwrap());
    let reported = Mounting::new("+z".parse().unwrap(), "-y".parse().unwrap(), 0.1).unwrap();
    let chip = chip_mounting(remap, &reported, 0.1);
    let swing = Swing {
        offset_rad: 0.25,
        amplitude_rad: 0.45,
        frequency_hz: 1.5,
    };
    for (orientation, units) in [
        (OrientationOutput::Quaternion, AngleUnit::Radians),
        (OrientationOutput::Euler, AngleUnit::Degrees),
    ] {
        let served = serve_emulator(emulator_config(chip, "", 2), Box::new(swing));
        let config = SensorConfig {
            orientation,
            units,
            axis_remap: remap,
            mounting: reported,
            ..SensorConfig::default()
        };
        let mut sensor = sensor_on(&served.path, config);
        sensor.bring_up(None).expect("bring-up");
        let (mut low, mut high, mut fastest) = (f64::MAX, f64::MIN, 0.0f64);
        let until = Instant::now() + Duration::from_millis(1400);
        while Instant::now() < until {
            let r = sensor.read().expect("sample");
            low = low.min(r.hip_flexion_rad);
            high = high.max(r.hip_flexion_rad);
            fastest = fastest.max(r.hip_velocity_rad_s.abs());
            std::thread::sleep(Duration::from_millis(5));
        }
        let peak_rate = 0.45 * std::f64::consts::TAU * 1.5;
        assert!(
            (low - (0.25 - 0.45)).abs() < 0.03,
            "{orientation:?}: min {low}"
        );
        assert!(
            (high - (0.25 + 0.45)).abs() < 0.03,
            "{orientation:?}: max {high}"
        );
        assert!(
            (fastest - peak_rate).abs() < 0.1 * peak_rate,
            "{orientation:?}: peak rate {fastest} vs {peak_rate}"
        );
    }
}

fn driver(path: Option<String>, calibration_file: Option<PathBuf>, clock: RunClock) -> Bno055Imu {
    Bno055Imu::new(
        DriverConfig {
            section: "imu.left".into(),
            port: path,
            baud: 115_200,
            sensor: SensorConfig::default(),
            rate_hz: 100.0,
            calibration_file,
            policy: LinkPolicy {
                read_timeout: Duration::from_millis(20),
                ..LinkPolicy::default()
            },
            stale_after: Duration::from_millis(500),
            emulator: None,
        },
        clock,
    )
}

/// Samples the driver delivers in `window`, polled at 100 Hz like the
/// control loop; the first error ends the window.
fn collect(
    imu: &mut Bno055Imu,
    window: Duration,
) -> (
    Vec<exohal_core::ImuSample>,
    Option<exohal_core::DeviceError>,
) {
    let mut samples = Vec::new();
    let until = Instant::now() + window;
    while Instant::now() < until {
        match imu.read() {
            Ok(Some(s)) => samples.push(s),
            Ok(None) => {}
            Err(e) => return (samples, Some(e)),
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    (samples, None)
}

#[test]
fn the_driver_streams_on_its_own_thread_and_stamps_run_time() {
    let served = serve_holding("", 3);
    let clock = RunClock::new();
    let mut imu = driver(Some(served.path.clone()), None, clock.clone());
    imu.start().expect("start");
    clock.set_origin(exohal_hal::transport::clock::monotonic_ns());
    let (samples, error) = collect(&mut imu, Duration::from_secs(1));
    assert!(error.is_none(), "{error:?}");
    assert!(
        samples.len() >= 80,
        "{} samples in 1 s at 100 Hz polling",
        samples.len()
    );
    assert!(
        samples.windows(2).all(|w| w[1].t_ns > w[0].t_ns),
        "times increase"
    );
    let last = samples.last().unwrap();
    assert!(
        last.t_ns < 1_100_000_000,
        "run time, not boot time: {}",
        last.t_ns
    );
    assert!(
        samples
            .iter()
            .all(|s| (s.hip_flexion_rad - 0.3).abs() < 2e-3)
    );
    imu.stop().expect("stop");
    imu.stop().expect("stop twice");
}

#[test]
fn calibration_is_saved_when_complete_and_restored_at_start() {
    let dir = temp("calibration");
    let file = dir.join("left.toml");
    let seed = 4;
    let own = Emulator::new(
        emulator_config(SensorConfig::default().mounting, "", seed),
        Box::new(HOLD),
    )
    .own_profile();
    {
        let served = serve_holding("", seed);
        let mut imu = driver(
            Some(served.path.clone()),
            Some(file.clone()),
            RunClock::new(),
        );
        imu.start().expect("start");
        let (samples, error) = collect(&mut imu, Duration::from_millis(3500));
        assert!(error.is_none(), "{error:?}");
        let first = samples.first().unwrap().calibration;
        let last = samples.last().unwrap().calibration;
        assert!(
            first.system < 3,
            "a fresh sensor starts uncalibrated: {first:?}"
        );
        assert_eq!(
            (last.system, last.gyro, last.accel),
            (3, 3, 3),
            "calibrated after 3 s: {last:?}"
        );
        imu.stop().expect("stop saves the profile");
    }
    let saved = CalibrationProfile::load(&file).expect("saved profile");
    assert_eq!(
        saved.to_bytes(),
        own,
        "the file holds the sensor's 22 bytes"
    );
    // A fresh sensor restored from the file calibrates at once.
    let served = serve_holding("", seed);
    let mut imu = driver(
        Some(served.path.clone()),
        Some(file.clone()),
        RunClock::new(),
    );
    imu.start().expect("start with restore");
    let (samples, error) = collect(&mut imu, Duration::from_millis(600));
    assert!(error.is_none(), "{error:?}");
    let last = samples.last().unwrap().calibration;
    assert_eq!(
        (last.system, last.gyro, last.accel),
        (3, 3, 3),
        "restored: {last:?}"
    );
    imu.stop().unwrap();
    // A file that is not a profile is an error naming it.
    std::fs::write(&file, "accel_offset = 3\n").unwrap();
    let served = serve_holding("", seed);
    let e = driver(
        Some(served.path.clone()),
        Some(file.clone()),
        RunClock::new(),
    )
    .start()
    .unwrap_err();
    assert!(
        e.message.contains("left.toml") && e.message.contains("calibration"),
        "{e}"
    );
}

/// Runs the driver for `window` against an emulator with `faults`.
fn under_faults(
    faults: &str,
    window: Duration,
) -> (
    Vec<exohal_core::ImuSample>,
    Option<exohal_core::DeviceError>,
    exohal_bno055::client::LinkStats,
) {
    // Bring-up on a clean line (the faults start with the stream): the
    // emulator's faults apply from its first byte, so bring it up through
    // them too, as on a real noisy line.
    let served = serve_holding(faults, 5);
    let mut imu = driver(Some(served.path.clone()), None, RunClock::new());
    imu.start()
        .unwrap_or_else(|e| panic!("start under {faults}: {e}"));
    let (samples, error) = collect(&mut imu, window);
    let stats = imu.stats();
    let _ = imu.stop();
    (samples, error, stats)
}

#[test]
fn survives_dropped_replies() {
    let (samples, error, stats) = under_faults("drop=0.2", Duration::from_secs(1));
    assert!(error.is_none(), "{error:?}");
    assert!(samples.len() >= 50, "{} samples", samples.len());
    assert!(stats.timeouts > 0 && stats.retries > 0, "{stats:?}");
    assert!(
        samples
            .iter()
            .all(|s| (s.hip_flexion_rad - 0.3).abs() < 2e-3)
    );
}

#[test]
fn resynchronises_after_garbage() {
    let (samples, error, stats) = under_faults("garbage=0.3", Duration::from_secs(1));
    assert!(error.is_none(), "{error:?}");
    assert!(samples.len() >= 80, "{} samples", samples.len());
    assert!(stats.garbage_bytes > 0, "{stats:?}");
    assert!(
        samples
            .iter()
            .all(|s| (s.hip_flexion_rad - 0.3).abs() < 2e-3),
        "no corrupted sample got through"
    );
}

#[test]
fn retries_bus_over_run_bursts() {
    let (samples, error, stats) = under_faults("overrun=0.2:3", Duration::from_secs(1));
    assert!(error.is_none(), "{error:?}");
    assert!(samples.len() >= 70, "{} samples", samples.len());
    assert!(stats.overruns > 0, "{stats:?}");
}

#[test]
fn a_burst_longer_than_the_retries_is_an_error_naming_port_and_status() {
    let served = serve_holding("overrun=1:1", 6);
    let mut sensor = sensor_on(&served.path, SensorConfig::default());
    let e = sensor.link_mut().read_u8(page0::CHIP_ID).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Busy);
    assert!(e.message.contains(&served.path), "{e}");
    assert!(
        e.message.contains("BUS_OVER_RUN_ERROR") && e.message.contains("5 attempts"),
        "{e}"
    );
}

#[test]
fn tolerates_slow_replies_and_times_out_on_slower_ones() {
    let (samples, error, stats) = under_faults("slow=8", Duration::from_secs(1));
    assert!(error.is_none(), "{error:?}");
    assert!(
        samples.len() >= 50,
        "8 ms late replies still stream: {}",
        samples.len()
    );
    // A reply 8 ms late is inside the 20 ms read timeout: a driver that
    // waited less would time out on every request. The bound leaves room
    // for the scheduler, not the driver: on a loaded 2-core CI machine
    // one of 84 requests once saw its reply arrive after 20 ms.
    assert!(
        stats.timeouts * 20 <= stats.requests,
        "more than 5 % of 8 ms late replies timed out: {stats:?}"
    );
    // Replies later than the 20 ms read timeout time out; the late reply
    // then answers a resend of the same request, so the stream goes on,
    // slower, with every angle still right.
    let (samples, error, stats) = under_faults("slow=30:0.5", Duration::from_secs(1));
    assert!(error.is_none(), "{error:?}");
    assert!(stats.timeouts > 0, "{stats:?}");
    assert!(samples.len() >= 20, "{} samples", samples.len());
    assert!(
        samples
            .iter()
            .all(|s| (s.hip_flexion_rad - 0.3).abs() < 2e-3)
    );
}

#[test]
fn a_sensor_that_falls_silent_goes_stale_with_an_error_naming_the_port() {
    let (samples, error, stats) = under_faults("silent=1.5", Duration::from_secs(3));
    assert!(samples.len() >= 30, "streamed before: {}", samples.len());
    assert!(stats.timeouts >= 5, "{stats:?}");
    let e = error.expect("stale");
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(
        e.message.contains("no sample for") && e.message.contains("/dev/pts/"),
        "{e}"
    );
}

#[test]
fn a_disconnect_is_an_error_of_read_naming_the_port() {
    let (samples, error, _) = under_faults("disconnect=1.5", Duration::from_secs(3));
    assert!(
        samples.len() >= 30,
        "streamed before the hang-up: {}",
        samples.len()
    );
    let e = error.expect("the hang-up surfaces as an error");
    assert_eq!(e.kind, ErrorKind::Disconnected, "{e}");
    assert!(
        e.message.contains("/dev/pts/") && e.message.contains("bno055"),
        "{e}"
    );
}

#[test]
fn a_silent_port_times_out_with_a_wiring_hint() {
    let (master, keep) = pty_pair().unwrap();
    let mut sensor = sensor_on(master.slave_path(), SensorConfig::default());
    let started = Instant::now();
    let e = sensor.bring_up(None).unwrap_err();
    assert!(started.elapsed() < Duration::from_secs(2));
    assert_eq!(e.kind, ErrorKind::Timeout);
    assert!(
        e.message.contains(master.slave_path()) && e.message.contains("PS1"),
        "{e}"
    );
    drop(keep);
}

#[test]
fn a_chip_that_is_not_a_bno055_is_refused() {
    let (mut master, keep) = pty_pair().unwrap();
    let path = master.slave_path().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let fake = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        while !s.load(Ordering::Relaxed) {
            if let Ok(n) = master.read(&mut buf, Duration::from_millis(5))
                && n >= 4
                && buf[1] == 0x01
            {
                let _ = master.write_all(&[0xBB, 0x01, 0x55]);
            }
        }
        drop(keep);
    });
    let e = sensor_on(&path, SensorConfig::default())
        .bring_up(None)
        .unwrap_err();
    assert!(
        e.message.contains("0x55") && e.message.contains("not a BNO055"),
        "{e}"
    );
    stop.store(true, Ordering::Relaxed);
    fake.join().unwrap();
}

struct Still;
impl BodyMotion for Still {
    fn hip(&self, leg: Leg) -> (f64, f64) {
        (if leg == Leg::Left { 0.2 } else { -0.1 }, 0.0)
    }
}

#[test]
fn port_emulate_serves_its_own_emulator_following_the_body() {
    let clock = RunClock::new();
    let mut config = DriverConfig {
        section: "imu.right".into(),
        port: None,
        baud: 115_200,
        sensor: SensorConfig::default(),
        rate_hz: 100.0,
        calibration_file: None,
        policy: LinkPolicy::default(),
        stale_after: Duration::from_millis(500),
        emulator: None,
    };
    config.emulator = Some((
        emulator_config(SensorConfig::default().mounting, "", 8),
        BodyHip {
            body: Arc::new(Still),
            leg: Leg::Right,
        },
    ));
    let mut imu = Bno055Imu::new(config, clock);
    imu.start().expect("start on its emulator");
    assert!(imu.port().is_some_and(|p| p.starts_with("/dev/pts/")));
    let (samples, error) = collect(&mut imu, Duration::from_millis(300));
    assert!(error.is_none(), "{error:?}");
    assert!(
        samples
            .iter()
            .all(|s| (s.hip_flexion_rad + 0.1).abs() < 2e-3)
    );
    imu.stop().unwrap();
    // Stopped, it starts again on a fresh emulator.
    imu.start().expect("restart");
    let (samples, error) = collect(&mut imu, Duration::from_millis(300));
    assert!(error.is_none() && !samples.is_empty(), "{error:?}");
    imu.stop().unwrap();
}

#[test]
fn faults_parse_from_the_command_line_form() {
    let f = Faults::parse(&["drop=0.1".into(), "overrun=0.05:4".into()]).unwrap();
    assert_eq!((f.drop, f.overrun, f.overrun_burst), (0.1, 0.05, 4));
}
