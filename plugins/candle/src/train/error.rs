//! Why training stopped: each error names the setting, the file or the
//! tensor.

use crate::error::ModelError;
use exohal_frames::images::ImageError;
use exohal_frames::mjpeg::FrameError;
use std::path::PathBuf;

/// Why `exohal train` could not train, checkpoint or save.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A setting out of its range.
    #[error("{setting}: expected {expected}, found {found}")]
    Setting {
        /// The setting (`width`, `split`).
        setting: &'static str,
        /// What it takes.
        expected: &'static str,
        /// What it was.
        found: String,
    },
    /// The model is written as safetensors and must be named so.
    #[error("{}: the model is written as safetensors; name it MODEL.safetensors", .0.display())]
    OutputName(PathBuf),
    /// The image set did not load.
    #[error(transparent)]
    Images(#[from] ImageError),
    /// The image set cannot be split for training: an unlabelled picture,
    /// a class with no pictures or none left after the split.
    #[error("{}: {why}", .path.display())]
    Data {
        /// The picture or the folder.
        path: PathBuf,
        /// What is missing.
        why: String,
    },
    /// A file that could not be read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint that does not go with this run, or is not there.
    #[error("{}: {why}", .path.display())]
    Checkpoint {
        /// The checkpoint's file.
        path: PathBuf,
        /// What differs.
        why: String,
    },
    /// A saved state (a checkpoint, `--init` weights) with a tensor that is
    /// missing, mis-shaped or does not load.
    #[error("{}: {source}", .path.display())]
    State {
        /// The file.
        path: PathBuf,
        /// The tensor.
        #[source]
        source: StateError,
    },
    /// The weights to start from (`TrainConfig::init`, `--init`) do not
    /// load into this network.
    #[error("--init: {0}")]
    StartingWeights(#[source] Box<TrainError>),
    /// The network's first weights could not be drawn or set.
    #[error("initial weights: {0}")]
    Init(#[source] StateError),
    /// A checkpoint's state or the model's metadata that would not
    /// serialise.
    #[error("{}: does not serialise: {why}", .path.display())]
    Serialise {
        /// The file it was for.
        path: PathBuf,
        /// The serialiser's reason.
        why: String,
    },
    /// Tensors candle could not read or write to the file.
    #[error("{}: {source}", .path.display())]
    Tensors {
        /// The file.
        path: PathBuf,
        /// candle's error (boxed: it is large).
        #[source]
        source: Box<candle_core::Error>,
    },
    /// The loss is no longer a number.
    #[error("epoch {epoch}: the loss is {loss} (diverged: lower the learning rate, now {lr})")]
    Diverged {
        /// The epoch, from 1.
        epoch: usize,
        /// The loss.
        loss: f64,
        /// The learning rate.
        lr: f64,
    },
    /// The saved model did not load back through the plugin's path.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A test picture that does not fit the input.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// candle failed on the network.
    #[error(transparent)]
    Candle(Box<candle_core::Error>),
}

impl From<candle_core::Error> for TrainError {
    fn from(e: candle_core::Error) -> Self {
        Self::Candle(Box::new(e))
    }
}

/// A tensor of a saved state that is missing, mis-shaped or does not load.
#[derive(Debug, thiserror::Error)]
#[error("tensor `{tensor}` {why}")]
pub struct StateError {
    /// Its name.
    pub tensor: String,
    /// What is wrong (`is missing`, `has shape [3], expected [4]`).
    pub why: String,
}

impl StateError {
    pub(crate) fn new(tensor: &str, why: impl Into<String>) -> Self {
        Self {
            tensor: tensor.to_string(),
            why: why.into(),
        }
    }
}
