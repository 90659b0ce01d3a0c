//! One BNO055: bring-up, configuration and sampling over a [`Bno055Link`].

use crate::client::{Bno055Link, LinkPolicy};
use crate::mounting::default_mounting;
use crate::mounting::{Mounting, SignedAxis, euler_to_quaternion};
use crate::registers::{
    CALIBRATION_PROFILE_LEN, CHIP_ID_VALUE, OperatingMode, SystemStatus, page0, scale, sys_trigger,
    system_error_name, timing, unit_sel,
};
use crate::remap::{IDENTITY_REMAP, remap_registers};
use exohal_core::{CalibrationStatus, DeviceError, ErrorKind};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::thread::sleep;
use std::time::{Duration, Instant};

/// The fusion mode the sensor runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FusionMode {
    /// NDOF: accelerometer, gyroscope and magnetometer; absolute heading.
    Ndof,
    /// IMU: accelerometer and gyroscope only; immune to magnetic
    /// disturbance (motors, steel stairs), relative heading. The hip angle
    /// needs no heading, so this is the default.
    Imu,
}

impl FusionMode {
    /// Whether `c` is a full calibration for this mode: system, gyroscope
    /// and accelerometer at 3, and the magnetometer too when the fusion
    /// uses it (what is worth saving as a calibration profile).
    pub fn fully_calibrated(self, c: CalibrationStatus) -> bool {
        let mag_ok = c.mag == 3 || self == FusionMode::Imu;
        c.system == 3 && c.gyro == 3 && c.accel == 3 && mag_ok
    }

    /// The OPR_MODE value.
    pub fn operating_mode(self) -> OperatingMode {
        match self {
            FusionMode::Ndof => OperatingMode::Ndof,
            FusionMode::Imu => OperatingMode::Imu,
        }
    }
}

/// Which fusion output gives the orientation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OrientationOutput {
    /// The quaternion (QUA_DATA): no convention to get wrong.
    Quaternion,
    /// The Euler angles (EUL_DATA), Windows convention.
    Euler,
}

/// The unit of the Euler and angular-rate outputs (UNIT_SEL bits 1 and 2);
/// the driver converts either to SI.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleUnit {
    /// Radians and rad/s (900 LSB per unit).
    Radians,
    /// Degrees and °/s (16 LSB per unit).
    Degrees,
}

/// How the sensor is set up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorConfig {
    /// Fusion mode.
    pub fusion: FusionMode,
    /// Orientation output used for the hip angle.
    pub orientation: OrientationOutput,
    /// Units selected on the sensor.
    pub units: AngleUnit,
    /// Reported axes X, Y, Z as signed chip axes (AXIS_MAP_CONFIG/SIGN).
    pub axis_remap: [SignedAxis; 3],
    /// How the sensor sits on the thigh, in reported axes.
    pub mounting: Mounting,
    /// Use the board's 32 kHz crystal.
    pub external_crystal: bool,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            fusion: FusionMode::Imu,
            orientation: OrientationOutput::Quaternion,
            units: AngleUnit::Radians,
            axis_remap: IDENTITY_REMAP,
            mounting: default_mounting(),
            external_crystal: false,
        }
    }
}

/// What the sensor says about itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ChipInfo {
    /// CHIP_ID (0xA0).
    pub chip_id: u8,
    /// Accelerometer, magnetometer and gyroscope ids (0xFB, 0x32, 0x0F).
    pub sensor_ids: [u8; 3],
    /// Firmware revision (SW_REV_ID), e.g. 0x0311.
    pub software_revision: u16,
    /// Bootloader revision.
    pub bootloader_revision: u8,
    /// ST_RESULT: bit 0 accelerometer, 1 magnetometer, 2 gyroscope, 3 MCU
    /// (1 = passed).
    pub self_test: u8,
}

impl ChipInfo {
    /// Whether every power-on self-test passed.
    pub fn self_test_passed(&self) -> bool {
        self.self_test & 0x0F == 0x0F
    }

