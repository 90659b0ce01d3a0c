//! The BNO055's register map (datasheet BST-BNO055-DS000-14 §4.2-4.3), the
//! UART status codes (§4.7) and the output scales (§3.6.4-3.6.5).

/// Page 0 registers.
pub mod page0 {
    /// CHIP_ID, reads [`CHIP_ID_VALUE`](super::CHIP_ID_VALUE).
    pub const CHIP_ID: u8 = 0x00;
    /// ACC_ID, reads 0xFB.
    pub const ACC_ID: u8 = 0x01;
    /// MAG_ID, reads 0x32.
    pub const MAG_ID: u8 = 0x02;
    /// GYR_ID, reads 0x0F.
    pub const GYR_ID: u8 = 0x03;
    /// SW_REV_ID_LSB (MSB at 0x05).
    pub const SW_REV_ID_LSB: u8 = 0x04;
    /// BL_REV_ID.
    pub const BL_REV_ID: u8 = 0x06;
    /// PAGE_ID: 0 or 1.
    pub const PAGE_ID: u8 = 0x07;
    /// ACC_DATA_X_LSB: three little-endian i16.
    pub const ACC_DATA: u8 = 0x08;
    /// MAG_DATA_X_LSB.
    pub const MAG_DATA: u8 = 0x0E;
    /// GYR_DATA_X_LSB.
    pub const GYR_DATA: u8 = 0x14;
    /// EUL_HEADING_LSB: heading, roll, pitch.
    pub const EUL_DATA: u8 = 0x1A;
    /// QUA_DATA_W_LSB: w, x, y, z.
    pub const QUA_DATA: u8 = 0x20;
    /// LIA_DATA_X_LSB.
    pub const LIA_DATA: u8 = 0x28;
    /// GRV_DATA_X_LSB.
    pub const GRV_DATA: u8 = 0x2E;
    /// TEMP, signed °C.
    pub const TEMP: u8 = 0x34;
    /// CALIB_STAT: sys 7:6, gyr 5:4, acc 3:2, mag 1:0.
    pub const CALIB_STAT: u8 = 0x35;
    /// ST_RESULT: bit 3 MCU, 2 gyro, 1 mag, 0 accel (1 = passed).
    pub const ST_RESULT: u8 = 0x36;
    /// INT_STA.
    pub const INT_STA: u8 = 0x37;
    /// SYS_CLK_STATUS: bit 0 set while the clock source cannot be changed.
    pub const SYS_CLK_STATUS: u8 = 0x38;
    /// SYS_STATUS (see [`SystemStatus`](super::SystemStatus)).
    pub const SYS_STATUS: u8 = 0x39;
    /// SYS_ERR (see [`system_error_name`](super::system_error_name)).
    pub const SYS_ERR: u8 = 0x3A;
    /// UNIT_SEL.
    pub const UNIT_SEL: u8 = 0x3B;
    /// OPR_MODE.
    pub const OPR_MODE: u8 = 0x3D;
    /// PWR_MODE.
    pub const PWR_MODE: u8 = 0x3E;
    /// SYS_TRIGGER.
    pub const SYS_TRIGGER: u8 = 0x3F;
    /// TEMP_SOURCE.
    pub const TEMP_SOURCE: u8 = 0x40;
    /// AXIS_MAP_CONFIG.
    pub const AXIS_MAP_CONFIG: u8 = 0x41;
    /// AXIS_MAP_SIGN.
    pub const AXIS_MAP_SIGN: u8 = 0x42;
    /// ACC_OFFSET_X_LSB: the first of the 22 calibration-profile bytes.
    pub const CALIBRATION_PROFILE: u8 = 0x55;
    /// The last register of page 0 (MAG_RADIUS_MSB).
    pub const LAST: u8 = 0x6A;
}

