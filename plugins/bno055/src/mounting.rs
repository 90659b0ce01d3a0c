//! From the sensor's orientation to the thigh's sagittal hip angle.
//!
//! The thigh frame: x points to the walker's right, y forward, z up along
//! the thigh (knee to hip). Its orientation in the sensor's world frame (z
//! up) decomposes as heading about the vertical, then ab/adduction about the
//! thigh's forward axis, then flexion about its right axis (intrinsic
//! z-y'-x'', nalgebra's roll-pitch-yaw): the roll is the hip flexion angle,
//! positive when the knee moves forward, 0 with the thigh vertical. The
//! mounting says which sensor axes point up the thigh and forward; a
//! standing offset is subtracted so that upright standing reads 0.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::fmt;
use std::str::FromStr;

/// A sensor axis with a sign: `+x`, `-z`, ….
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SignedAxis {
    /// 0 for x, 1 for y, 2 for z.
    pub axis: usize,
    /// Whether it points the other way.
    pub negative: bool,
}

impl SignedAxis {
    /// Every signed axis.
    pub const ALL: [SignedAxis; 6] = [
        SignedAxis::new(0, false),
        SignedAxis::new(0, true),
        SignedAxis::new(1, false),
        SignedAxis::new(1, true),
        SignedAxis::new(2, false),
        SignedAxis::new(2, true),
    ];

    /// `axis` (0-2), negated or not.
    pub const fn new(axis: usize, negative: bool) -> Self {
        Self { axis, negative }
    }

    /// The unit vector.
    pub fn vector(self) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        v[self.axis] = if self.negative { -1.0 } else { 1.0 };
        v
    }
}

/// Why axes do not describe how a sensor sits.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AxisError {
    /// Not one of `+x -x +y -y +z -z`.
    #[error("{0:?} is not an axis: expected one of +x -x +y -y +z -z")]
    NotAnAxis(String),
    /// The up and forward axes are the same sensor axis.
    #[error("up axis {up} and forward axis {forward} must be different sensor axes")]
    SameAxis {
        /// Up the thigh.
        up: SignedAxis,
        /// Forward.
        forward: SignedAxis,
    },
    /// An axis remap that repeats an axis or mirrors the frame.
    #[error(
        "[{}, {}, {}] is not a rotation: name each of x, y, z once, with signs that keep the frame right-handed",
        .0[0], .0[1], .0[2]
    )]
    NotARotation([SignedAxis; 3]),
}

impl FromStr for SignedAxis {
    type Err = AxisError;
    fn from_str(s: &str) -> Result<Self, AxisError> {
        let not_an_axis = || AxisError::NotAnAxis(s.to_string());
        let (negative, name) = match s.trim().as_bytes() {
            [b'+', n] => (false, *n),
            [b'-', n] => (true, *n),
            [n] => (false, *n),
            _ => return Err(not_an_axis()),
        };
        let axis = match name.to_ascii_lowercase() {
            b'x' => 0,
            b'y' => 1,
            b'z' => 2,
            _ => return Err(not_an_axis()),
        };
        Ok(Self { axis, negative })
    }
}

impl fmt::Display for SignedAxis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sign = if self.negative { '-' } else { '+' };
        write!(f, "{sign}{}", ['x', 'y', 'z'][self.axis])
    }
}

/// How the sensor sits on the thigh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mounting {
    /// Rotation taking thigh-frame vectors to sensor-frame vectors.
    sensor_from_thigh: Rotation3<f64>,
    /// Subtracted from the flexion angle, rad.
    standing_offset_rad: f64,
}

impl Mounting {
    /// The mounting whose sensor axis `up` points up the thigh and `forward`
    /// points forward; `standing_offset_rad` is what the sensor reads when
    /// the wearer stands upright.
    pub fn new(
        up: SignedAxis,
        forward: SignedAxis,
        standing_offset_rad: f64,
    ) -> Result<Self, AxisError> {
        if up.axis == forward.axis {
            return Err(AxisError::SameAxis { up, forward });
        }
        let (up, forward) = (up.vector(), forward.vector());
        let right = forward.cross(&up);
        let matrix = Matrix3::from_columns(&[right, forward, up]);
        Ok(Self {
            sensor_from_thigh: Rotation3::from_matrix_unchecked(matrix),
            standing_offset_rad,
        })
    }

    /// The mounting whose rotation from thigh to sensor frame is
    /// `sensor_from_thigh`.
    pub fn from_rotation(sensor_from_thigh: Rotation3<f64>, standing_offset_rad: f64) -> Self {
        Self {
            sensor_from_thigh,
            standing_offset_rad,
        }
    }

    /// Rotation taking thigh-frame vectors to sensor-frame vectors.
    pub fn sensor_from_thigh(&self) -> Rotation3<f64> {
        self.sensor_from_thigh
    }

    /// The standing offset, rad.
    pub fn standing_offset_rad(&self) -> f64 {
        self.standing_offset_rad
    }

    /// The hip flexion angle, rad, of a sensor whose orientation is
    /// `world_from_sensor` (the fusion's quaternion).
    pub fn hip_flexion_rad(&self, world_from_sensor: &UnitQuaternion<f64>) -> f64 {
        let world_from_thigh = world_from_sensor.to_rotation_matrix() * self.sensor_from_thigh;
        let (flexion, _abduction, _heading) = world_from_thigh.euler_angles();
        flexion - self.standing_offset_rad
    }

