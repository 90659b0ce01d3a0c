//! ResNet-18 as torchvision builds it (He et al. 2016; torchvision's
//! `resnet18`): a 7x7/2 convolution, 3x3/2 max pool, four stages of two
//! basic blocks (widths w, 2w, 4w, 8w, the last three starting with a
//! stride of 2 and a 1x1 downsample), global average pool, a linear head.
//! torchvision's width is w = 64; any w works, with the same key names.
//!
//! Batch norm is folded into the convolution before it at load: for
//! `y = gamma (conv(x) - mean) / sqrt(var + eps) + beta`, the convolution's
//! weights are scaled by `gamma / sqrt(var + eps)` per output channel and
//! the bias becomes `beta - mean gamma / sqrt(var + eps)` (computed in f64,
//! stored in f32), so inference runs convolutions only.

use crate::error::ModelError;
use crate::weights::Weights;
use candle_core::{D, DType, Device, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Linear, Module};

/// torchvision's `BatchNorm2d` epsilon.
pub const BATCH_NORM_EPS: f64 = 1e-5;

/// A convolution with its batch norm folded in.
fn conv_bn(
    w: &mut Weights,
    conv: &str,
    bn: &str,
    (inputs, outputs, kernel): (usize, usize, usize),
    (stride, padding): (usize, usize),
    device: &Device,
) -> Result<Conv2d, ModelError> {
    let weight = w.take(
        &format!("{conv}.weight"),
        &[outputs, inputs, kernel, kernel],
    )?;
    let gamma = w.take(&format!("{bn}.weight"), &[outputs])?;
    let beta = w.take(&format!("{bn}.bias"), &[outputs])?;
    let mean = w.take(&format!("{bn}.running_mean"), &[outputs])?;
    let var = w.take(&format!("{bn}.running_var"), &[outputs])?;
    w.skip(&format!("{bn}.num_batches_tracked"));
    let fold = || -> candle_core::Result<(Tensor, Tensor)> {
        let scale = (gamma / (var + BATCH_NORM_EPS)?.sqrt()?)?;
        let weight = weight.broadcast_mul(&scale.reshape((outputs, 1, 1, 1))?)?;
        let bias = (beta - (mean * &scale)?)?;
        Ok((
            weight.to_dtype(DType::F32)?.to_device(device)?,
            bias.to_dtype(DType::F32)?.to_device(device)?,
        ))
    };
    let (weight, bias) = fold().map_err(|source| ModelError::Tensor {
        path: w.path().to_path_buf(),
        what: format!("folding `{bn}` into `{conv}`"),
        source: Box::new(source),
    })?;
    Ok(Conv2d::new(
        weight,
        Some(bias),
        Conv2dConfig {
            padding,
            stride,
            dilation: 1,
            groups: 1,
            ..Default::default()
        },
    ))
}

/// torchvision's `BasicBlock`: two 3x3 convolutions and the shortcut.
struct BasicBlock {
    conv1: Conv2d,
    conv2: Conv2d,
    downsample: Option<Conv2d>,
}

