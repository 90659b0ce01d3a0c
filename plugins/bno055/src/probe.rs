//! `exohal bno055 probe`: the bring-up check of a real sensor on a serial
//! port (chip ids, firmware, self-test, calibration, a few samples), and
//! its report as text.

use crate::client::{Bno055Link, LinkPolicy};
use crate::mounting::default_mounting;
use crate::sensor::{Bno055, ChipInfo, FusionMode, SensorConfig};
use exohal_core::DeviceError;
use exohal_hal::transport::serial::SerialLink;
use serde::Serialize;
use std::time::Duration;

/// What `exohal bno055 probe` found.
#[derive(Clone, Debug, Serialize)]
pub struct ProbeReport {
    /// The port.
    pub port: String,
    /// CHIP_ID.
    pub chip_id: String,
    /// Accelerometer, magnetometer and gyroscope ids.
    pub sensor_ids: [String; 3],
    /// Firmware revision, as `3.17`.
    pub software_revision: String,
    /// Bootloader revision.
    pub bootloader_revision: u8,
    /// Power-on self-test: ST_RESULT, and whether every part passed.
    pub self_test: SelfTest,
    /// The fusion mode probed in.
    pub fusion: FusionMode,
    /// Samples, 100 ms apart.
    pub samples: Vec<ProbeSample>,
    /// What the link went through.
    pub link: LinkSummary,
}

/// The self-test result.
#[derive(Clone, Debug, Serialize)]
pub struct SelfTest {
    /// ST_RESULT.
    pub result: String,
    /// Whether all four parts passed.
    pub passed: bool,
    /// The parts that failed.
    pub failed: Vec<&'static str>,
}

/// One probed sample.
#[derive(Clone, Debug, Serialize)]
pub struct ProbeSample {
    /// Calibration status, 0-3 each.
    pub calibration: exohal_core::CalibrationStatus,
    /// Quaternion w, x, y, z.
    pub quaternion: [f64; 4],
    /// Euler heading, roll, pitch, degrees.
    pub euler_deg: [f64; 3],
    /// Angular rate x, y, z, °/s.
    pub gyro_deg_s: [f64; 3],
    /// Temperature, °C.
    pub temperature_c: i8,
    /// The hip flexion angle for the default mounting (−x up the thigh, +z
    /// forward, no offset), degrees.
    pub hip_deg: f64,
}

/// Link statistics.
#[derive(Clone, Debug, Serialize)]
pub struct LinkSummary {
    /// Requests sent.
    pub requests: u64,
    /// Resends.
    pub retries: u64,
    /// BUS_OVER_RUN replies.
    pub overruns: u64,
    /// Attempts without a reply in time.
    pub timeouts: u64,
    /// Bytes skipped resynchronising.
    pub garbage_bytes: u64,
}

