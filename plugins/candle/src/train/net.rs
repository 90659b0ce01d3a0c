//! ResNet-18 with live batch norm, for training: the same topology and the
//! same tensor names as [`crate::resnet::ResNet18`] (torchvision's), so
//! what it saves loads there, and in PyTorch, unchanged.

use candle_core::{D, DType, Device, Tensor};
use candle_nn::{
    BatchNorm, BatchNormConfig, Conv2d, Conv2dConfig, Linear, Module, ModuleT, VarBuilder, VarMap,
};
use std::collections::HashMap;

use super::error::StateError;
use crate::resnet::{BATCH_NORM_EPS, block_plan};

/// torchvision's `BatchNorm2d` momentum.
const BATCH_NORM_MOMENTUM: f64 = 0.1;

fn conv(
    inputs: usize,
    outputs: usize,
    kernel: usize,
    (stride, padding): (usize, usize),
    vb: VarBuilder,
) -> candle_core::Result<Conv2d> {
    let config = Conv2dConfig {
        padding,
        stride,
        dilation: 1,
        groups: 1,
        ..Default::default()
    };
    candle_nn::conv2d_no_bias(inputs, outputs, kernel, config, vb)
}

fn bn(features: usize, vb: VarBuilder) -> candle_core::Result<BatchNorm> {
    let config = BatchNormConfig {
        eps: BATCH_NORM_EPS,
        remove_mean: true,
        affine: true,
        momentum: BATCH_NORM_MOMENTUM,
    };
    candle_nn::batch_norm(features, config, vb)
}

struct Block {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    downsample: Option<(Conv2d, BatchNorm)>,
}

