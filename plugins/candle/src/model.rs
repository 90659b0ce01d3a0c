//! The terrain model: the network, what its outputs mean and how a frame
//! becomes its input.
//!
//! The metadata comes from the profile's keys, else from a TOML file beside
//! the weights (`model.safetensors` → `model.toml`; a built-in model has
//! its own), else the defaults:
//! classes IS, LG, DS in that order, 400x400 input, ImageNet mean and std.

use crate::error::ModelError;
use crate::fast::FastResNet18;
use crate::resnet::ResNet18;
use crate::simd::{Isa, IsaName};
use crate::weights::{Weights, WeightsSource};
use candle_core::{Device, Tensor};
use exohal_core::{Classification, ClassifierEngine, Frame, PixelFormat, Terrain};
use exohal_frames::mjpeg;
use exohal_frames::resize::Fitter;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// ImageNet's per-channel mean, as torchvision normalises.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet's per-channel standard deviation.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// What the network's outputs and inputs are.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelMeta {
    /// The network's outputs in order, each with the terrain it counts for
    /// (several outputs may count for one terrain: their probabilities add).
    pub classes: Vec<(String, Terrain)>,
    /// Input width and height, pixels.
    pub input_size: u32,
    /// The width the weights must have, when the metadata says.
    pub width: Option<usize>,
    /// Per-channel mean subtracted from RGB in [0, 1].
    pub mean: [f32; 3],
    /// Per-channel standard deviation divided by.
    pub std: [f32; 3],
}

impl Default for ModelMeta {
    fn default() -> Self {
        Self {
            classes: Terrain::ALL
                .iter()
                .map(|t| (t.abbreviation().to_string(), *t))
                .collect(),
            input_size: 400,
            width: None,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }
}

/// The metadata's keys, in the file beside the weights or in the profile;
/// each absent key keeps the value below it.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MetaKeys {
    /// Output names in order: a terrain (`"IS"`), or `"NAME=TERRAIN"`.
    pub classes: Option<Vec<String>>,
    /// Input size, pixels (square).
    pub input_size: Option<u32>,
    /// The width the weights must have (64 for torchvision's).
    pub width: Option<usize>,
    /// Per-channel mean.
    pub mean: Option<[f32; 3]>,
    /// Per-channel standard deviation.
    pub std: Option<[f32; 3]>,
}

/// `"IS"` or `"name=IS"`.
fn class(spec: &str) -> Result<(String, Terrain), ModelError> {
    let (name, terrain) = spec.split_once('=').unwrap_or((spec, spec));
    let terrain: Terrain = terrain.trim().parse().map_err(|e| {
        ModelError::param(
            "classes",
            "a terrain (IS) or name=terrain (IS-S=IS) for each class",
            format!("{spec:?}: {e}"),
        )
    })?;
    Ok((name.trim().to_string(), terrain))
}

