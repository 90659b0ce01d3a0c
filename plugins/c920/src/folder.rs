//! A folder of JPEG or PNG images as a camera ([`FolderCamera`]): the
//! images of an [`ImageSet`] played at a rate on a thread of its own,
//! fitted to the classifier's input, each frame carrying its label as the
//! truth, so that classifiers and the whole controller run on one's own
//! photos.

use exohal_core::{Camera, DeviceError, ErrorKind, Frame, PixelFormat};
use exohal_frames::images::{ImageSet, load_fitted};
use exohal_frames::resize::Fitter;
use exohal_hal::RunClock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// How a [`FolderCamera`] plays its images.
#[derive(Clone, Debug, PartialEq)]
pub struct FolderConfig {
    /// Frames per second.
    pub fps: f64,
    /// Start again after the last image (else the camera stalls there).
    pub repeat: bool,
    /// Output size, pixels.
    pub width: u32,
    /// Height.
    pub height: u32,
}

#[derive(Default)]
struct Slot {
    latest: Option<Frame>,
    error: Option<DeviceError>,
    /// Files that did not decode, each said once by `read`.
    unsaid: std::collections::VecDeque<String>,
    bad: Vec<String>,
    played: u64,
}

/// A folder of images played as a camera.
pub struct FolderCamera {
    set: ImageSet,
    config: FolderConfig,
    clock: RunClock,
    slot: Arc<Mutex<Slot>>,
    running: Option<(Arc<AtomicBool>, JoinHandle<()>)>,
}

fn lock(slot: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    slot.lock().unwrap_or_else(|p| p.into_inner())
}

impl FolderCamera {
    /// A camera playing `set`, stamping frames on `clock`.
    pub fn new(set: ImageSet, config: FolderConfig, clock: RunClock) -> Self {
        Self {
            set,
            config,
            clock,
            slot: Arc::new(Mutex::new(Slot::default())),
            running: None,
        }
    }

    /// Files that did not decode so far (each reported once, then skipped).
    pub fn bad_files(&self) -> Vec<String> {
        lock(&self.slot).bad.clone()
    }
}

impl Camera for FolderCamera {
    fn start(&mut self) -> Result<(), DeviceError> {
        if self.running.is_some() {
            return Ok(());
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (set, config, clock, slot, flag) = (
            self.set.clone(),
            self.config.clone(),
            self.clock.clone(),
            self.slot.clone(),
            stop.clone(),
        );
        let thread = std::thread::Builder::new()
            .name("exohal-images".into())
            .spawn(move || {
                let period = Duration::from_secs_f64(1.0 / config.fps);
                let mut fitter = Fitter::new();
                let mut next = std::time::Instant::now();
                let mut i = 0usize;
                let mut skipped_in_a_row = 0usize;
                // Items that did not decode: skipped in later rounds.
                let mut undecodable = vec![false; set.items.len()];
                while !flag.load(Ordering::Relaxed) {
                    if i == set.items.len() {
                        if !config.repeat {
                            return;
                        }
                        i = 0;
                    }
                    let item = &set.items[i];
                    i += 1;
                    if undecodable[i - 1] {
                        skipped_in_a_row += 1;
                        if skipped_in_a_row >= set.items.len() {
                            return;
                        }
                        continue;
                    }
                    match load_fitted(&item.path, &mut fitter, config.width, config.height) {
                        Ok(data) => {
                            skipped_in_a_row = 0;
                            let now = std::time::Instant::now();
                            if next > now {
                                std::thread::sleep(next - now);
                            }
                            next += period;
                            let mut s = lock(&slot);
                            s.played += 1;
                            s.latest = Some(Frame {
                                t_ns: clock.now_ns(),
                                width: config.width,
                                height: config.height,
                                format: PixelFormat::Rgb8,
                                data,
                                truth: item.truth,
                                truth_changes: None,
                            });
                        }
                        Err(why) => {
                            let why = format!("{why}; skipped");
                            undecodable[i - 1] = true;
                            skipped_in_a_row += 1;
                            let mut s = lock(&slot);
                            if !s.bad.contains(&why) {
                                s.unsaid.push_back(why.clone());
                                s.bad.push(why);
                            }
                            if skipped_in_a_row >= set.items.len() {
                                // No image of the folder decodes: the camera
                                // has failed for good.
                                s.error = Some(DeviceError::new(
                                    ErrorKind::Other,
                                    format!(
                                        "{}: no image decodes: {}",
                                        set.root.display(),
                                        s.bad.join("; ")
                                    ),
                                ));
                                return;
                            }
                        }
                    }
                }
            })
            .map_err(|e| DeviceError::new(ErrorKind::Other, format!("image thread: {e}")))?;
        self.running = Some((stop, thread));
        Ok(())
    }

    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        let Ok(mut s) = self.slot.try_lock() else {
            return Ok(None);
        };
        // A file that did not decode, once: the run says it and goes on.
        if let Some(why) = s.unsaid.pop_front() {
            return Err(DeviceError::new(ErrorKind::BadFrame, why));
        }
        if let Some(e) = s.error.take() {
            return Err(e);
        }
        Ok(s.latest.take())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        if let Some((stop, thread)) = self.running.take() {
            stop.store(true, Ordering::Relaxed);
            let _ = thread.join();
        }
        Ok(())
    }
}

impl Drop for FolderCamera {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}
