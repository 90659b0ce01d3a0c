//! # exohal-candle
//!
//! The paper's terrain classifier: a ResNet-18 with torchvision's
//! architecture and key names ([`resnet`]), run with candle, loading the
//! weights PyTorch saved unchanged (`safetensors`, or the zip `.pth` of
//! `torch.save(model.state_dict())`; [`weights`]), batch norm folded into
//! the convolutions at load; [`builtin`] holds the models compiled into
//! the binary (`builtin:sim-terrain`). [`model`] adds the metadata (classes, input
//! size, normalisation) and the preprocessing of a camera frame;
//! [`plugin`] is the `candle` classifier plugin; [`error`] says why a
//! model did not load or run.

pub mod builtin;
pub mod error;
pub mod fast;
pub mod model;
pub mod plugin;
pub mod resnet;
pub mod simd;
pub mod train;
pub mod weights;
pub mod workers;

pub use error::{ModelError, PackError};
pub use fast::FastResNet18;
pub use model::{Engine, EngineChoice, IsaChoice, ModelMeta, TerrainModel};
pub use resnet::ResNet18;
pub use simd::{Isa, IsaName};
pub use weights::WeightsSource;