    /// The parts whose self-test failed.
    pub fn failed_parts(&self) -> Vec<&'static str> {
        [
            "accelerometer",
            "magnetometer",
            "gyroscope",
            "microcontroller",
        ]
        .into_iter()
        .enumerate()
        .filter(|(i, _)| self.self_test & (1 << i) == 0)
        .map(|(_, n)| n)
        .collect()
    }
}

/// One sample of the fusion output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Orientation, world from sensor (reported axes).
    pub orientation: UnitQuaternion<f64>,
    /// The Euler output: heading, roll, pitch, rad.
    pub euler_rad: [f64; 3],
    /// Angular rate in reported axes, rad/s.
    pub gyro_rad_s: Vector3<f64>,
    /// Temperature, °C.
    pub temperature_c: i8,
    /// Calibration status.
    pub calibration: CalibrationStatus,
    /// The thigh's hip flexion angle, rad.
    pub hip_flexion_rad: f64,
    /// Its velocity, rad/s.
    pub hip_velocity_rad_s: f64,
}

/// The 22-byte calibration profile, as offsets and radii.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationProfile {
    /// Accelerometer offsets x, y, z (LSB of the selected range).
    pub accel_offset: [i16; 3],
    /// Magnetometer offsets x, y, z (1/16 µT).
    pub mag_offset: [i16; 3],
    /// Gyroscope offsets x, y, z (1/16 °/s).
    pub gyro_offset: [i16; 3],
    /// Accelerometer radius.
    pub accel_radius: i16,
    /// Magnetometer radius.
    pub mag_radius: i16,
}

impl CalibrationProfile {
    /// The profile in registers 0x55-0x6A.
    pub fn from_bytes(b: &[u8; CALIBRATION_PROFILE_LEN]) -> Self {
        let v = |i: usize| i16::from_le_bytes([b[2 * i], b[2 * i + 1]]);
        Self {
            accel_offset: [v(0), v(1), v(2)],
            mag_offset: [v(3), v(4), v(5)],
            gyro_offset: [v(6), v(7), v(8)],
            accel_radius: v(9),
            mag_radius: v(10),
        }
    }

    /// The register bytes.
    pub fn to_bytes(&self) -> [u8; CALIBRATION_PROFILE_LEN] {
        let values = [
            self.accel_offset[0],
            self.accel_offset[1],
            self.accel_offset[2],
            self.mag_offset[0],
            self.mag_offset[1],
            self.mag_offset[2],
            self.gyro_offset[0],
            self.gyro_offset[1],
            self.gyro_offset[2],
            self.accel_radius,
            self.mag_radius,
        ];
        let mut out = [0u8; CALIBRATION_PROFILE_LEN];
        for (i, v) in values.iter().enumerate() {
            out[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads a profile saved by [`CalibrationProfile::save`].
    pub fn load(path: &Path) -> Result<Self, CalibrationFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationFileError::Io {
            path: path.to_path_buf(),
            doing: "cannot read the calibration profile",
            source,
        })?;
        toml::from_str(&text).map_err(|e| CalibrationFileError::Format {
            path: path.to_path_buf(),
            why: e.message().to_string(),
        })
    }

    /// Writes the profile to `path` (through a temporary file, so that a
    /// crash never leaves half a profile).
    pub fn save(&self, path: &Path, note: &str) -> Result<(), CalibrationFileError> {
        // Eleven integers: TOML writes them whatever their values.
        let body = toml::to_string(self).map_err(|e| CalibrationFileError::Format {
            path: path.to_path_buf(),
            why: e.to_string(),
        })?;
        let text = format!(
            "# BNO055 calibration profile (registers 0x55-0x6A), {note}.\n# Restored at start-up in CONFIG mode; delete it to calibrate afresh.\n{body}"
        );
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| CalibrationFileError::Io {
                path: dir.to_path_buf(),
                doing: "cannot create the folder for the calibration profile",
                source,
            })?;
        }
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(|source| CalibrationFileError::Io {
                path: path.to_path_buf(),
                doing: "cannot save the calibration profile",
                source,
            })
    }
}

