//! Camera and classifier faults: wrappers of whatever device the profile
//! names, which from a fault's onset stall or corrupt frames, panic or
//! slow down ([`crate::plugin::fault`] says what a fault is).

use crate::plugin::Injection;
use crate::plugin::fault::onset;
use exohal_core::{Camera, Classification, Classifier, DeviceError, Frame};

/// A camera with `stall` and `corrupt` faults: from its onset, by each
/// frame's acquisition time (run time), frames stop, or come cut to half
/// their length.
pub struct FaultyCamera {
    inner: Box<dyn Camera + Send>,
    stall_ns: Option<u64>,
    corrupt_ns: Option<u64>,
}

impl FaultyCamera {
    /// Wraps `inner`; `faults` are the camera's.
    pub fn new(inner: Box<dyn Camera + Send>, faults: &[Injection]) -> Self {
        Self {
            inner,
            stall_ns: onset(faults, "stall"),
            corrupt_ns: onset(faults, "corrupt"),
        }
    }
}

impl Camera for FaultyCamera {
    fn start(&mut self) -> Result<(), DeviceError> {
        self.inner.start()
    }

    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        let Some(mut frame) = self.inner.read()? else {
            return Ok(None);
        };
        if self.stall_ns.is_some_and(|at| frame.t_ns >= at) {
            return Ok(None);
        }
        if self.corrupt_ns.is_some_and(|at| frame.t_ns >= at) {
            let half = frame.data.len() / 2;
            frame.data.truncate(half);
        }
        Ok(Some(frame))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.inner.stop()
    }
}

/// A classifier with `panic` and `slow` faults, from its onset by each
/// frame's acquisition time.
pub struct FaultyClassifier {
    inner: Box<dyn Classifier + Send>,
    panic_ns: Option<u64>,
    slow_ns: Option<u64>,
    slow_by: std::time::Duration,
}

impl FaultyClassifier {
    /// Wraps `inner`; `faults` are the classifier's; a slow answer takes
    /// `slow_by` (1.5 times the vote's staleness limit).
    pub fn new(
        inner: Box<dyn Classifier + Send>,
        faults: &[Injection],
        slow_by: std::time::Duration,
    ) -> Self {
        Self {
            inner,
            panic_ns: onset(faults, "panic"),
            slow_ns: onset(faults, "slow"),
            slow_by,
        }
    }
}

impl Classifier for FaultyClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        self.inner.start()
    }

    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        if self.panic_ns.is_some_and(|at| frame.t_ns >= at) {
            panic!(
                "injected fault classifier:panic on the frame at {} ns",
                frame.t_ns
            );
        }
        let answer = self.inner.classify(frame);
        if self.slow_ns.is_some_and(|at| frame.t_ns >= at) {
            std::thread::sleep(self.slow_by);
        }
        answer
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.inner.stop()
    }

    fn engine(&self) -> Option<exohal_core::ClassifierEngine> {
        self.inner.engine()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Frames(u64);
    impl Camera for Frames {
        fn start(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
        fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
            self.0 += 1;
            Ok(Some(Frame {
                t_ns: self.0 * 100_000_000,
                width: 2,
                height: 2,
                format: exohal_core::PixelFormat::Rgb8,
                data: vec![0; 12],
                truth: None,
                truth_changes: None,
            }))
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    #[test]
    fn camera_faults_start_at_their_onset_by_frame_time() {
        let corrupt = [Injection {
            kind: "corrupt".into(),
            at_ns: 300_000_000,
        }];
        let mut camera = FaultyCamera::new(Box::new(Frames(0)), &corrupt);
        let lengths: Vec<usize> = (0..4)
            .map(|_| camera.read().unwrap().unwrap().data.len())
            .collect();
        assert_eq!(lengths, [12, 12, 6, 6]);
        assert!(camera.read().unwrap().unwrap().check().is_err());
        let stall = [Injection {
            kind: "stall".into(),
            at_ns: 200_000_000,
        }];
        let mut camera = FaultyCamera::new(Box::new(Frames(0)), &stall);
        assert!(camera.read().unwrap().is_some());
        assert!(camera.read().unwrap().is_none());
        assert!(camera.read().unwrap().is_none());
    }
}
