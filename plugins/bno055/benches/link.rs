//! One sample over the UART, as the driver's reader thread does it: the
//! 34-byte read of GYR_DATA..CALIB_STAT from the emulator on a real
//! pseudo-terminal, whose replies take their 115200-baud byte time. Prints
//! the latency distribution of `Bno055::read` (request, reply, parse,
//! decode) and the share of the 10 ms period it takes, and the CPU cost of
//! parsing and decoding alone. `bench/bno055_link.sh` runs this beside
//! Adafruit's CircuitPython driver reading the same block.
//!
//!     cargo bench -p exohal-bno055 --bench link

use exohal_bno055::client::{Bno055Link, LinkPolicy};
use exohal_bno055::emulator::{Emulator, EmulatorConfig, Swing, serve};
use exohal_bno055::protocol::{Expect, parse_reply};
use exohal_bno055::sensor::{Bno055, SAMPLE_BLOCK_LEN, SensorConfig, decode_sample};
use exohal_hal::transport::serial::{SerialLink, pty_pair};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 * p).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn main() {
    let (master, keep) = pty_pair().expect("pseudo-terminal");
    let path = master.slave_path().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let emulator = Emulator::new(
        EmulatorConfig::default(),
        Box::new(Swing {
            offset_rad: 0.2,
            amplitude_rad: 0.5,
            frequency_hz: 1.0,
        }),
    );
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || serve(master, keep, emulator, stop))
    };
    let link = SerialLink::open(&path, 115_200).expect("open");
    let mut sensor = Bno055::new(
        Bno055Link::new(Box::new(link), LinkPolicy::default()),
        SensorConfig::default(),
    );
    sensor.bring_up(None).expect("bring-up");
    sensor.link_mut().reset_stats();
    let n = 1000;
    let mut latencies_ms = Vec::with_capacity(n);
    for _ in 0..n {
        let started = Instant::now();
        sensor.read().expect("sample");
        latencies_ms.push(started.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(2));
    }
    latencies_ms.sort_by(f64::total_cmp);
    let mean = latencies_ms.iter().sum::<f64>() / n as f64;
    // The emulator holds each reply for its bytes' time on the line (the
    // request's 4 bytes arrive at once over the pseudo-terminal).
    let line_ms = (2 + SAMPLE_BLOCK_LEN) as f64 * 10.0 / 115_200.0 * 1e3;
    println!("bno055 sample read over a pseudo-terminal at 115200 baud, {n} reads:");
    println!(
        "  latency mean {mean:.2} ms, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        percentile(&latencies_ms, 0.5),
        percentile(&latencies_ms, 0.99),
        latencies_ms[n - 1]
    );
    println!(
        "  of which the reply's line time (36 bytes at 10 bits): {line_ms:.2} ms; share of a 10 ms period: {:.0} %",
        mean / 10.0 * 100.0
    );
    println!("  link: {:?}", sensor.link().stats());
    stop.store(true, Ordering::Relaxed);
    drop(sensor);
    let _ = server.join();

    // The CPU side alone: parse a reply with garbage in front, decode it.
    let mut reply = vec![0x13, 0x55, 0xBB, SAMPLE_BLOCK_LEN as u8];
    let mut block = [0u8; SAMPLE_BLOCK_LEN];
    block[12..14].copy_from_slice(&16384i16.to_le_bytes()); // quaternion w = 1
    reply.extend_from_slice(&block);
    let config = SensorConfig::default();
    let rounds = 1_000_000;
    let started = Instant::now();
    let mut sum = 0.0;
    for _ in 0..rounds {
        if let exohal_bno055::protocol::Parsed::Reply {
            reply: exohal_bno055::protocol::Reply::Data(d),
            ..
        } = parse_reply(
            std::hint::black_box(&reply),
            Expect::Read(SAMPLE_BLOCK_LEN as u8),
        ) {
            let mut b = [0u8; SAMPLE_BLOCK_LEN];
            b.copy_from_slice(d);
            sum += decode_sample(&config, &b).hip_flexion_rad;
        }
    }
    let per_ns = started.elapsed().as_nanos() as f64 / rounds as f64;
    println!("parse + decode of one sample (CPU only): {per_ns:.0} ns ({sum:.0})");
}