impl ModelMeta {
    /// Checks that a network of `width` and `classes` outputs fits this
    /// metadata.
    pub fn agrees_with(&self, path: &Path, width: usize, classes: usize) -> Result<(), ModelError> {
        if let Some(w) = self.width.filter(|w| *w != width) {
            return Err(ModelError::Metadata {
                path: path.to_path_buf(),
                network: format!("width {width}"),
                meta: format!("says {w}"),
            });
        }
        if classes != self.classes.len() {
            return Err(ModelError::Metadata {
                path: path.to_path_buf(),
                network: format!("{classes} outputs"),
                meta: format!(
                    "names {} classes ({})",
                    self.classes.len(),
                    self.classes
                        .iter()
                        .map(|(n, _)| n.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        }
        Ok(())
    }

    /// The metadata file that goes with `weights`.
    pub fn file_beside(weights: &Path) -> PathBuf {
        weights.with_extension("toml")
    }

    /// `keys` over the file beside `weights` (when there is one; a
    /// built-in model's own metadata) over the defaults.
    pub fn resolve(
        weights: impl Into<WeightsSource>,
        keys: &MetaKeys,
    ) -> Result<ModelMeta, ModelError> {
        let beside: MetaKeys = match weights.into().metadata()? {
            Some((file, text)) => toml::from_str(&text).map_err(|e| ModelError::Format {
                path: file,
                why: e.message().trim().to_string(),
            })?,
            None => MetaKeys::default(),
        };
        let mut meta = ModelMeta::default();
        let classes = keys.classes.as_ref().or(beside.classes.as_ref());
        if let Some(classes) = classes {
            if classes.is_empty() {
                return Err(ModelError::param(
                    "classes",
                    "at least one class",
                    "an empty array",
                ));
            }
            meta.classes = classes.iter().map(|c| class(c)).collect::<Result<_, _>>()?;
        }
        meta.input_size = keys.input_size.or(beside.input_size).unwrap_or(400);
        if !(32..=4096).contains(&meta.input_size) {
            return Err(ModelError::param(
                "input_size",
                "32 to 4096 pixels",
                meta.input_size,
            ));
        }
        meta.width = keys.width.or(beside.width);
        meta.mean = keys.mean.or(beside.mean).unwrap_or(IMAGENET_MEAN);
        meta.std = keys.std.or(beside.std).unwrap_or(IMAGENET_STD);
        if meta.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(ModelError::param(
                "std",
                "positive numbers",
                format!("{:?}", meta.std),
            ));
        }
        Ok(meta)
    }
}

/// Which code runs the network.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Engine {
    /// [`crate::fast`]: packed weights, NHWC, the kernels of an [`Isa`]
    /// (candle's stock path where the CPU has no vector ISA the engine
    /// has kernels for, or the device is not the CPU).
    #[default]
    Fast,
    /// candle's own `conv2d` and ops, NCHW.
    Stock,
}

impl Engine {
    /// Its name in a profile (`engine = "fast"`) and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Engine::Fast => "fast",
            Engine::Stock => "stock",
        }
    }
}

impl std::str::FromStr for Engine {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, ModelError> {
        match s {
            "fast" => Ok(Engine::Fast),
            // `candle` is what profiles said before `stock`.
            "stock" | "candle" => Ok(Engine::Stock),
            other => Err(ModelError::param(
                "engine",
                "\"fast\" (packed kernels for AVX-512F or AVX2+FMA) or \"stock\" (candle's conv2d)",
                format!("{other:?}"),
            )),
        }
    }
}

/// Which kernels the fast engine runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IsaChoice {
    /// The fastest this CPU has ([`Isa::detect`]).
    #[default]
    Auto,
    /// These, or an error where the CPU lacks them.
    Named(IsaName),
}

impl std::str::FromStr for IsaChoice {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, ModelError> {
        if s == "auto" {
            return Ok(IsaChoice::Auto);
        }
        IsaName::parse(s).map(IsaChoice::Named).ok_or_else(|| {
            ModelError::param(
                "isa",
                format!(
                    "\"auto\", \"avx512f\", \"avx2\" or \"portable\" (this CPU has {})",
                    crate::simd::cpu_flags()
                ),
                format!("{s:?}"),
            )
        })
    }
}

/// The engine asked for and, for the fast one, its kernels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EngineChoice {
    pub engine: Engine,
    pub isa: IsaChoice,
}

impl From<Engine> for EngineChoice {
    fn from(engine: Engine) -> Self {
        Self {
            engine,
            isa: IsaChoice::Auto,
        }
    }
}