impl Block {
    fn new(
        inputs: usize,
        outputs: usize,
        stride: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let downsample = if stride != 1 || inputs != outputs {
            Some((
                conv(inputs, outputs, 1, (stride, 0), vb.pp("downsample.0"))?,
                bn(outputs, vb.pp("downsample.1"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            conv1: conv(inputs, outputs, 3, (stride, 1), vb.pp("conv1"))?,
            bn1: bn(outputs, vb.pp("bn1"))?,
            conv2: conv(outputs, outputs, 3, (1, 1), vb.pp("conv2"))?,
            bn2: bn(outputs, vb.pp("bn2"))?,
            downsample,
        })
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let out = self.bn1.forward_t(&self.conv1.forward(x)?, train)?.relu()?;
        let out = self.bn2.forward_t(&self.conv2.forward(&out)?, train)?;
        let shortcut = match &self.downsample {
            Some((conv, bn)) => bn.forward_t(&conv.forward(x)?, train)?,
            None => x.clone(),
        };
        (out + shortcut)?.relu()
    }
}

/// Max pool 3x3, stride 2, padding 1, on values >= 0 (after a ReLU, so
/// zero padding is -inf padding), written as the maximum of nine strided
/// views: candle differentiates that, and not a pool whose kernel is
/// larger than its stride.
pub fn max_pool_3x3_s2(x: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let (out_h, out_w) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
    // Rows 2i + d for d in 0..3 of the padded input must exist: one zero
    // in front, and behind up to 2 * out + 2 - (1 + h).
    let x = x
        .pad_with_zeros(2, 1, 2 * out_h + 1 - h)?
        .pad_with_zeros(3, 1, 2 * out_w + 1 - w)?;
    let (n, c) = (x.dim(0)?, x.dim(1)?);
    let mut best: Option<Tensor> = None;
    for dy in 0..3 {
        let rows = x
            .narrow(2, dy, 2 * out_h)?
            .reshape((n, c, out_h, 2, 2 * out_w + 2))?
            .narrow(3, 0, 1)?
            .squeeze(3)?;
        for dx in 0..3 {
            let view = rows
                .narrow(3, dx, 2 * out_w)?
                .reshape((n, c, out_h, out_w, 2))?
                .narrow(4, 0, 1)?
                .squeeze(4)?;
            best = Some(match best {
                None => view,
                Some(b) => b.maximum(&view)?,
            });
        }
    }
    best.ok_or_else(|| candle_core::Error::Msg("empty pool".into()))
}

/// A trainable ResNet-18 of first-stage width `width` and `classes` outputs.
pub struct TrainNet {
    vars: VarMap,
    width: usize,
    classes: usize,
    conv1: Conv2d,
    bn1: BatchNorm,
    blocks: Vec<Block>,
    fc: Linear,
}

impl TrainNet {
    /// A freshly initialised network (candle's Kaiming-normal convolutions,
    /// batch norm at identity, a uniform linear head), drawn from candle's
    /// generator, which on the CPU cannot be seeded: training redraws the
    /// weights from its own seed before the first step.
    pub fn new(width: usize, classes: usize, device: &Device) -> candle_core::Result<Self> {
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, device);
        let conv1 = conv(3, width, 7, (2, 3), vb.pp("conv1"))?;
        let bn1 = bn(width, vb.pp("bn1"))?;
        let blocks = block_plan(width)
            .map(|(name, inputs, outputs, stride)| Block::new(inputs, outputs, stride, vb.pp(name)))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let fc = candle_nn::linear(8 * width, classes, vb.pp("fc"))?;
        Ok(Self {
            vars,
            width,
            classes,
            conv1,
            bn1,
            blocks,
            fc,
        })
    }

    /// First-stage width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Outputs.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Logits for a batch of normalised NCHW images; `train` uses the
    /// batch's statistics and updates the running ones, as PyTorch's
    /// `model.train()` does.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let x = self.bn1.forward_t(&self.conv1.forward(x)?, train)?.relu()?;
        let mut x = max_pool_3x3_s2(&x)?;
        for block in &self.blocks {
            x = block.forward_t(&x, train)?;
        }
        let x = x.mean(D::Minus1)?.mean(D::Minus1)?;
        self.fc.forward(&x)
    }

    /// The trainable tensors by name (batch norm's running statistics are
    /// not: they follow the batches).
    pub fn trainable(&self) -> Vec<(String, candle_core::Var)> {
        let data = self.vars.data().lock().unwrap_or_else(|e| e.into_inner());
        let mut vars: Vec<_> = data
            .iter()
            .filter(|(name, _)| !name.ends_with(".running_mean") && !name.ends_with(".running_var"))
            .map(|(name, var)| (name.clone(), var.clone()))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        vars
    }

    /// Every tensor as torchvision's `state_dict()` names it, including
    /// each batch norm's `num_batches_tracked` (`batches`, as int64).
    pub fn state_dict(&self, batches: i64) -> candle_core::Result<HashMap<String, Tensor>> {
        let data = self.vars.data().lock().unwrap_or_else(|e| e.into_inner());
        let mut out = HashMap::with_capacity(data.len() + 20);
        for (name, var) in data.iter() {
            out.insert(name.clone(), var.as_tensor().copy()?);
            if let Some(bn) = name.strip_suffix(".running_mean") {
                let count = Tensor::new(batches, var.device())?;
                out.insert(format!("{bn}.num_batches_tracked"), count);
            }
        }
        Ok(out)
    }

    /// Sets every tensor from `tensors` (a state dict this network's shape),
    /// naming the first that is missing or mis-shaped.
    pub fn load_state(&self, tensors: &HashMap<String, Tensor>) -> Result<(), StateError> {
        let data = self.vars.data().lock().unwrap_or_else(|e| e.into_inner());
        for (name, var) in data.iter() {
            let t = tensors
                .get(name)
                .ok_or_else(|| StateError::new(name, "is missing"))?;
            if t.dims() != var.dims() {
                return Err(StateError::new(
                    name,
                    format!("has shape {:?}, expected {:?}", t.dims(), var.dims()),
                ));
            }
            t.to_dtype(DType::F32)
                .and_then(|t| t.to_device(var.device()))
                .and_then(|t| var.set(&t))
                .map_err(|e| StateError::new(name, format!("does not load: {e}")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resnet::ResNet18;
    use crate::weights::Weights;

    fn ramp(shape: (usize, usize, usize, usize), seed: u64) -> Tensor {
        // Distinct values in a scrambled order, so the maximum of each
        // window is unique and sits anywhere in it.
        let n = shape.0 * shape.1 * shape.2 * shape.3;
        let values: Vec<f32> = (0..n as u64)
            .map(|i| {
                ((i.wrapping_mul(2_654_435_761).wrapping_add(seed)) % 1000) as f32 / 100.0
                    + i as f32 * 1e-4
            })
            .collect();
        Tensor::from_vec(values, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn the_differentiable_pool_is_candles_pool_on_padded_input() {
        for (h, w) in [(8, 8), (7, 9), (5, 6), (1, 1), (2, 3), (25, 25)] {
            let x = ramp((2, 3, h, w), h as u64 * 31 + w as u64);
            let reference = x
                .pad_with_zeros(2, 1, 1)
                .unwrap()
                .pad_with_zeros(3, 1, 1)
                .unwrap()
                .max_pool2d_with_stride(3, 2)
                .unwrap();
            let ours = max_pool_3x3_s2(&x).unwrap();
            assert_eq!(ours.dims(), reference.dims(), "{h}x{w}");
            let diff = (ours - reference)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap();
            assert_eq!(diff.to_scalar::<f32>().unwrap(), 0.0, "{h}x{w}");
        }
    }

    #[test]
    fn the_pool_gradient_counts_each_window_maximum() {
        // d(sum of outputs)/d(input) is how many windows take that input as
        // their maximum: compare with a count done by hand.
        let (h, w) = (7, 6);
        let x = ramp((1, 1, h, w), 5);
        let var = candle_core::Var::from_tensor(&x).unwrap();
        let y = max_pool_3x3_s2(var.as_tensor()).unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        let g: Vec<f32> = grads
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let v: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
        let mut count = vec![0f32; h * w];
        for oy in 0..(h - 1) / 2 + 1 {
            for ox in 0..(w - 1) / 2 + 1 {
                let mut best = (usize::MAX, f32::MIN);
                for dy in 0..3 {
                    for dx in 0..3 {
                        let (iy, ix) = ((2 * oy + dy) as isize - 1, (2 * ox + dx) as isize - 1);
                        if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                            continue;
                        }
                        let i = iy as usize * w + ix as usize;
                        if v[i] > best.1 {
                            best = (i, v[i]);
                        }
                    }
                }
                count[best.0] += 1.0;
            }
        }
        assert_eq!(g, count);
    }

    #[test]
    fn what_it_saves_loads_folded_and_answers_the_same() {
        let device = Device::Cpu;
        let net = TrainNet::new(4, 3, &device).unwrap();
        // A few training-mode passes move the running statistics off
        // their start, so the folding has something to fold.
        for seed in 0..3 {
            let x = ((ramp((4, 3, 40, 40), seed) - 5.0).unwrap() * 0.5).unwrap();
            net.forward_t(&x, true).unwrap();
        }
        let x = ((ramp((2, 3, 40, 40), 9) - 5.0).unwrap() * 0.4).unwrap();
        let trained = net.forward_t(&x, false).unwrap();
        let dir = std::env::temp_dir().join(format!("exohal-trainnet-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("net.safetensors");
        candle_core::safetensors::save(&net.state_dict(3).unwrap(), &path).unwrap();
        let folded = ResNet18::load(Weights::load(&path).unwrap(), &device).unwrap();
        let loaded = folded.forward(&x).unwrap();
        let diff = (trained - loaded)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap();
        let diff = diff.to_scalar::<f32>().unwrap();
        assert!(diff < 1e-4, "logits differ by {diff}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn its_state_dict_has_torchvisions_names() {
        let net = TrainNet::new(2, 3, &Device::Cpu).unwrap();
        let state = net.state_dict(7).unwrap();
        // torchvision's resnet18().state_dict() has 122 entries: 62
        // trainable tensors, 20 batch norms of 3 buffers each.
        assert_eq!(state.len(), 122);
        for name in [
            "conv1.weight",
            "bn1.num_batches_tracked",
            "layer1.0.conv1.weight",
            "layer2.0.downsample.0.weight",
            "layer2.0.downsample.1.running_var",
            "layer4.1.bn2.bias",
            "fc.weight",
            "fc.bias",
        ] {
            assert!(state.contains_key(name), "{name}");
        }
        assert_eq!(state["bn1.num_batches_tracked"].dtype(), DType::I64);
        assert_eq!(
            state["bn1.num_batches_tracked"].to_scalar::<i64>().unwrap(),
            7
        );
        assert_eq!(net.trainable().len(), 62);
    }
}