    /// The hip flexion velocity, rad/s, from the gyroscope's angular rate in
    /// the sensor frame: its component about the thigh's right axis.
    pub fn hip_velocity_rad_s(&self, gyro_sensor_rad_s: &Vector3<f64>) -> f64 {
        (self.sensor_from_thigh.inverse() * gyro_sensor_rad_s).x
    }

    /// The sensor orientation of a thigh at `flexion_rad` (before the
    /// standing offset), `abduction_rad` and `heading_rad`: what an emulator
    /// reports.
    pub fn world_from_sensor(
        &self,
        flexion_rad: f64,
        abduction_rad: f64,
        heading_rad: f64,
    ) -> UnitQuaternion<f64> {
        let world_from_thigh =
            Rotation3::from_euler_angles(flexion_rad, abduction_rad, heading_rad);
        UnitQuaternion::from_rotation_matrix(&(world_from_thigh * self.sensor_from_thigh.inverse()))
    }
}

/// The orientation the BNO055 reports as Euler angles (heading, roll,
/// pitch, rad) in the Windows convention, as a quaternion. The datasheet
/// (§3.6.5.4, Table 3-13) gives heading 0-360° turning clockwise, roll ±90°
/// and pitch ±180°, which is the intrinsic z-y'-x'' sequence with heading
/// negated: R = Rz(−heading)·Ry(roll)·Rx(pitch). The quaternion output has
/// no such ambiguity and is the default.
pub fn euler_to_quaternion(heading_rad: f64, roll_rad: f64, pitch_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(pitch_rad, roll_rad, -heading_rad)
}

/// The inverse of [`euler_to_quaternion`]: (heading in [0, 2π), roll,
/// pitch), rad.
pub fn quaternion_to_euler(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    let (pitch, roll, yaw) = q.euler_angles();
    ((-yaw).rem_euclid(std::f64::consts::TAU), roll, pitch)
}

/// The mounting of the emulated profile and the default of the driver:
/// sensor −x up the thigh, +z forward (the board flat on the front of the
/// thigh, its x axis pointing to the knee).
pub fn default_mounting() -> Mounting {
    Mounting::new(SignedAxis::new(0, true), SignedAxis::new(2, false), 0.0)
        .unwrap_or_else(|_| unreachable!("different axes"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn axis_pair() -> impl Strategy<Value = (SignedAxis, SignedAxis)> {
        (0..6usize, 0..6usize)
            .prop_filter("different axes", |(a, b)| {
                SignedAxis::ALL[*a].axis != SignedAxis::ALL[*b].axis
            })
            .prop_map(|(a, b)| (SignedAxis::ALL[a], SignedAxis::ALL[b]))
    }

    #[test]
    fn axes_parse_and_print() {
        for a in SignedAxis::ALL {
            assert_eq!(a.to_string().parse::<SignedAxis>(), Ok(a));
        }
        assert_eq!("y".parse::<SignedAxis>(), Ok(SignedAxis::new(1, false)));
        assert_eq!(
            "+w".parse::<SignedAxis>(),
            Err(AxisError::NotAnAxis("+w".into()))
        );
        assert!(matches!(
            Mounting::new(SignedAxis::new(0, false), SignedAxis::new(0, true), 0.0),
            Err(AxisError::SameAxis { .. })
        ));
    }

    #[test]
    fn a_flat_sensor_on_a_standing_thigh() {
        // Sensor z up the thigh, y forward: identity mounting.
        let m = Mounting::new("+z".parse().unwrap(), "+y".parse().unwrap(), 0.0).unwrap();
        assert!(m.hip_flexion_rad(&UnitQuaternion::identity()).abs() < 1e-12);
        // Flexion is a rotation about the right axis (+x) moving the knee forward.
        let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.5);
        assert!((m.hip_flexion_rad(&q) - 0.5).abs() < 1e-12);
        let knee = q * Vector3::new(0.0, 0.0, -1.0);
        assert!(knee.y > 0.0, "the knee moved forward");
    }

    proptest! {
        /// For every mounting and pose, the angle recovered from the sensor's
        /// orientation is the thigh's flexion, whatever the heading and a
        /// moderate abduction; and the gyro's rate about the right axis is
        /// the flexion velocity.
        #[test]
        fn the_hip_angle_is_recovered_for_random_mountings_and_poses(
            (up, forward) in axis_pair(),
            flexion in -0.8f64..1.5,
            abduction in -0.4f64..0.4,
            heading in -3.1f64..3.1,
            offset in -0.3f64..0.3,
            rate in -8.0f64..8.0,
        ) {
            let m = Mounting::new(up, forward, offset).unwrap();
            let q = m.world_from_sensor(flexion, abduction, heading);
            let angle = m.hip_flexion_rad(&q);
            prop_assert!((angle - (flexion - offset)).abs() < 1e-9, "{angle} vs {}", flexion - offset);
            // The same through the BNO055's Euler output.
            let (h, r, p) = quaternion_to_euler(&q);
            let via_euler = m.hip_flexion_rad(&euler_to_quaternion(h, r, p));
            prop_assert!((via_euler - angle).abs() < 1e-9);
            let gyro = m.sensor_from_thigh() * Vector3::new(rate, 0.0, 0.0);
            prop_assert!((m.hip_velocity_rad_s(&gyro) - rate).abs() < 1e-9);
        }
    }
}
