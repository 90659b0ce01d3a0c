//! `plugin = "candle"`: the ResNet-18 terrain classifier.
//!
//! ```toml
//! [classifier]
//! plugin = "candle"
//! weights = "models/terrain-resnet18.safetensors"   # a .pth state_dict, or builtin:sim-terrain
//! # classes, input_size, width, mean, std: override the file beside the weights
//! device = "cpu"                                    # or "cuda" (feature cuda)
//! engine = "fast"                                   # or "stock": candle's own conv2d
//! isa = "auto"                                      # the fast engine's kernels: avx512f, avx2, portable
//! ```
//!
//! `isa = "auto"` picks AVX-512F, else AVX2 with FMA; on a CPU with
//! neither (an ARM board) the fast engine is candle's stock path. A named
//! ISA the CPU lacks is an error that says what the CPU has.

use crate::error::ModelError;
use crate::model::{Engine, EngineChoice, IsaChoice, MetaKeys, ModelMeta, TerrainModel};
use crate::weights::WeightsSource;
use candle_core::Device;
use exohal_core::{Classification, Classifier, ClassifierEngine, DeviceError, ErrorKind, Frame};
use exohal_hal::profile::registry::{
    BuildContext, DeviceKind, ParamError, ParamSchema, ParamType, Plugin, PluginInfo,
    default_params, parse_params,
};
use serde::{Deserialize, Serialize};

/// The weights a profile gets when it names none.
pub const DEFAULT_WEIGHTS: &str = "models/terrain-resnet18.safetensors";

/// The `candle` plugin's keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CandleParams {
    /// The weights: a safetensors file or a PyTorch `.pth` state_dict
    /// (in a profile file, relative to its folder), or a model built into
    /// the binary, `builtin:NAME` ([`crate::builtin`]).
    #[serde(default = "default_weights")]
    pub weights: String,
    /// `cpu`, or `cuda` (built with the `cuda` feature).
    #[serde(default = "default_device")]
    pub device: String,
    /// `fast` (packed kernels, [`crate::fast`]; candle's path on a CPU
    /// with neither AVX-512F nor AVX2) or `stock` (candle's `conv2d`;
    /// `candle` is its older name).
    #[serde(default = "default_engine")]
    pub engine: String,
    /// The fast engine's kernels: `auto`, `avx512f`, `avx2`, `portable`.
    #[serde(default = "default_isa")]
    pub isa: String,
    /// Metadata over the file beside the weights.
    #[serde(flatten)]
    pub meta: MetaKeys,
}

fn default_weights() -> String {
    DEFAULT_WEIGHTS.into()
}

fn default_engine() -> String {
    Engine::Fast.name().into()
}

fn default_isa() -> String {
    "auto".into()
}

fn default_device() -> String {
    "cpu".into()
}

impl Default for CandleParams {
    fn default() -> Self {
        Self {
            weights: default_weights(),
            device: default_device(),
            engine: default_engine(),
            isa: default_isa(),
            meta: MetaKeys::default(),
        }
    }
}

impl CandleParams {
    fn device(&self) -> Result<Device, ModelError> {
        let device = |expected: &str, found: String| ModelError::param("device", expected, found);
        match self.device.as_str() {
            "cpu" => Ok(Device::Cpu),
            "cuda" if cfg!(feature = "cuda") => Device::new_cuda(0)
                .map_err(|e| device("a device that opens", format!("\"cuda\": {e}"))),
            "cuda" => Err(device(
                "\"cpu\": this exohal was built without the cuda feature (cargo build --features exohal-candle/cuda)",
                "\"cuda\"".into(),
            )),
            other => Err(device("\"cpu\" or \"cuda\"", format!("{other:?}"))),
        }
    }

    fn engine(&self) -> Result<EngineChoice, ModelError> {
        Ok(EngineChoice {
            engine: self.engine.parse::<Engine>()?,
            isa: self.isa.parse::<IsaChoice>()?,
        })
    }

    /// The weights named.
    pub fn source(&self) -> Result<WeightsSource, ModelError> {
        WeightsSource::parse(&self.weights)
    }

    /// The parameters, declared once: types and defaults from
    /// [`CandleParams::default`], the metadata keys optional.
    pub fn schema() -> ParamSchema {
        ParamSchema::from_defaults(&default_params(&Self::default()))
            .choices("device", &["cpu", "cuda"])
            .optional(
                "classes",
                ParamType::strings(),
                "output names in order: a terrain (\"IS\") or \"NAME=TERRAIN\"",
            )
            .optional("input_size", ParamType::Int, "input size, pixels (square)")
            .range("input_size", 1.0, 4096.0)
            .optional(
                "width",
                ParamType::Int,
                "the network's width (64 for torchvision's)",
            )
            .range("width", 1.0, 4096.0)
            .optional("mean", ParamType::floats(), "per-channel mean")
            .optional("std", ParamType::floats(), "per-channel standard deviation")
    }

