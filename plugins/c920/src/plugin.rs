//! The `c920` plugin (a V4L2 camera) and the `images` plugin (a folder of
//! images played as a camera).

use crate::caps::{FourCc, Request};
use crate::device::{CONTROLS, V4l2Camera, V4l2Config, control};
use crate::folder::{FolderCamera, FolderConfig};
use exohal_core::{Camera, DeviceError};
use exohal_frames::images::ImageSet;
use exohal_hal::profile::registry::{
    BuildContext, DeviceKind, ParamError, ParamSchema, ParamType, Plugin, PluginInfo, check_params,
    default_params, parse_params,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

/// The `[camera]` parameters of the c920 plugin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct C920Params {
    /// The device: `/dev/video0`, better its stable name under
    /// `/dev/v4l/by-id/`.
    pub device: String,
    /// `"mjpg"` (the default) or `"yuyv"`.
    pub format: String,
    /// Capture size and rate asked for (the smallest mode covering them is
    /// chosen).
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: f64,
    /// MMAP buffers.
    pub buffers: u32,
    /// No frame for this long is an error, ms.
    pub stall_timeout_ms: u64,
    /// Frames are cropped and resized to this (the classifier's input).
    pub output_width: u32,
    /// Height, pixels.
    pub output_height: u32,
    /// V4L2 controls by name, set in name order at start.
    pub controls: BTreeMap<String, i64>,
}

impl Default for C920Params {
    fn default() -> Self {
        Self {
            device: "/dev/video0".into(),
            format: "mjpg".into(),
            width: 640,
            height: 480,
            fps: 30.0,
            buffers: 4,
            stall_timeout_ms: 500,
            output_width: 400,
            output_height: 400,
            // The paper's 30 Hz needs the frame rate kept in low light.
            controls: BTreeMap::from([("exposure_dynamic_framerate".to_string(), 0)]),
        }
    }
}

/// The frame size the classifier gets, either plugin.
fn output_ranges(schema: ParamSchema) -> ParamSchema {
    schema
        .range("output_width", 16.0, 4096.0)
        .range("output_height", 16.0, 4096.0)
}

impl C920Params {
    /// The parameters, declared once: types and defaults from
    /// [`C920Params::default`], ranges from V4L2 and the C920.
    pub fn schema() -> ParamSchema {
        output_ranges(ParamSchema::from_defaults(
            &default_params(&Self::default()),
        ))
        .range("width", 16.0, 4096.0)
        .range("height", 16.0, 4096.0)
        .range("fps", 1.0, 120.0)
        .range("buffers", 2.0, 32.0)
        .range("stall_timeout_ms", 50.0, 60_000.0)
        .table("controls")
        .doc("controls", "V4L2 controls by name, set at start")
    }

    /// What the schema cannot check (the device, the pixel format, the
    /// control names), and the driver's configuration.
    pub fn check(&self) -> Result<V4l2Config, ParamError> {
        if self.device.trim().is_empty() {
            return Err(ParamError::new(
                "device",
                "a V4L2 device, e.g. \"/dev/video0\"",
                "an empty string",
            ));
        }
        let fourcc = FourCc::from_name(&self.format).ok_or_else(|| {
            ParamError::new(
                "format",
                "\"mjpg\" or \"yuyv\"",
                format!("{:?}", self.format),
            )
        })?;
        let mut controls = Vec::new();
        for (name, &value) in &self.controls {
            let c = control(name).ok_or_else(|| {
                ParamError::new(
                    format!("controls.{name}"),
                    format!(
                        "one of the controls {}",
                        CONTROLS.map(|c| c.name).join(", ")
                    ),
                    "an unknown control",
                )
            })?;
            controls.push((c, value));
        }
        Ok(V4l2Config {
            device: self.device.clone(),
            request: Request {
                fourcc,
                width: self.width,
                height: self.height,
                fps: self.fps,
            },
            buffers: self.buffers,
            controls,
            stall_timeout: Duration::from_millis(self.stall_timeout_ms),
            output_width: self.output_width,
            output_height: self.output_height,
        })
    }
}

/// The `[camera]` parameters of the images plugin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImagesParams {
    /// The folder (in a profile file, relative to its folder).
    pub dir: PathBuf,
    /// A CSV index of `filename,category` rows; absent: sub-folder names
    /// label the images.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub index: Option<PathBuf>,
    /// Frames per second.
    pub fps: f64,
    /// Start again after the last image.
    pub repeat: bool,
    /// Output size (the classifier's input), pixels.
    pub output_width: u32,
    /// Height, pixels.
    pub output_height: u32,
}

