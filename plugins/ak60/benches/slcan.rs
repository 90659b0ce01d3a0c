//! One legacy-MIT command and its reply over an slcan adapter, as the
//! driver does it each tick: our `SlcanLink` (send, then the receiving
//! side waits for the reply) against an emulated AK60-6 behind an emulated
//! LAWICEL adapter on a real pseudo-terminal. Prints the round trip's
//! latency distribution and the share of the 10 ms tick it takes, and the
//! CPU cost of encoding a command and classifying a reply.
//! `bench/ak60_slcan.sh` runs this beside python-can's slcan interface
//! doing the same exchange.
//!
//!     cargo bench -p exohal-ak60 --bench slcan

use exohal_ak60::driver::{DriverConfig, classify, command_frame};
use exohal_ak60::emulator::{Ak60Emulator, EmulatorConfig};
use exohal_ak60::faults::DriveFaults;
use exohal_ak60::firmware::Firmware;
use exohal_ak60::mit::{MitRanges, Special, encode_special};
use exohal_ak60::slcan_server::serve;
use exohal_core::MotorCommand;
use exohal_hal::transport::can_bus::CanTransport;
use exohal_hal::transport::serial::{SerialLink, pty_pair};
use exohal_hal::transport::slcan::SlcanLink;
use std::hint::black_box;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 * p).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn main() {
    let rounds: usize = std::env::var("EXOHAL_BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    let (master, keep) = pty_pair().expect("pseudo-terminal");
    let path = master.slave_path().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let drive = Ak60Emulator::new(EmulatorConfig {
        driver_id: 1,
        firmware: Firmware::MitLegacy,
        ..EmulatorConfig::default()
    });
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || serve(master, keep, drive, DriveFaults::default(), 1, stop))
    };
    let link = SerialLink::open(&path, 115_200).expect("open");
    let mut bus = SlcanLink::open(Box::new(link), 1_000_000).expect("slcan");
    let config = DriverConfig {
        firmware: Firmware::MitLegacy,
        ranges: MitRanges::DRIVER_MANUAL_V1_0_18,
        ..DriverConfig::servo("bench", 1)
    };
    let command = command_frame(
        MotorCommand::Velocity {
            velocity_rad_s: 0.5,
        },
        &config,
    )
    .unwrap();
    bus.send(&encode_special(1, Special::Enter)).unwrap();
    while bus.recv(Duration::from_millis(50)).unwrap().is_some() {}

    let mut latency_ms = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let t = Instant::now();
        bus.send(&command).unwrap();
        loop {
            let frame = bus
                .recv(Duration::from_millis(100))
                .unwrap()
                .expect("a reply within 100 ms");
            if matches!(
                classify(&frame, &config),
                exohal_ak60::driver::Received::Feedback(_)
            ) {
                break;
            }
        }
        latency_ms.push(t.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(1));
    }
    bus.send(&command_frame(MotorCommand::Release, &config).unwrap())
        .unwrap();
    bus.send(&encode_special(1, Special::Exit)).unwrap();
    latency_ms.sort_by(f64::total_cmp);
    let mean = latency_ms.iter().sum::<f64>() / rounds as f64;
    println!(
        "{rounds} command/reply round trips over slcan on a pseudo-terminal: mean {mean:.3} ms, p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({:.1} % of a 10 ms tick at p99)",
        percentile(&latency_ms, 0.5),
        percentile(&latency_ms, 0.99),
        latency_ms[rounds - 1],
        percentile(&latency_ms, 0.99) * 10.0
    );

    // The CPU cost of what the control thread and the receiving thread do
    // per frame.
    let reply = {
        let mut d = Ak60Emulator::new(EmulatorConfig {
            firmware: Firmware::MitLegacy,
            ..EmulatorConfig::default()
        });
        d.receive(&encode_special(1, Special::Enter), 0)[0]
    };
    let n = 1_000_000;
    let t = Instant::now();
    for i in 0..n {
        let v = (i % 100) as f64 * 0.1;
        black_box(command_frame(
            black_box(MotorCommand::Velocity { velocity_rad_s: v }),
            &config,
        ));
    }
    let encode_ns = t.elapsed().as_nanos() as f64 / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        black_box(classify(black_box(&reply), &config));
    }
    let classify_ns = t.elapsed().as_nanos() as f64 / n as f64;
    println!("encode a command: {encode_ns:.0} ns; classify a reply: {classify_ns:.0} ns");
    stop.store(true, Ordering::Relaxed);
    let _ = server.join();
}
