//! What V4L2 cameras a machine has and how one streams (`exohal camera
//! list`, `exohal camera probe`).

use crate::caps::{Capabilities, FourCc, Request};
use crate::device::{V4l2Camera, V4l2Config};
use exohal_core::{Camera, DeviceError};
use exohal_hal::RunClock;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// A readable summary of what a camera offers: one line per format, its
/// sizes with their top rate.
pub fn describe(caps: &Capabilities) -> Vec<String> {
    caps.formats()
        .into_iter()
        .map(|f| {
            let sizes: Vec<String> = caps
                .modes
                .iter()
                .filter(|m| m.fourcc == f)
                .map(|m| {
                    let top = m.fps.iter().copied().fold(0.0, f64::max);
                    format!("{}x{}@{top}", m.width, m.height)
                })
                .collect();
            format!("{f}: {}", sizes.join(" "))
        })
        .collect()
}

/// `exohal camera list` as text (or JSON): every V4L2 capture device, or a
/// plain sentence when there are none.
pub fn list(json_out: bool) -> String {
    let devices = crate::device::list_devices();
    if json_out {
        let list: Vec<Value> = devices
            .iter()
            .map(|(path, card, caps)| match caps {
                Ok(c) => json!({
                    "device": path, "card": card,
                    "modes": c.modes.iter().map(|m| json!({
                        "format": m.fourcc.to_string(), "width": m.width, "height": m.height, "fps": m.fps,
                    })).collect::<Vec<_>>(),
                }),
                Err(e) => json!({"device": path, "card": card, "error": e.to_string()}),
            })
            .collect();
        return serde_json::to_string(&json!({ "devices": list })).unwrap_or_default();
    }
    if devices.is_empty() {
        return "no V4L2 capture devices (no /dev/video* that can capture): plug the camera in, or check `ls /dev/v4l/by-id/` and the user's video group".into();
    }
    let mut out = Vec::new();
    for (path, card, caps) in devices {
        out.push(format!("{path}: {card}"));
        match caps {
            Ok(c) => out.extend(describe(&c).into_iter().map(|l| format!("  {l}"))),
            Err(e) => out.push(format!("  cannot enumerate: {e}")),
        }
    }
    out.join("\n")
}

/// What `exohal camera probe` measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProbeReport {
    /// The device.
    pub device: String,
    /// The driver's name for it.
    pub card: String,
    /// The format set (`MJPG`).
    pub format: String,
    /// Capture size.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// The rate the driver set, fps.
    pub fps_set: f64,
    /// The rate measured over the probe, fps.
    pub fps_measured: f64,
    /// Frames decoded, and frames that did not decode.
    pub frames: u64,
    /// Frames that did not decode.
    pub bad_frames: u64,
}

/// Opens `device` asking for `request`, streams for `seconds` and measures.
pub fn probe(device: &str, request: Request, seconds: f64) -> Result<ProbeReport, DeviceError> {
    let config = V4l2Config {
        device: device.to_string(),
        request,
        buffers: 4,
        controls: Vec::new(),
        stall_timeout: Duration::from_millis(2000),
        output_width: 400,
        output_height: 400,
    };
    let mut camera = V4l2Camera::new(config, RunClock::new());
    camera.start()?;
    let started = Instant::now();
    let mut first: Option<u64> = None;
    let mut last = 0u64;
    let mut frames = 0u64;
    let result = (|| {
        while started.elapsed().as_secs_f64() < seconds {
            if let Some(frame) = camera.read()? {
                first.get_or_insert(frame.t_ns);
                last = frame.t_ns;
                frames += 1;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok::<(), DeviceError>(())
    })();
    let (_, bad) = camera.counts();
    let negotiated = camera.negotiated().cloned();
    camera.stop()?;
    result?;
    let n = negotiated
        .ok_or_else(|| DeviceError::new(exohal_core::ErrorKind::Other, "not negotiated"))?;
    let span = first.map_or(0.0, |f| (last - f) as f64 * 1e-9);
    Ok(ProbeReport {
        device: device.to_string(),
        card: n.card,
        format: n.choice.fourcc.to_string(),
        width: n.choice.width,
        height: n.choice.height,
        fps_set: n.choice.fps,
        fps_measured: if span > 0.0 {
            (frames - 1) as f64 / span
        } else {
            0.0
        },
        frames,
        bad_frames: bad,
    })
}

/// A format name that is none of the formats a request can ask for.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0:?}: expected mjpg or yuyv")]
pub struct UnknownFormat(pub String);

/// A request from a format's name (`mjpg`, `yuyv`).
pub fn request(format: &str, width: u32, height: u32, fps: f64) -> Result<Request, UnknownFormat> {
    let fourcc = FourCc::from_name(format).ok_or_else(|| UnknownFormat(format.to_string()))?;
    Ok(Request {
        fourcc,
        width,
        height,
        fps,
    })
}