impl EngineChoice {
    /// The kernels that run on `device`: Some for the fast engine, None
    /// for candle's stock path. Err where the choice cannot run here (an
    /// ISA this CPU lacks, named with the CPU's flags; an ISA with the
    /// stock engine; the fast engine on a GPU by name).
    pub fn resolve(self, device: &Device) -> Result<Option<Isa>, ModelError> {
        match (self.engine, self.isa) {
            (Engine::Stock, IsaChoice::Auto) => Ok(None),
            (Engine::Stock, IsaChoice::Named(isa)) => Err(ModelError::param(
                "isa",
                "\"auto\" with engine = \"stock\" (a named ISA picks the fast engine's kernels, and engine = \"stock\" has none)",
                format!("{:?}", isa.key()),
            )),
            (Engine::Fast, IsaChoice::Named(isa)) if !device.is_cpu() => Err(ModelError::param(
                "isa",
                "\"auto\" off the CPU (the fast engine runs on the CPU, and device is not \"cpu\")",
                format!("{:?}", isa.key()),
            )),
            (Engine::Fast, _) if !device.is_cpu() => Ok(None),
            (Engine::Fast, IsaChoice::Auto) => Ok(Isa::detect()),
            (Engine::Fast, IsaChoice::Named(isa)) => Isa::require(isa).map(Some).map_err(|e| {
                ModelError::param(
                    "isa",
                    "kernels this CPU runs (or \"auto\")",
                    format!("{:?}: {e}", isa.key()),
                )
            }),
        }
    }
}

/// How reports name what runs: the fast engine with its kernels, or
/// stock.
pub fn engine_report(isa: Option<Isa>) -> ClassifierEngine {
    match isa {
        Some(isa) => ClassifierEngine {
            name: Engine::Fast.name().into(),
            isa: Some(isa.name().name().into()),
        },
        None => ClassifierEngine {
            name: Engine::Stock.name().into(),
            isa: None,
        },
    }
}

/// The network with its metadata and the buffers a frame goes through.
pub struct TerrainModel {
    net: ResNet18,
    fast: Option<FastResNet18>,
    meta: ModelMeta,
    fitter: Fitter,
    fitted: Vec<u8>,
    input: Vec<f32>,
    probabilities: Vec<f32>,
}

impl TerrainModel {
    /// Loads the weights at `source` with `meta` onto `device`, on the
    /// fast engine where it runs.
    pub fn load(
        source: impl Into<WeightsSource>,
        meta: ModelMeta,
        device: &Device,
    ) -> Result<Self, ModelError> {
        Self::load_on(source, meta, device, Engine::Fast)
    }

    /// Loads the weights at `source` with `meta` onto `device`, run by
    /// `engine` ([`EngineChoice::resolve`]: the fast engine with auto
    /// kernels runs candle's path where the CPU has none;
    /// [`Self::engine`] says which runs).
    pub fn load_on(
        source: impl Into<WeightsSource>,
        meta: ModelMeta,
        device: &Device,
        engine: impl Into<EngineChoice>,
    ) -> Result<Self, ModelError> {
        let isa = engine.into().resolve(device)?;
        let source = source.into();
        let name = source.name();
        let net = ResNet18::load(Weights::load(&source)?, device)?;
        meta.agrees_with(&name, net.width(), net.classes())?;
        let fast = match isa {
            Some(isa) => {
                Some(
                    FastResNet18::from_net(&net, isa).map_err(|source| ModelError::Pack {
                        path: name.clone(),
                        source,
                    })?,
                )
            }
            None => None,
        };
        Ok(Self {
            net,
            fast,
            probabilities: Vec::with_capacity(meta.classes.len()),
            meta,
            fitter: Fitter::new(),
            fitted: Vec::new(),
            input: Vec::new(),
        })
    }

    /// The engine that runs the network.
    pub fn engine(&self) -> Engine {
        if self.fast.is_some() {
            Engine::Fast
        } else {
            Engine::Stock
        }
    }

    /// Runs one grey frame of the input size through the network, so
    /// that the fast engine's buffers exist before the first real frame:
    /// a real-time run's first classification then allocates nothing
    /// (and, under `mlockall`, faults no page in beside the control loop).
    pub fn warm_up(&mut self) -> Result<(), ModelError> {
        let side = self.meta.input_size;
        let grey = vec![128u8; (side * side * 3) as usize];
        self.probabilities_of(&grey, side, side).map(|_| ())
    }

    /// The fast engine's kernels (None on the stock path).
    pub fn isa(&self) -> Option<Isa> {
        self.fast.as_ref().map(FastResNet18::isa)
    }

    /// What runs, as reports name it.
    pub fn engine_report(&self) -> ClassifierEngine {
        engine_report(self.isa())
    }