/// Page 1 configuration registers.
pub mod page1 {
    /// ACC_Config: range 1:0, bandwidth 4:2, power mode 7:5.
    pub const ACC_CONFIG: u8 = 0x08;
    /// MAG_Config.
    pub const MAG_CONFIG: u8 = 0x09;
    /// GYR_Config_0: range 2:0, bandwidth 5:3.
    pub const GYR_CONFIG_0: u8 = 0x0A;
    /// GYR_Config_1: power mode.
    pub const GYR_CONFIG_1: u8 = 0x0B;
    /// ACC_Sleep_Config.
    pub const ACC_SLEEP_CONFIG: u8 = 0x0C;
    /// GYR_Sleep_Config.
    pub const GYR_SLEEP_CONFIG: u8 = 0x0D;
    /// INT_MSK.
    pub const INT_MSK: u8 = 0x0F;
    /// INT_EN.
    pub const INT_EN: u8 = 0x10;
    /// The last configuration register of page 1 (GYR_AM_SET).
    pub const LAST_CONFIG: u8 = 0x1F;
    /// UNIQUE_ID: 16 bytes at 0x50-0x5F.
    pub const UNIQUE_ID: u8 = 0x50;
}

/// What CHIP_ID reads on every BNO055.
pub const CHIP_ID_VALUE: u8 = 0xA0;
/// The length of the calibration profile (0x55-0x6A).
pub const CALIBRATION_PROFILE_LEN: usize = 22;
/// The most bytes one UART read or write carries.
pub const MAX_TRANSFER: usize = 128;

/// The one byte after 0xEE in a reply (datasheet Table 4-8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Status {
    /// 0x01 WRITE_SUCCESS.
    WriteSuccess,
    /// 0x02 READ_FAIL.
    ReadFail,
    /// 0x03 WRITE_FAIL.
    WriteFail,
    /// 0x04 REGMAP_INVALID_ADDRESS.
    InvalidAddress,
    /// 0x05 REGMAP_WRITE_DISABLED.
    WriteDisabled,
    /// 0x06 WRONG_START_BYTE.
    WrongStartByte,
    /// 0x07 BUS_OVER_RUN_ERROR: the sensor was busy (fusion running); resend.
    BusOverRun,
    /// 0x08 MAX_LENGTH_ERROR.
    MaxLength,
    /// 0x09 MIN_LENGTH_ERROR.
    MinLength,
    /// 0x0A RECEIVE_CHARACTER_TIMEOUT.
    ReceiveCharacterTimeout,
    /// A code the datasheet does not list.
    Unknown(u8),
}

impl Status {
    /// The status of code `byte`.
    pub fn from_byte(byte: u8) -> Status {
        match byte {
            0x01 => Status::WriteSuccess,
            0x02 => Status::ReadFail,
            0x03 => Status::WriteFail,
            0x04 => Status::InvalidAddress,
            0x05 => Status::WriteDisabled,
            0x06 => Status::WrongStartByte,
            0x07 => Status::BusOverRun,
            0x08 => Status::MaxLength,
            0x09 => Status::MinLength,
            0x0A => Status::ReceiveCharacterTimeout,
            other => Status::Unknown(other),
        }
    }

    /// The code on the wire.
    pub fn byte(self) -> u8 {
        match self {
            Status::WriteSuccess => 0x01,
            Status::ReadFail => 0x02,
            Status::WriteFail => 0x03,
            Status::InvalidAddress => 0x04,
            Status::WriteDisabled => 0x05,
            Status::WrongStartByte => 0x06,
            Status::BusOverRun => 0x07,
            Status::MaxLength => 0x08,
            Status::MinLength => 0x09,
            Status::ReceiveCharacterTimeout => 0x0A,
            Status::Unknown(b) => b,
        }
    }