/// Why a calibration profile file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationFileError {
    /// The file (or its folder) could not be read or written.
    #[error("{}: {doing}: {source}", .path.display())]
    Io {
        /// The file or folder.
        path: std::path::PathBuf,
        /// What was being done.
        doing: &'static str,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A file that is not a calibration profile.
    #[error("{}: not a BNO055 calibration profile: {why}", .path.display())]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// The TOML reader's reason.
        why: String,
    },
}

/// Block of registers one sample reads: GYR (0x14) to CALIB_STAT (0x35).
const SAMPLE_START: u8 = page0::GYR_DATA;
/// The length of one sample block.
pub const SAMPLE_BLOCK_LEN: usize = (page0::CALIB_STAT - page0::GYR_DATA + 1) as usize;

fn i16_at(block: &[u8], reg: u8, index: usize) -> f64 {
    let at = (reg - SAMPLE_START) as usize + 2 * index;
    i16::from_le_bytes([block[at], block[at + 1]]) as f64
}

fn quaternion_norm(block: &[u8; SAMPLE_BLOCK_LEN]) -> f64 {
    let q = [0, 1, 2, 3].map(|i| i16_at(block, page0::QUA_DATA, i) / scale::QUATERNION_LSB);
    q.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Decodes CALIB_STAT.
pub fn calibration_status(byte: u8) -> CalibrationStatus {
    CalibrationStatus {
        system: (byte >> 6) & 3,
        gyro: (byte >> 4) & 3,
        accel: (byte >> 2) & 3,
        mag: byte & 3,
    }
}

/// A BNO055 on a link.
pub struct Bno055 {
    link: Bno055Link,
    config: SensorConfig,
    mode: OperatingMode,
}

impl Bno055 {
    /// A sensor behind `link`, to be set up as `config` says.
    pub fn new(link: Bno055Link, config: SensorConfig) -> Self {
        Self {
            link,
            config,
            mode: OperatingMode::Config,
        }
    }

    /// The link (statistics, port name).
    pub fn link(&self) -> &Bno055Link {
        &self.link
    }

    /// The link, to change its policy.
    pub fn link_mut(&mut self) -> &mut Bno055Link {
        &mut self.link
    }

    /// The configuration.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    fn error(&self, kind: ErrorKind, message: impl std::fmt::Display) -> DeviceError {
        DeviceError::new(kind, format!("bno055 on {}: {message}", self.link.port()))
    }

    /// Polls CHIP_ID until it reads 0xA0 or `within` passes (after power-on
    /// or a reset the sensor is deaf for up to 850 ms).
    fn wait_for_chip(&mut self, within: Duration) -> Result<u8, DeviceError> {
        let policy = self.link.policy();
        self.link.set_policy(LinkPolicy {
            retries: 0,
            read_timeout: Duration::from_millis(20),
            ..policy
        });
        let deadline = Instant::now() + within;
        let result = loop {
            match self.link.read_u8(page0::CHIP_ID) {
                Ok(id) => break Ok(id),
                Err(e) if e.retryable() && Instant::now() < deadline => {
                    sleep(Duration::from_millis(10));
                }
                Err(e) => break Err(e),
            }
        };
        self.link.set_policy(policy);
        let id = result.map_err(|e| {
            self.error(
                e.kind,
                format!(
                    "no answer to CHIP_ID within {} ms ({}); is the sensor powered, its PS1 pin high (UART mode) and TX/RX crossed?",
                    within.as_millis(),
                    e.message
                ),
            )
        })?;
        if id != CHIP_ID_VALUE {
            return Err(self.error(
                ErrorKind::Config,
                format!("CHIP_ID reads 0x{id:02X}, expected 0xA0: this is not a BNO055"),
            ));
        }
        Ok(id)
    }

    /// Switches the operating mode and waits the datasheet's switching time.
    pub fn set_mode(&mut self, mode: OperatingMode) -> Result<(), DeviceError> {
        self.link.write_u8(page0::OPR_MODE, mode as u8)?;
        sleep(if mode == OperatingMode::Config {
            timing::OPERATING_TO_CONFIG
        } else {
            timing::CONFIG_TO_OPERATING
        });
        // Margin for the UART's own latency.
        sleep(Duration::from_millis(2));
        self.mode = mode;
        Ok(())
    }

    /// Reads what the sensor says about itself (any mode, page 0).
    pub fn chip_info(&mut self) -> Result<ChipInfo, DeviceError> {
        let mut ids = [0u8; 7];
        self.link.read(page0::CHIP_ID, &mut ids)?;
        let self_test = self.link.read_u8(page0::ST_RESULT)?;
        Ok(ChipInfo {
            chip_id: ids[0],
            sensor_ids: [ids[1], ids[2], ids[3]],
            software_revision: u16::from_le_bytes([ids[4], ids[5]]),
            bootloader_revision: ids[6],
            self_test,
        })
    }

    /// Brings the sensor up (datasheet §3.3 and §4.3): CHIP_ID, CONFIG mode,
    /// reset, CHIP_ID again, normal power, page 0, clock source, units, axis
    /// remap, the calibration profile if one is given, then the fusion mode.
    /// Fails if the power-on self-test failed.
    pub fn bring_up(
        &mut self,
        calibration: Option<&CalibrationProfile>,
    ) -> Result<ChipInfo, DeviceError> {
        self.wait_for_chip(timing::RESET_MAX)?;
        // The sensor may have been left on page 1 or in a fusion mode.
        self.link.write_u8(page0::PAGE_ID, 0)?;
        self.set_mode(OperatingMode::Config)?;
        self.link
            .write_unanswered(page0::SYS_TRIGGER, sys_trigger::RESET)?;
        sleep(Duration::from_millis(30));
        self.wait_for_chip(timing::RESET_MAX)?;
        self.mode = OperatingMode::Config;
        let info = self.chip_info()?;
        if !info.self_test_passed() {
            return Err(self.error(
                ErrorKind::DeviceFault,
                format!(
                    "power-on self-test failed (ST_RESULT 0x{:02X}: {})",
                    info.self_test,
                    info.failed_parts().join(", ")
                ),
            ));
        }
        self.link.write_u8(page0::PWR_MODE, 0)?;
        sleep(Duration::from_millis(10));
        self.link.write_u8(page0::PAGE_ID, 0)?;
        let trigger = if self.config.external_crystal {
            sys_trigger::EXTERNAL_CRYSTAL
        } else {
            0
        };
        self.link.write_u8(page0::SYS_TRIGGER, trigger)?;
        sleep(Duration::from_millis(10));
        let mut units = 0u8; // m/s², Windows orientation, °C
        if self.config.units == AngleUnit::Radians {
            units |= unit_sel::GYR_RPS | unit_sel::EUL_RAD;
        }
        self.link.write_u8(page0::UNIT_SEL, units)?;
        let (map, sign) = remap_registers(self.config.axis_remap)
            .map_err(|m| self.error(ErrorKind::Config, format!("axis_remap: {m}")))?;
        self.link.write(page0::AXIS_MAP_CONFIG, &[map, sign])?;
        if let Some(profile) = calibration {
            self.link
                .write(page0::CALIBRATION_PROFILE, &profile.to_bytes())?;
        }
        // Read back what matters: a sensor that ignored a write shows here.
        let got = [
            self.link.read_u8(page0::UNIT_SEL)?,
            self.link.read_u8(page0::AXIS_MAP_CONFIG)?,
            self.link.read_u8(page0::AXIS_MAP_SIGN)?,
        ];
        if got != [units, map, sign] {
            return Err(self.error(
                ErrorKind::DeviceFault,
                format!(
                    "configuration did not take: UNIT_SEL, AXIS_MAP_CONFIG, AXIS_MAP_SIGN read {:02X?}, wrote {:02X?}",
                    got,
                    [units, map, sign]
                ),
            ));
        }
        self.start_fusion()?;
        Ok(info)
    }

    /// Enters the configured fusion mode and checks that it runs.
    pub fn start_fusion(&mut self) -> Result<(), DeviceError> {
        self.set_mode(self.config.fusion.operating_mode())?;
        let status = SystemStatus::from_byte(self.link.read_u8(page0::SYS_STATUS)?);
        if status == SystemStatus::Error {
            let code = self.link.read_u8(page0::SYS_ERR)?;
            return Err(self.error(
                ErrorKind::DeviceFault,
                format!(
                    "SYS_STATUS reports an error after entering {:?}: SYS_ERR {code} ({})",
                    self.config.fusion,
                    system_error_name(code)
                ),
            ));
        }
        Ok(())
    }

    /// One sample: the registers from GYR_DATA to CALIB_STAT in one read.
    /// A block whose quaternion is not of unit length (a reply corrupted on
    /// the wire that still looked like one) is a bad frame, retried by the
    /// caller.
    pub fn read(&mut self) -> Result<Reading, DeviceError> {
        let mut block = [0u8; SAMPLE_BLOCK_LEN];
        self.link.read(SAMPLE_START, &mut block)?;
        let norm = quaternion_norm(&block);
        if norm != 0.0 && !(0.98..=1.02).contains(&norm) {
            return Err(self.error(
                ErrorKind::BadFrame,
                format!(
                    "sample block from 0x14 has a quaternion of norm {norm:.3}, expected 1: corrupted on the wire ({})",
                    crate::client::hex(&block)
                ),
            ));
        }
        Ok(decode_sample(&self.config, &block))
    }

    /// Reads the calibration profile: CONFIG mode, the 22 bytes, then back
    /// to the fusion mode (about 30 ms without data).
    pub fn calibration_profile(&mut self) -> Result<CalibrationProfile, DeviceError> {
        let resume = self.mode;
        self.set_mode(OperatingMode::Config)?;
        let mut bytes = [0u8; CALIBRATION_PROFILE_LEN];
        let read = self.link.read(page0::CALIBRATION_PROFILE, &mut bytes);
        if resume != OperatingMode::Config {
            self.set_mode(resume)?;
        }
        read?;
        Ok(CalibrationProfile::from_bytes(&bytes))
    }

    /// Leaves the sensor in CONFIG mode (outputs off).
    pub fn park(&mut self) -> Result<(), DeviceError> {
        self.set_mode(OperatingMode::Config)
    }
}