/// Brings up the sensor on `port` and reads `samples` samples 100 ms apart;
/// saves the calibration profile to `save` if given and the sensor is fully
/// calibrated by then. Leaves the sensor in CONFIG mode.
pub fn probe(
    port: &str,
    fusion: FusionMode,
    samples: usize,
    save: Option<&std::path::Path>,
) -> Result<ProbeReport, DeviceError> {
    let link = SerialLink::open(port, 115_200)?;
    let config = SensorConfig {
        fusion,
        mounting: default_mounting(),
        ..SensorConfig::default()
    };
    let mut sensor = Bno055::new(
        Bno055Link::new(Box::new(link), LinkPolicy::default()),
        config,
    );
    let info: ChipInfo = sensor.bring_up(None)?;
    // Bring-up polls through the reset, timing out by design; the link
    // summary is of the sampling.
    sensor.link_mut().reset_stats();
    let mut out = Vec::new();
    for i in 0..samples {
        if i > 0 {
            std::thread::sleep(Duration::from_millis(100));
        }
        let r = sensor.read()?;
        let q = r.orientation.quaternion();
        out.push(ProbeSample {
            calibration: r.calibration,
            quaternion: [q.w, q.i, q.j, q.k],
            euler_deg: r.euler_rad.map(f64::to_degrees),
            gyro_deg_s: [r.gyro_rad_s.x, r.gyro_rad_s.y, r.gyro_rad_s.z].map(f64::to_degrees),
            temperature_c: r.temperature_c,
            hip_deg: r.hip_flexion_rad.to_degrees(),
        });
    }
    if let Some(path) = save {
        let c = out.last().map(|s| s.calibration).unwrap_or_default();
        if fusion.fully_calibrated(c) {
            let profile = sensor.calibration_profile()?;
            profile
                .save(path, &format!("saved by exohal bno055 probe from {port}"))
                .map_err(|m| DeviceError::new(exohal_core::ErrorKind::Other, m))?;
            eprintln!("calibration profile saved to {}", path.display());
        } else {
            eprintln!(
                "not saving the calibration profile: not fully calibrated yet (system {}, gyro {}, accel {}, mag {}); move the sensor as docs/hardware.md describes and probe again",
                c.system, c.gyro, c.accel, c.mag
            );
        }
    }
    let _ = sensor.park();
    let stats = sensor.link().stats();
    Ok(ProbeReport {
        port: port.to_string(),
        chip_id: format!("0x{:02X}", info.chip_id),
        sensor_ids: info.sensor_ids.map(|b| format!("0x{b:02X}")),
        software_revision: format!(
            "{}.{}",
            info.software_revision >> 8,
            info.software_revision & 0xFF
        ),
        bootloader_revision: info.bootloader_revision,
        self_test: SelfTest {
            result: format!("0x{:02X}", info.self_test),
            passed: info.self_test_passed(),
            failed: info.failed_parts(),
        },
        fusion,
        samples: out,
        link: LinkSummary {
            requests: stats.requests,
            retries: stats.retries,
            overruns: stats.overruns,
            timeouts: stats.timeouts,
            garbage_bytes: stats.garbage_bytes,
        },
    })
}

/// The report as text.
pub fn describe(report: &ProbeReport) -> String {
    let mut s = String::new();
    let t = &report.self_test;
    s += &format!(
        "BNO055 on {}: CHIP_ID {} (accelerometer {}, magnetometer {}, gyroscope {}), firmware {}, bootloader {}\n",
        report.port,
        report.chip_id,
        report.sensor_ids[0],
        report.sensor_ids[1],
        report.sensor_ids[2],
        report.software_revision,
        report.bootloader_revision
    );
    s += &format!(
        "self-test: {} ({})\n",
        t.result,
        if t.passed {
            "all passed".to_string()
        } else {
            format!("FAILED: {}", t.failed.join(", "))
        }
    );
    s += &format!("fusion: {:?}\n", report.fusion);
    s += "calib s/g/a/m  quaternion w x y z                 heading  roll   pitch   gyro x y z °/s        hip°\n";
    for p in &report.samples {
        let c = p.calibration;
        s += &format!(
            "      {}/{}/{}/{}  {:+.4} {:+.4} {:+.4} {:+.4}  {:7.2} {:6.2} {:7.2}  {:+7.1} {:+7.1} {:+7.1}  {:+6.1}\n",
            c.system,
            c.gyro,
            c.accel,
            c.mag,
            p.quaternion[0],
            p.quaternion[1],
            p.quaternion[2],
            p.quaternion[3],
            p.euler_deg[0],
            p.euler_deg[1],
            p.euler_deg[2],
            p.gyro_deg_s[0],
            p.gyro_deg_s[1],
            p.gyro_deg_s[2],
            p.hip_deg
        );
    }
    let l = &report.link;
    s += &format!(
        "link while sampling: {} requests, {} retries, {} BUS_OVER_RUN, {} timeouts, {} garbage bytes skipped\n",
        l.requests, l.retries, l.overruns, l.timeouts, l.garbage_bytes
    );
    s
}