    /// The datasheet's name.
    pub fn name(self) -> &'static str {
        match self {
            Status::WriteSuccess => "WRITE_SUCCESS",
            Status::ReadFail => "READ_FAIL",
            Status::WriteFail => "WRITE_FAIL",
            Status::InvalidAddress => "REGMAP_INVALID_ADDRESS",
            Status::WriteDisabled => "REGMAP_WRITE_DISABLED",
            Status::WrongStartByte => "WRONG_START_BYTE",
            Status::BusOverRun => "BUS_OVER_RUN_ERROR",
            Status::MaxLength => "MAX_LENGTH_ERROR",
            Status::MinLength => "MIN_LENGTH_ERROR",
            Status::ReceiveCharacterTimeout => "RECEIVE_CHARACTER_TIMEOUT",
            Status::Unknown(_) => "unknown status",
        }
    }

    /// Whether resending the same request may succeed: the sensor was busy,
    /// or the request was garbled on the wire. Address, permission and
    /// length errors are the request's own and would fail again.
    pub fn transient(self) -> bool {
        matches!(
            self,
            Status::ReadFail
                | Status::WriteFail
                | Status::WrongStartByte
                | Status::BusOverRun
                | Status::ReceiveCharacterTimeout
        )
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "status 0x{:02X} {}", self.byte(), self.name())
    }
}

/// OPR_MODE values (datasheet Table 3-5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum OperatingMode {
    /// CONFIGMODE: no outputs; configuration registers writable.
    Config = 0x00,
    /// ACCONLY.
    AccOnly = 0x01,
    /// MAGONLY.
    MagOnly = 0x02,
    /// GYROONLY.
    GyroOnly = 0x03,
    /// ACCMAG.
    AccMag = 0x04,
    /// ACCGYRO.
    AccGyro = 0x05,
    /// MAGGYRO.
    MagGyro = 0x06,
    /// AMG.
    Amg = 0x07,
    /// IMU: fusion of accelerometer and gyroscope, relative heading.
    Imu = 0x08,
    /// COMPASS.
    Compass = 0x09,
    /// M4G.
    M4g = 0x0A,
    /// NDOF_FMC_OFF.
    NdofFmcOff = 0x0B,
    /// NDOF: nine-degree fusion, absolute heading.
    Ndof = 0x0C,
}

impl OperatingMode {
    /// The mode of OPR_MODE's low nibble.
    pub fn from_byte(byte: u8) -> Option<OperatingMode> {
        use OperatingMode::*;
        Some(match byte & 0x0F {
            0x00 => Config,
            0x01 => AccOnly,
            0x02 => MagOnly,
            0x03 => GyroOnly,
            0x04 => AccMag,
            0x05 => AccGyro,
            0x06 => MagGyro,
            0x07 => Amg,
            0x08 => Imu,
            0x09 => Compass,
            0x0A => M4g,
            0x0B => NdofFmcOff,
            0x0C => Ndof,
            _ => return None,
        })
    }

    /// Whether the mode runs the fusion (orientation output).
    pub fn is_fusion(self) -> bool {
        (self as u8) >= 0x08
    }

    /// Whether the fusion uses the magnetometer.
    pub fn uses_magnetometer(self) -> bool {
        matches!(
            self,
            OperatingMode::Compass
                | OperatingMode::M4g
                | OperatingMode::NdofFmcOff
                | OperatingMode::Ndof
        )
    }
}

/// SYS_STATUS values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SystemStatus {
    /// 0 idle.
    Idle,
    /// 1 system error (see SYS_ERR).
    Error,
    /// 2 initializing peripherals.
    InitializingPeripherals,
    /// 3 system initialization.
    Initializing,
    /// 4 executing self-test.
    SelfTest,
    /// 5 sensor fusion running.
    FusionRunning,
    /// 6 running without fusion.
    RunningWithoutFusion,
    /// Any other value.
    Unknown(u8),
}

impl SystemStatus {
    /// The status of `byte`.
    pub fn from_byte(byte: u8) -> SystemStatus {
        match byte {
            0 => SystemStatus::Idle,
            1 => SystemStatus::Error,
            2 => SystemStatus::InitializingPeripherals,
            3 => SystemStatus::Initializing,
            4 => SystemStatus::SelfTest,
            5 => SystemStatus::FusionRunning,
            6 => SystemStatus::RunningWithoutFusion,
            b => SystemStatus::Unknown(b),
        }
    }