impl BasicBlock {
    fn load(
        w: &mut Weights,
        name: &str,
        inputs: usize,
        outputs: usize,
        stride: usize,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let conv1 = conv_bn(
            w,
            &format!("{name}.conv1"),
            &format!("{name}.bn1"),
            (inputs, outputs, 3),
            (stride, 1),
            device,
        )?;
        let conv2 = conv_bn(
            w,
            &format!("{name}.conv2"),
            &format!("{name}.bn2"),
            (outputs, outputs, 3),
            (1, 1),
            device,
        )?;
        let downsample = if stride != 1 || inputs != outputs {
            Some(conv_bn(
                w,
                &format!("{name}.downsample.0"),
                &format!("{name}.downsample.1"),
                (inputs, outputs, 1),
                (stride, 0),
                device,
            )?)
        } else {
            None
        };
        Ok(Self {
            conv1,
            conv2,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let out = self.conv2.forward(&self.conv1.forward(x)?.relu()?)?;
        let shortcut = match &self.downsample {
            Some(d) => d.forward(x)?,
            None => x.clone(),
        };
        (out + shortcut)?.relu()
    }
}

/// The width (`conv1.weight`'s output channels) and class count
/// (`fc.weight`'s rows) of the ResNet-18 whose tensor shapes `shape` gives.
pub fn dimensions(
    path: &std::path::Path,
    shape: impl Fn(&str) -> Option<Vec<usize>>,
) -> Result<(usize, usize), ModelError> {
    let shape_error = |tensor: &str, found: Vec<usize>, expected: String| ModelError::Shape {
        path: path.to_path_buf(),
        tensor: tensor.into(),
        found,
        expected,
    };
    let missing = |tensor: &str, context: &str| ModelError::MissingTensor {
        path: path.to_path_buf(),
        tensor: tensor.into(),
        context: context.into(),
    };
    let width = match shape("conv1.weight") {
        Some(s) if s.len() == 4 && s[1] == 3 && s[2] == 7 && s[3] == 7 && s[0] > 0 => s[0],
        Some(s) => {
            return Err(shape_error(
                "conv1.weight",
                s,
                "[width, 3, 7, 7] (torchvision's ResNet-18 stem)".into(),
            ));
        }
        None => {
            return Err(missing(
                "conv1.weight",
                ": not a torchvision ResNet state_dict",
            ));
        }
    };
    let classes = match shape("fc.weight") {
        Some(s) if s.len() == 2 && s[1] == 8 * width && s[0] > 0 => s[0],
        Some(s) => {
            return Err(shape_error(
                "fc.weight",
                s,
                format!("[classes, {}]", 8 * width),
            ));
        }
        None => return Err(missing("fc.weight", "")),
    };
    Ok((width, classes))
}

/// The eight basic blocks of a ResNet-18 of first-stage width `width`, in
/// order: torchvision's name (`layer1.0` ... `layer4.1`), input and output
/// channels, stride. Each stage after the first halves the resolution in
/// its first block and doubles the width.
pub fn block_plan(width: usize) -> impl Iterator<Item = (String, usize, usize, usize)> {
    [(width, 1), (2 * width, 2), (4 * width, 2), (8 * width, 2)]
        .into_iter()
        .enumerate()
        .flat_map(move |(stage, (outputs, stride))| {
            let inputs = if stage == 0 { width } else { outputs / 2 };
            [
                (format!("layer{}.0", stage + 1), inputs, outputs, stride),
                (format!("layer{}.1", stage + 1), outputs, outputs, 1),
            ]
        })
}

/// A ResNet-18 with batch norm folded in, ready for inference.
pub struct ResNet18 {
    width: usize,
    classes: usize,
    stem: Conv2d,
    blocks: Vec<BasicBlock>,
    fc: Linear,
    device: Device,
}

impl ResNet18 {
    /// Builds the network from `weights`, whose width (`conv1.weight`'s
    /// output channels) and class count (`fc.weight`'s rows) it reads. Every
    /// tensor must be there with torchvision's name and shape, and nothing
    /// else may be.
    pub fn load(mut weights: Weights, device: &Device) -> Result<Self, ModelError> {
        let (width, classes) = dimensions(weights.path(), |name| weights.shape(name))?;
        let stem = conv_bn(&mut weights, "conv1", "bn1", (3, width, 7), (2, 3), device)?;
        let mut blocks = Vec::with_capacity(8);
        for (name, inputs, outputs, stride) in block_plan(width) {
            blocks.push(BasicBlock::load(
                &mut weights,
                &name,
                inputs,
                outputs,
                stride,
                device,
            )?);
        }
        let fc_weight = weights.take("fc.weight", &[classes, 8 * width])?;
        let fc_bias = weights.take("fc.bias", &[classes])?;
        let to = |t: Tensor| t.to_dtype(DType::F32).and_then(|t| t.to_device(device));
        let tensor = |what: &'static str| {
            let path = weights.path().to_path_buf();
            move |source| ModelError::Tensor {
                path,
                what: what.into(),
                source: Box::new(source),
            }
        };
        let fc = Linear::new(
            to(fc_weight).map_err(tensor("tensor `fc.weight`"))?,
            Some(to(fc_bias).map_err(tensor("tensor `fc.bias`"))?),
        );
        weights.finish()?;
        Ok(Self {
            width,
            classes,
            stem,
            blocks,
            fc,
            device: device.clone(),
        })
    }

    /// The width of the first stage (64 for torchvision's).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of outputs.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Where it runs.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Logits for a batch `x` of normalised images, NCHW f32.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let x = self.stem.forward(x)?.relu()?;
        // Max pool 3x3/2 with padding 1. torchvision pads with -inf; after
        // the ReLU every value is >= 0, so zeros pad the same.
        let x = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
        let mut x = x.max_pool2d_with_stride(3, 2)?;
        for block in &self.blocks {
            x = block.forward(&x)?;
        }
        let x = x.mean(D::Minus1)?.mean(D::Minus1)?;
        self.fc.forward(&x)
    }

    /// The stem, each block's (conv1, conv2, downsample) and the head, batch
    /// norm folded: what [`crate::fast`] packs.
    #[allow(clippy::type_complexity)]
    pub(crate) fn layers(&self) -> (&Conv2d, Vec<(&Conv2d, &Conv2d, Option<&Conv2d>)>, &Linear) {
        let blocks = self
            .blocks
            .iter()
            .map(|b| (&b.conv1, &b.conv2, b.downsample.as_ref()))
            .collect();
        (&self.stem, blocks, &self.fc)
    }

    /// Softmax probabilities for a batch `x`.
    pub fn probabilities(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        candle_nn::ops::softmax(&self.forward(x)?, D::Minus1)
    }
}