impl Default for ImagesParams {
    fn default() -> Self {
        Self {
            dir: PathBuf::new(),
            index: None,
            fps: 30.0,
            repeat: true,
            output_width: 400,
            output_height: 400,
        }
    }
}

impl ImagesParams {
    /// The parameters, declared once: types and defaults from
    /// [`ImagesParams::default`].
    pub fn schema() -> ParamSchema {
        output_ranges(ParamSchema::from_defaults(
            &default_params(&Self::default()),
        ))
        .range("fps", 0.0, 1000.0)
        .optional(
            "index",
            ParamType::Str,
            "a CSV index of the images and their classes",
        )
    }

    /// Checks every key and finds the images.
    pub fn check(&self) -> Result<(ImageSet, FolderConfig), ParamError> {
        if self.dir.as_os_str().is_empty() {
            return Err(ParamError::new(
                "dir",
                "the folder of images",
                "an empty string",
            ));
        }
        if self.fps <= 0.0 {
            return Err(ParamError::new(
                "fps",
                "more than 0 and at most 1000",
                self.fps,
            ));
        }
        let set = ImageSet::open(&self.dir, self.index.as_deref()).map_err(|m| {
            let (key, path) = match &self.index {
                Some(index) => ("index", index),
                None => ("dir", &self.dir),
            };
            ParamError::new(
                key,
                "a folder of labelled images (IS/, LG/, DS/) or a CSV index",
                format!("{:?}: {m}", path.display()),
            )
        })?;
        Ok((
            set,
            FolderConfig {
                fps: self.fps,
                repeat: self.repeat,
                width: self.output_width,
                height: self.output_height,
            },
        ))
    }
}

fn config_error(ctx: &BuildContext) -> impl Fn(ParamError) -> DeviceError + '_ {
    move |e| exohal_hal::profile::registry::config_error(&ctx.section, e)
}

/// The `c920` plugin.
pub struct C920Plugin;

impl Plugin for C920Plugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "c920",
            version: env!("CARGO_PKG_VERSION"),
            summary: "Logitech C920 (or any UVC webcam) over V4L2: MJPEG or YUYV, MMAP streaming, fitted to the classifier's input",
            kinds: &[DeviceKind::Camera],
        }
    }

    fn schema(&self, kind: DeviceKind) -> ParamSchema {
        match kind {
            DeviceKind::Camera => C920Params::schema(),
            _ => ParamSchema::new(),
        }
    }

    fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        parse_params::<C920Params>(params)?.check().map(drop)
    }

    fn is_hardware(&self) -> bool {
        true
    }

    fn camera(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Camera + Send>, DeviceError> {
        check_params(self, DeviceKind::Camera, params).map_err(config_error(ctx))?;
        let p: C920Params = parse_params(params).map_err(config_error(ctx))?;
        let config = p.check().map_err(config_error(ctx))?;
        Ok(Box::new(V4l2Camera::new(config, ctx.clock.clone())))
    }
}

/// The `images` plugin.
pub struct ImagesPlugin;

impl Plugin for ImagesPlugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "images",
            version: env!("CARGO_PKG_VERSION"),
            summary: "a folder of JPEG or PNG images played as a camera, labelled by sub-folder (IS/, LG/, DS/) or a CSV index",
            kinds: &[DeviceKind::Camera],
        }
    }

    fn schema(&self, kind: DeviceKind) -> ParamSchema {
        match kind {
            DeviceKind::Camera => ImagesParams::schema(),
            _ => ParamSchema::new(),
        }
    }

    fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        parse_params::<ImagesParams>(params)?.check().map(drop)
    }

    fn path_parameters(&self, kind: DeviceKind) -> &'static [&'static str] {
        match kind {
            DeviceKind::Camera => &["dir", "index"],
            _ => &[],
        }
    }

    /// It plays at its rate in wall-clock time, as a camera does.
    fn is_hardware(&self) -> bool {
        true
    }

    fn camera(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Camera + Send>, DeviceError> {
        check_params(self, DeviceKind::Camera, params).map_err(config_error(ctx))?;
        let p: ImagesParams = parse_params(params).map_err(config_error(ctx))?;
        let (set, config) = p.check().map_err(config_error(ctx))?;
        Ok(Box::new(FolderCamera::new(set, config, ctx.clock.clone())))
    }
}
