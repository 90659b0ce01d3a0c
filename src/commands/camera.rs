//! `exohal camera`: V4L2 cameras, what is attached and what one delivers.

use anyhow::Result;
use clap::Subcommand;

#[derive(Subcommand)]
pub enum CameraCommand {
    /// Lists the V4L2 capture devices with their formats, sizes and rates.
    List {
        /// One JSON document instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Opens a camera, negotiates a mode, streams and reports the format
    /// set and the frame rate measured.
    Probe {
        /// The device (`/dev/video0`, `/dev/v4l/by-id/...`).
        device: String,
        /// mjpg or yuyv.
        #[arg(long, default_value = "mjpg")]
        format: String,
        /// Capture width asked for.
        #[arg(long, default_value_t = 640)]
        width: u32,
        /// Capture height asked for.
        #[arg(long, default_value_t = 480)]
        height: u32,
        /// Frame rate asked for.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// How long to stream, s.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

pub fn camera(command: &CameraCommand) -> Result<()> {
    match command {
        CameraCommand::List { json } => {
            println!("{}", exohal_c920::probe::list(*json));
            Ok(())
        }
        CameraCommand::Probe {
            device,
            format,
            width,
            height,
            fps,
            seconds,
            json,
        } => {
            let request = exohal_c920::probe::request(format, *width, *height, *fps)
                .map_err(|e| anyhow::anyhow!("--format {e}"))?;
            let report = exohal_c920::probe::probe(device, request, *seconds)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if *json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "{} ({}): {} {}x{}, {:.2} fps set, {:.2} fps measured over {} frames ({} did not decode)",
                    report.device,
                    report.card,
                    report.format,
                    report.width,
                    report.height,
                    report.fps_set,
                    report.fps_measured,
                    report.frames,
                    report.bad_frames
                );
            }
            Ok(())
        }
    }
}