    /// The code.
    pub fn byte(self) -> u8 {
        match self {
            SystemStatus::Idle => 0,
            SystemStatus::Error => 1,
            SystemStatus::InitializingPeripherals => 2,
            SystemStatus::Initializing => 3,
            SystemStatus::SelfTest => 4,
            SystemStatus::FusionRunning => 5,
            SystemStatus::RunningWithoutFusion => 6,
            SystemStatus::Unknown(b) => b,
        }
    }
}

/// What a SYS_ERR code means.
pub fn system_error_name(code: u8) -> &'static str {
    match code {
        0 => "no error",
        1 => "peripheral initialization error",
        2 => "system initialization error",
        3 => "self-test failed",
        4 => "register map value out of range",
        5 => "register map address out of range",
        6 => "register map write error",
        7 => "low power mode not available for the selected operating mode",
        8 => "accelerometer power mode not available",
        9 => "fusion algorithm configuration error",
        10 => "sensor configuration error",
        _ => "unknown system error",
    }
}

/// UNIT_SEL bits.
pub mod unit_sel {
    /// Acceleration in mg (else m/s²).
    pub const ACC_MG: u8 = 1 << 0;
    /// Angular rate in rad/s (else °/s).
    pub const GYR_RPS: u8 = 1 << 1;
    /// Euler angles in rad (else °).
    pub const EUL_RAD: u8 = 1 << 2;
    /// Temperature in °F (else °C).
    pub const TEMP_F: u8 = 1 << 4;
    /// Android orientation convention (else Windows).
    pub const ORI_ANDROID: u8 = 1 << 7;
}

/// SYS_TRIGGER bits.
pub mod sys_trigger {
    /// Start the self-test.
    pub const SELF_TEST: u8 = 0x01;
    /// Reset the system.
    pub const RESET: u8 = 0x20;
    /// Reset the interrupt status.
    pub const RESET_INTERRUPTS: u8 = 0x40;
    /// Use the external crystal.
    pub const EXTERNAL_CRYSTAL: u8 = 0x80;
}

/// Output scales (datasheet §3.6.4-3.6.5).
pub mod scale {
    /// Quaternion: 2^14 LSB = 1.
    pub const QUATERNION_LSB: f64 = 16384.0;
    /// Euler angles in degrees: 16 LSB/°.
    pub const EULER_LSB_PER_DEG: f64 = 16.0;
    /// Euler angles in radians: 900 LSB/rad.
    pub const EULER_LSB_PER_RAD: f64 = 900.0;
    /// Angular rate in °/s: 16 LSB/(°/s).
    pub const GYRO_LSB_PER_DPS: f64 = 16.0;
    /// Angular rate in rad/s: 900 LSB/(rad/s).
    pub const GYRO_LSB_PER_RPS: f64 = 900.0;
    /// Acceleration in m/s²: 100 LSB/(m/s²).
    pub const ACC_LSB_PER_MS2: f64 = 100.0;
    /// Magnetic field: 16 LSB/µT.
    pub const MAG_LSB_PER_UT: f64 = 16.0;
}

/// Timing (datasheet Table 3-6 and §1.2).
pub mod timing {
    use std::time::Duration;
    /// CONFIGMODE to any operating mode.
    pub const CONFIG_TO_OPERATING: Duration = Duration::from_millis(7);
    /// Any operating mode to CONFIGMODE.
    pub const OPERATING_TO_CONFIG: Duration = Duration::from_millis(19);
    /// Power-on reset to normal mode (typical 650 ms at reset; 850 ms at boot).
    pub const RESET: Duration = Duration::from_millis(650);
    /// The longest a driver waits for CHIP_ID after a reset.
    pub const RESET_MAX: Duration = Duration::from_millis(850);
    /// Fusion output period (100 Hz).
    pub const FUSION_PERIOD: Duration = Duration::from_millis(10);
}
