//! Emulated AK60-6 drives on an [`InProcessBus`]: each runs on a thread of
//! its own with its own endpoint, receiving frames, advancing its dynamics
//! and uploading its feedback, as a drive on a real bus does. The driver
//! talks to them through the same [`CanTransport`] the socketcan and slcan
//! transports implement.

use crate::emulator::Ak60Emulator;
use crate::faults::{DriveFaults, FaultTimeline};
use exohal_core::DeviceError;
use exohal_hal::RunClock;
use exohal_hal::transport::can::CanFrame;
use exohal_hal::transport::can_bus::{CanTransport, InProcessBus};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One emulated drive on a bus; dropping it takes the drive off the bus.
pub struct EmulatedDrive {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl EmulatedDrive {
    /// Puts `drive` on `bus`, suffering `faults` at their times on
    /// `clock` (the run's: a fault at 5 s comes 5 s into the run, however
    /// long the devices took to start); `seed` draws lost frames.
    pub fn spawn(
        bus: &InProcessBus,
        mut drive: Ak60Emulator,
        faults: DriveFaults,
        seed: u64,
        clock: RunClock,
    ) -> std::io::Result<Self> {
        let mut endpoint = bus.endpoint();
        let bus = bus.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("exohal-ak60-emulator".into())
                .spawn(move || {
                    exohal_hal::run::real_time::raise_this_thread(
                        exohal_hal::run::real_time::EMULATOR_THREAD_PRIORITY,
                    );
                    let started = Instant::now();
                    let mut timeline = FaultTimeline::new(faults, seed);
                    let mut bus_off = false;
                    while !stop.load(Ordering::Relaxed) {
                        let now = started.elapsed().as_nanos() as u64;
                        let effects = timeline.apply(&mut drive, clock.running_ns());
                        if effects.bus_off && !bus_off {
                            bus_off = true;
                            bus.set_bus_off(true);
                        }
                        let mut out: Vec<CanFrame> = drive.advance(now);
                        match endpoint.recv(Duration::from_millis(1)) {
                            Ok(Some(frame)) => {
                                let now = started.elapsed().as_nanos() as u64;
                                out.extend(drive.receive(&frame, now));
                            }
                            Ok(None) => {}
                            // Bus-off: nothing to receive; wait it out.
                            Err(_) => std::thread::sleep(Duration::from_millis(1)),
                        }
                        if effects.silent {
                            continue;
                        }
                        for frame in out {
                            if !timeline.drops_frame() {
                                let _ = endpoint.send(&frame);
                            }
                        }
                    }
                })?
        };
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for EmulatedDrive {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A bus endpoint that keeps an emulated drive on the bus while it (or a
/// clone of it) lives: the transport a driver of an emulated motor gets.
pub struct WithEmulatedDrive {
    endpoint: Box<dyn CanTransport>,
    drive: Arc<EmulatedDrive>,
}

impl WithEmulatedDrive {
    /// `endpoint`, keeping `drive` alive.
    pub fn new(endpoint: Box<dyn CanTransport>, drive: EmulatedDrive) -> Self {
        Self {
            endpoint,
            drive: Arc::new(drive),
        }
    }
}

impl CanTransport for WithEmulatedDrive {
    fn name(&self) -> &str {
        self.endpoint.name()
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), DeviceError> {
        self.endpoint.send(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, DeviceError> {
        self.endpoint.recv(timeout)
    }

    fn try_clone(&self) -> Result<Box<dyn CanTransport>, DeviceError> {
        Ok(Box::new(WithEmulatedDrive {
            endpoint: self.endpoint.try_clone()?,
            drive: self.drive.clone(),
        }))
    }
}
