//! Why a model did not load, check or run, and why the fast engine could
//! not pack a network: each names the file, the tensor or the key.

use exohal_frames::mjpeg::FrameError;
use exohal_hal::plugin::params::ParamError;
use std::path::PathBuf;

/// Why a terrain model did not load or classify.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A key of the classifier's parameters (or of the metadata) whose
    /// value cannot work here: `device = "cuda"` in a build without CUDA,
    /// an ISA this CPU lacks, a class that names no terrain.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The weights, or the metadata beside them, could not be read.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// No weights at the path the profile names.
    #[error(
        "{}: no such file (`weights` names a safetensors file, a PyTorch .pth state_dict, or a built-in model: {builtin})",
        .path.display()
    )]
    NoWeights {
        /// The path.
        path: PathBuf,
        /// The built-in models, listed.
        builtin: String,
    },
    /// A file that is not what it should be: not safetensors, not a
    /// PyTorch state_dict, metadata that is not TOML of its keys.
    #[error("{}: {why}", .path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What it is not.
        why: String,
    },
    /// A tensor the network needs is not in the file.
    #[error("{}: tensor `{tensor}` is missing{context}", .path.display())]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// torchvision's name of it.
        tensor: String,
        /// What the file has instead, or what the absence means.
        context: String,
    },
    /// A tensor of the wrong shape.
    #[error("{}: tensor `{tensor}` has shape {found:?}, expected {expected}", .path.display())]
    Shape {
        /// The file.
        path: PathBuf,
        /// Its name.
        tensor: String,
        /// Its shape in the file.
        found: Vec<usize>,
        /// The shape the network needs, as written (`[width, 3, 7, 7]`).
        expected: String,
    },
    /// Tensors that are no part of a ResNet-18.
    #[error(
        "{}: {count} tensors are not part of a ResNet-18 ({}): is this a state_dict of another network?",
        .path.display(),
        some_of(*.count, .names)
    )]
    Leftover {
        /// The file.
        path: PathBuf,
        /// How many.
        count: usize,
        /// The first few.
        names: Vec<String>,
    },
    /// The network's shape disagrees with its metadata.
    #[error("{}: the network has {network}, its metadata {meta}", .path.display())]
    Metadata {
        /// The weights.
        path: PathBuf,
        /// What the network has (`width 32`, `3 outputs`).
        network: String,
        /// What the metadata says.
        meta: String,
    },
    /// candle failed on a tensor of the file.
    #[error("{}: {what}: {source}", .path.display())]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor, or the step (`folding `bn1` into `conv1``).
        what: String,
        /// candle's error (boxed: it is large, and errors are rare).
        #[source]
        source: Box<candle_core::Error>,
    },
    /// The fast engine could not pack the network.
    #[error("{}: {source}", .path.display())]
    Pack {
        /// The weights.
        path: PathBuf,
        /// Why.
        #[source]
        source: PackError,
    },
    /// A frame that does not decode or fit the input.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// candle failed while running the network.
    #[error(transparent)]
    Candle(Box<candle_core::Error>),
}

impl From<candle_core::Error> for ModelError {
    fn from(e: candle_core::Error) -> Self {
        Self::Candle(Box::new(e))
    }
}

impl ModelError {
    /// The classifier's key the error is with: the key of a
    /// [`Self::Param`], else `weights` (the file, its tensors and its
    /// metadata all come from there).
    pub fn key(&self) -> &str {
        match self {
            Self::Param(e) => &e.key,
            _ => "weights",
        }
    }

    /// The error as the host reports a parameter's: a [`Self::Param`] as
    /// it is, anything else as the `weights` key's.
    pub fn into_param_error(self) -> ParamError {
        match self {
            Self::Param(e) => e,
            other => ParamError::new("weights", "a model that loads and fits its metadata", other),
        }
    }

    pub(crate) fn param(
        key: &str,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> Self {
        Self::Param(ParamError::new(key, expected, found))
    }
}

/// `names`, and `...` where they are some of `count`.
fn some_of(count: usize, names: &[String]) -> String {
    let more = if count > names.len() { ", ..." } else { "" };
    format!("{}{more}", names.join(", "))
}

/// Why the fast engine could not pack a convolution or a network.
#[derive(Debug, thiserror::Error)]
pub enum PackError {
    /// A layer the fast engine has no kernels for.
    #[error("{0}")]
    Unsupported(String),
    /// Weights or biases of the wrong length for the layer's shape.
    #[error(
        "{layer} {inputs} -> {outputs}: {weights} weights and {biases} biases, expected {expected_weights} and {outputs}"
    )]
    Length {
        /// The kind of layer (`a 3x3 convolution`, `Winograd 3x3 convolution`).
        layer: String,
        /// Input channels.
        inputs: usize,
        /// Output channels.
        outputs: usize,
        /// Weights given.
        weights: usize,
        /// Biases given.
        biases: usize,
        /// Weights expected.
        expected_weights: usize,
    },
    /// The ISA asked for is not on this CPU.
    #[error("the {isa} kernels need {needs} and this CPU has {cpu}")]
    Isa {
        /// The kernels.
        isa: &'static str,
        /// The CPU features they need.
        needs: &'static str,
        /// What this CPU has.
        cpu: String,
    },
    /// candle failed reading the layer's tensors.
    #[error(transparent)]
    Candle(Box<candle_core::Error>),
}

impl From<candle_core::Error> for PackError {
    fn from(e: candle_core::Error) -> Self {
        Self::Candle(Box::new(e))
    }
}
