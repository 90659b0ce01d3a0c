//! The set of devices one run drives.

use exohal_core::{Camera, Classifier, Imu, Motor};

/// Every device of the exosuit, as the profile chose them.
pub struct Devices {
    /// The belt camera.
    pub camera: Box<dyn Camera + Send>,
    /// The terrain classifier.
    pub classifier: Box<dyn Classifier + Send>,
    /// Thigh IMUs, left then right.
    pub imu: [Box<dyn Imu + Send>; 2],
    /// Motors, left then right.
    pub motor: [Box<dyn Motor + Send>; 2],
}