/// Decodes a sample block (registers 0x14-0x35) under `config`.
pub fn decode_sample(config: &SensorConfig, block: &[u8; SAMPLE_BLOCK_LEN]) -> Reading {
    let (per_rad, per_rad_s) = match config.units {
        AngleUnit::Radians => (scale::EULER_LSB_PER_RAD, scale::GYRO_LSB_PER_RPS),
        AngleUnit::Degrees => (
            scale::EULER_LSB_PER_DEG.to_degrees(),
            scale::GYRO_LSB_PER_DPS.to_degrees(),
        ),
    };
    let gyro = Vector3::new(
        i16_at(block, page0::GYR_DATA, 0),
        i16_at(block, page0::GYR_DATA, 1),
        i16_at(block, page0::GYR_DATA, 2),
    ) / per_rad_s;
    let euler = [0, 1, 2].map(|i| i16_at(block, page0::EUL_DATA, i) / per_rad);
    let q = [0, 1, 2, 3].map(|i| i16_at(block, page0::QUA_DATA, i) / scale::QUATERNION_LSB);
    let quaternion = Quaternion::new(q[0], q[1], q[2], q[3]);
    // The quantized quaternion is within 1e-4 of unit length; an all-zero
    // one (CONFIG mode, or a sensor that has not fused yet) is identity.
    let from_quaternion = if quaternion.norm() > 0.5 {
        UnitQuaternion::from_quaternion(quaternion)
    } else {
        UnitQuaternion::identity()
    };
    let orientation = match config.orientation {
        OrientationOutput::Quaternion => from_quaternion,
        OrientationOutput::Euler => euler_to_quaternion(euler[0], euler[1], euler[2]),
    };
    let temperature = block[(page0::TEMP - SAMPLE_START) as usize] as i8;
    let calibration = calibration_status(block[(page0::CALIB_STAT - SAMPLE_START) as usize]);
    Reading {
        orientation,
        euler_rad: euler,
        gyro_rad_s: gyro,
        temperature_c: temperature,
        calibration,
        hip_flexion_rad: config.mounting.hip_flexion_rad(&orientation),
        hip_velocity_rad_s: config.mounting.hip_velocity_rad_s(&gyro),
    }
}