    /// [`CandleParams::check`] as a parameter error: the key a problem is
    /// with, and what it was ([`ModelError::into_param_error`]).
    pub fn check_params(&self) -> Result<ModelMeta, ParamError> {
        self.check().map_err(ModelError::into_param_error)
    }

    /// Checks every key, that the weights are there, and that their
    /// network's width and outputs fit the metadata, loading no tensor.
    pub fn check(&self) -> Result<ModelMeta, ModelError> {
        let device = self.device()?;
        self.engine()?.resolve(&device)?;
        let source = self.source()?;
        source.must_exist()?;
        let meta = ModelMeta::resolve(&source, &self.meta)?;
        // The file's tensor shapes, read without loading the tensors.
        let shapes = crate::weights::shapes(&source)?;
        let name = source.name();
        let (width, classes) = crate::resnet::dimensions(&name, |n| shapes.get(n).cloned())?;
        meta.agrees_with(&name, width, classes)?;
        Ok(meta)
    }
}

/// The classifier: its settings, and the model once started.
pub struct CandleClassifier {
    params: CandleParams,
    section: String,
    model: Option<TerrainModel>,
}

impl CandleClassifier {
    /// A classifier for `params`; `start` loads the model.
    pub fn new(params: CandleParams, section: &str) -> Self {
        Self {
            params,
            section: section.to_string(),
            model: None,
        }
    }

    fn config_error(&self, message: ModelError) -> DeviceError {
        DeviceError::new(
            ErrorKind::Config,
            format!("[{}] candle: {message}", self.section),
        )
    }
}

impl Classifier for CandleClassifier {
    fn start(&mut self) -> Result<(), DeviceError> {
        // Checked again: the file may have changed since validation.
        let meta = self.params.check().map_err(|m| self.config_error(m))?;
        let device = self.params.device().map_err(|m| self.config_error(m))?;
        let engine = self.params.engine().map_err(|m| self.config_error(m))?;
        let source = self.params.source().map_err(|m| self.config_error(m))?;
        let mut model = TerrainModel::load_on(source, meta, &device, engine)
            .map_err(|m| self.config_error(m))?;
        // The first frame's buffers now, not beside the control loop.
        model.warm_up().map_err(|m| self.config_error(m))?;
        self.model = Some(model);
        Ok(())
    }

    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        let Self { section, model, .. } = self;
        let model = model.as_mut().ok_or_else(|| {
            DeviceError::new(ErrorKind::Other, format!("[{section}] candle: not started"))
        })?;
        model
            .classify(frame)
            .map_err(|m| DeviceError::new(ErrorKind::BadFrame, format!("[{section}] candle: {m}")))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.model = None;
        Ok(())
    }

    fn engine(&self) -> Option<ClassifierEngine> {
        if let Some(model) = &self.model {
            return Some(model.engine_report());
        }
        // Before `start`: from the settings alone (the fast engine runs on
        // the CPU only; no GPU context is made to say so).
        let isa = match self.params.device.as_str() {
            "cpu" => self.params.engine().ok()?.resolve(&Device::Cpu).ok()?,
            _ => None,
        };
        Some(crate::model::engine_report(isa))
    }
}

/// `plugin = "candle"`.
pub struct CandlePlugin;

impl Plugin for CandlePlugin {
    fn info(&self) -> PluginInfo {
        PluginInfo {
            name: "candle",
            version: env!("CARGO_PKG_VERSION"),
            summary: "ResNet-18 terrain classifier (torchvision's architecture, PyTorch weights) on candle",
            kinds: &[DeviceKind::Classifier],
        }
    }

    fn schema(&self, _kind: DeviceKind) -> ParamSchema {
        CandleParams::schema()
    }

    fn path_parameters(&self, _kind: DeviceKind) -> &'static [&'static str] {
        &["weights"]
    }

    fn validate(&self, _kind: DeviceKind, params: &toml::Table) -> Result<(), ParamError> {
        let p: CandleParams = parse_params(params)?;
        p.check_params().map(drop)
    }

    fn classifier(
        &self,
        params: &toml::Table,
        ctx: &BuildContext,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        let p: CandleParams = parse_params(params)
            .map_err(|e| exohal_hal::profile::registry::config_error(&ctx.section, e))?;
        Ok(Box::new(CandleClassifier::new(p, &ctx.section)))
    }
}
