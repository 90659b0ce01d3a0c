//! The body of the fuzz target `controller_tick`: the controller's tick fed
//! an arbitrary stream of inputs, time stamps included (a sample stamped
//! near `u64::MAX` once hung the loop for good).
//!
//! The body must return normally for any input, and every tick must
//! return: `fuzz/` runs it with libFuzzer's `-timeout`, so a tick that
//! does not return is a crash. `fuzz/fuzz_targets/controller_tick.rs` is a
//! one-line wrapper; this crate's tests replay the committed corpus through
//! it (`exohal_testkit::replay_fuzz_corpus`). Compiled for tests and under
//! the `fuzzing` feature only, never into the shipped library.

use crate::{
    CalibrationStatus, Classification, Controller, ControllerConfig, ImuSample, MotorCommand,
    MotorFault, MotorState, Terrain, TickInput,
};

/// The input read as little-endian fields; once it runs out, zeros.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    /// A time near `t`: an offset within ±2 s, or (one in four) any `u64`.
    fn time(&mut self, t: u64) -> u64 {
        match self.u8() % 4 {
            0 => self.u64(),
            _ => t.saturating_add_signed(i64::from(self.i32())),
        }
    }
    /// An angle or speed: small and plausible, or (one in four) any bits.
    fn value(&mut self) -> f64 {
        match self.u8() % 4 {
            0 => self.f64(),
            _ => f64::from(self.i32()) * 1e-9,
        }
    }
}

/// Target `controller_tick`: ticks of an arbitrary stream. Each tick reads
/// a step of time (any `u64` one time in eight), which samples and
/// feedback arrive, their stamps and values, classifications, and whether
/// the operator arms or reports a fault. Every command stays within the
/// PID's limit, every phase in [0, 2π), the safety scale in [0, 1].
pub fn controller_tick(data: &[u8]) {
    let config = ControllerConfig::default();
    let limit = config.pid.output_limit_rad_s;
    let Ok(mut controller) = Controller::new(config) else {
        return;
    };
    let mut bytes = Bytes(data);
    let mut t: u64 = 1_000_000_000;
    let mut classifications = [Classification {
        t_ns: 0,
        terrain: Terrain::LevelGround,
        confidence: 0.0,
        probabilities: [0.0; 3],
    }; 4];
    for _ in 0..4096 {
        if bytes.0.is_empty() {
            break;
        }
        let flags = bytes.u8();
        t = if flags & 0x80 != 0 && bytes.u8() % 8 == 0 {
            bytes.u64()
        } else {
            t.saturating_add(u64::from(bytes.u8()) * 1_000_000)
        };
        let mut imu = [None; 2];
        let mut motor = [None; 2];
        for leg in 0..2 {
            if flags & (1 << leg) != 0 {
                let calibration = bytes.u8();
                imu[leg] = Some(ImuSample {
                    t_ns: bytes.time(t),
                    hip_flexion_rad: bytes.value(),
                    hip_velocity_rad_s: bytes.value(),
                    calibration: CalibrationStatus {
                        system: calibration & 3,
                        gyro: (calibration >> 2) & 3,
                        accel: (calibration >> 4) & 3,
                        mag: calibration >> 6,
                    },
                });
            }
            if flags & (4 << leg) != 0 {
                motor[leg] = Some(MotorState {
                    t_ns: bytes.time(t),
                    position_rad: bytes.value(),
                    velocity_rad_s: bytes.value(),
                    current_a: bytes.value(),
                    temperature_c: bytes.value() * 1e9,
                    fault: MotorFault::from_code(bytes.u8() % 9),
                });
            }
        }
        let count = usize::from((flags >> 4) & 3);
        for c in classifications.iter_mut().take(count) {
            let confidence = f32::from_le_bytes(bytes.take());
            *c = Classification {
                t_ns: bytes.time(t),
                terrain: Terrain::ALL[usize::from(bytes.u8()) % Terrain::COUNT],
                confidence,
                probabilities: [confidence; 3],
            };
        }
        match bytes.u8() % 16 {
            0 => {
                let _ = controller.arm();
            }
            1 => controller.report_external_fault(),
            _ => {}
        }
        let out = controller.tick(&TickInput {
            t_ns: t,
            imu,
            motor,
            classifications: &classifications[..count],
        });
        for command in &out.commands {
            if let MotorCommand::Velocity { velocity_rad_s } = command {
                assert!(
                    velocity_rad_s.is_finite() && velocity_rad_s.abs() <= limit,
                    "{command:?}"
                );
            }
        }
        for leg in &out.legs {
            assert!((0.0..std::f64::consts::TAU).contains(&leg.phase_rad));
        }
        assert!((0.0..=1.0).contains(&out.safety.scale));
    }
}

/// A fuzz target's body.
pub type Body = fn(&[u8]);

/// The bodies here, by target name.
pub const TARGETS: &[(&str, Body)] = &[("controller_tick", controller_tick)];

#[cfg(test)]
mod tests {
    #[test]
    fn the_committed_fuzz_corpus_replays() {
        exohal_testkit::replay_fuzz_corpus(super::TARGETS);
    }

    /// The input that hung the loop: a left sample at the tick, then one
    /// stamped `u64::MAX`.
    #[test]
    fn a_sample_at_the_end_of_time_returns() {
        // Flags (left IMU), 10 ms, calibration, a stamp at offset 0, an
        // angle and a speed of 0, no classification, no operator action.
        let mut input = vec![0x01u8, 10, 0xFF, 1, 0, 0, 0, 0];
        input.extend_from_slice(&[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2]);
        // The same with the stamp given whole: u64::MAX.
        input.extend_from_slice(&[0x01, 10, 0xFF, 0]);
        input.extend_from_slice(&u64::MAX.to_le_bytes());
        input.extend_from_slice(&[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2]);
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            super::controller_tick(&input);
            let _ = done.send(());
        });
        finished
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("a tick did not return");
    }
}