    /// Its metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The network.
    pub fn net(&self) -> &ResNet18 {
        &self.net
    }

    /// The network's input for an RGB8 image: fitted to the input size
    /// (centred crop, bilinear), scaled to [0, 1], normalised, NCHW.
    pub fn input(&mut self, rgb: &[u8], width: u32, height: u32) -> Result<Tensor, ModelError> {
        let size = self.meta.input_size;
        self.fitter
            .fit(rgb, width, height, size, size, &mut self.fitted)?;
        let n = (size * size) as usize;
        self.input.clear();
        self.input.resize(3 * n, 0.0);
        for (i, px) in self.fitted.chunks_exact(3).enumerate() {
            for ch in 0..3 {
                self.input[ch * n + i] =
                    (f32::from(px[ch]) / 255.0 - self.meta.mean[ch]) / self.meta.std[ch];
            }
        }
        Ok(Tensor::from_slice(
            &self.input,
            (1, 3, size as usize, size as usize),
            self.net.device(),
        )?)
    }

    /// The network's probabilities, one per class of the metadata.
    pub fn probabilities(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
    ) -> Result<Vec<f32>, ModelError> {
        self.probabilities_of(rgb, width, height)
            .map(<[f32]>::to_vec)
    }

    /// [`Self::probabilities`] into the model's own buffer: on the fast
    /// engine, a frame of the size seen before allocates nothing.
    pub fn probabilities_of(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
    ) -> Result<&[f32], ModelError> {
        let Some(fast) = self.fast.as_mut() else {
            let x = self.input(rgb, width, height)?;
            let p = self
                .net
                .probabilities(&x)
                .and_then(|p| p.flatten_all())
                .and_then(|p| p.to_vec1::<f32>())?;
            self.probabilities.clear();
            self.probabilities.extend_from_slice(&p);
            return Ok(&self.probabilities);
        };
        let size = self.meta.input_size;
        self.fitter
            .fit(rgb, width, height, size, size, &mut self.fitted)?;
        let (mean, std) = (self.meta.mean, self.meta.std);
        let side = size as usize;
        let mut input = fast.input_mut(side, side);
        for (row, fitted) in input.rows().zip(self.fitted.chunks_exact(side * 3)) {
            for (px, rgb) in row.chunks_exact_mut(3).zip(fitted.chunks_exact(3)) {
                for ch in 0..3 {
                    px[ch] = (f32::from(rgb[ch]) / 255.0 - mean[ch]) / std[ch];
                }
            }
        }
        let logits = fast.logits_of_input();
        // Softmax, shifted by the largest logit.
        let top = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        self.probabilities.clear();
        self.probabilities
            .extend(logits.iter().map(|l| (l - top).exp()));
        let sum: f32 = self.probabilities.iter().sum();
        for p in &mut self.probabilities {
            *p /= sum;
        }
        Ok(&self.probabilities)
    }

    /// A frame classified: probabilities summed per terrain, the top one
    /// with its confidence.
    pub fn classify(&mut self, frame: &Frame) -> Result<Classification, ModelError> {
        match frame.format {
            PixelFormat::Rgb8 => {
                self.probabilities_of(&frame.data, frame.width, frame.height)?;
            }
            PixelFormat::Jpeg => {
                let (w, h, rgb) = mjpeg::decode_rgb(&frame.data)?;
                self.probabilities_of(&rgb, w, h)?;
            }
        }
        let mut per_terrain = [0.0f32; 3];
        for ((_, terrain), p) in self.meta.classes.iter().zip(&self.probabilities) {
            per_terrain[terrain.index()] += p;
        }
        let (top, confidence) =
            per_terrain
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (1, f32::MIN),
                    |best, (i, p)| if p > best.1 { (i, p) } else { best },
                );
        Ok(Classification {
            t_ns: frame.t_ns,
            terrain: Terrain::from_index(top).unwrap_or(Terrain::LevelGround),
            confidence,
            probabilities: per_terrain,
        })
    }
}
