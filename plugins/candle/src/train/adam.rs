//! Adam (Kingma and Ba 2015) as PyTorch's `torch.optim.Adam` computes it,
//! with its state open so that a checkpoint can save and restore it.
//! (candle-nn's `AdamW` keeps its moments private, so a resumed run would
//! restart them from zero and train differently from one never stopped.)

use super::error::StateError;
use candle_core::{Tensor, Var, backprop::GradStore};
use std::collections::HashMap;

/// Adam's hyper-parameters, PyTorch's defaults but the learning rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Added to the root of the second moment.
    pub eps: f64,
    /// L2 penalty added to the gradient (PyTorch's `weight_decay`).
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

struct Slot {
    name: String,
    var: Var,
    m: Var,
    v: Var,
}

/// The optimiser over a fixed set of named variables.
pub struct Adam {
    pub config: AdamConfig,
    slots: Vec<Slot>,
    steps: u64,
}

impl Adam {
    /// Adam over `vars`, moments at zero.
    pub fn new(vars: Vec<(String, Var)>, config: AdamConfig) -> candle_core::Result<Self> {
        let slots = vars
            .into_iter()
            .map(|(name, var)| {
                let zeros = var.zeros_like()?;
                Ok(Slot {
                    name,
                    m: Var::from_tensor(&zeros)?,
                    v: Var::from_tensor(&zeros.copy()?)?,
                    var,
                })
            })
            .collect::<candle_core::Result<_>>()?;
        Ok(Self {
            config,
            slots,
            steps: 0,
        })
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One update from `grads`: for each variable θ with gradient g,
    /// `m = β1 m + (1 - β1) g`, `v = β2 v + (1 - β2) g²`,
    /// `θ -= lr m̂ / (√v̂ + ε)` with the bias-corrected `m̂ = m / (1 - β1^t)`
    /// and `v̂ = v / (1 - β2^t)`. Variables without a gradient stay.
    pub fn step(&mut self, grads: &GradStore) -> candle_core::Result<()> {
        self.steps += 1;
        let c = self.config;
        let t = self.steps as i32;
        let m_scale = 1.0 / (1.0 - c.beta1.powi(t));
        let v_scale = 1.0 / (1.0 - c.beta2.powi(t));
        for slot in &self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else {
                continue;
            };
            let g = if c.weight_decay != 0.0 {
                (g + (slot.var.as_tensor() * c.weight_decay)?)?
            } else {
                g.clone()
            };
            let m = ((slot.m.as_tensor() * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            let v = ((slot.v.as_tensor() * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let update = ((&m * m_scale)? / ((&v * v_scale)?.sqrt()? + c.eps)?)?;
            let theta = (slot.var.as_tensor() - (update * c.lr)?)?;
            slot.m.set(&m)?;
            slot.v.set(&v)?;
            slot.var.set(&theta)?;
        }
        Ok(())
    }

    /// The moments as tensors named `adam.m.NAME` and `adam.v.NAME`, and the
    /// step count.
    pub fn state(&self) -> candle_core::Result<(HashMap<String, Tensor>, u64)> {
        let mut out = HashMap::with_capacity(2 * self.slots.len());
        for slot in &self.slots {
            out.insert(format!("adam.m.{}", slot.name), slot.m.as_tensor().copy()?);
            out.insert(format!("adam.v.{}", slot.name), slot.v.as_tensor().copy()?);
        }
        Ok((out, self.steps))
    }

    /// Restores what [`Adam::state`] saved, naming a missing moment.
    pub fn restore(
        &mut self,
        tensors: &HashMap<String, Tensor>,
        steps: u64,
    ) -> Result<(), StateError> {
        for slot in &self.slots {
            for (kind, var) in [("m", &slot.m), ("v", &slot.v)] {
                let key = format!("adam.{kind}.{}", slot.name);
                let t = tensors
                    .get(&key)
                    .ok_or_else(|| StateError::new(&key, "is missing"))?;
                var.set(t)
                    .map_err(|e| StateError::new(&key, format!("does not load: {e}")))?;
            }
        }
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn two_steps_match_pytorchs_adam_worked_by_hand() {
        // θ = 1, gradients 0.5 then -1, lr 0.1, PyTorch's defaults:
        // step 1: m = 0.05, v = 2.5e-4, m̂ = 0.5, v̂ = 0.25, θ = 0.9;
        // step 2: m = -0.055, v = 1.24975e-3, m̂ = -0.289474,
        // v̂ = 0.625188, θ = 0.9 + 0.1 * 0.289474 / 0.790688 = 0.936610.
        let var = Var::new(&[1.0f32], &Device::Cpu).unwrap();
        let config = AdamConfig {
            lr: 0.1,
            ..AdamConfig::default()
        };
        let mut adam = Adam::new(vec![("w".into(), var.clone())], config).unwrap();
        for (g, expected) in [(0.5f32, 0.9f32), (-1.0, 0.936_610)] {
            // loss = g * θ has gradient g.
            let loss = (var.as_tensor() * f64::from(g)).unwrap().sum_all().unwrap();
            adam.step(&loss.backward().unwrap()).unwrap();
            let theta = var.as_tensor().to_vec1::<f32>().unwrap()[0];
            assert!(
                (theta - expected).abs() < 2e-6,
                "θ {theta}, expected {expected}"
            );
        }
        let (state, steps) = adam.state().unwrap();
        assert_eq!(steps, 2);
        let m = state["adam.m.w"].to_vec1::<f32>().unwrap()[0];
        assert!((m + 0.055).abs() < 1e-7, "m {m}");
    }

    #[test]
    fn a_restored_optimiser_steps_as_the_original() {
        let device = Device::Cpu;
        let a = Var::new(&[0.3f32, -0.2], &device).unwrap();
        let b = Var::new(&[0.3f32, -0.2], &device).unwrap();
        let mut first = Adam::new(vec![("p".into(), a.clone())], AdamConfig::default()).unwrap();
        let loss = |v: &Var| v.as_tensor().sqr().unwrap().sum_all().unwrap();
        for _ in 0..3 {
            first.step(&loss(&a).backward().unwrap()).unwrap();
        }
        let (state, steps) = first.state().unwrap();
        b.set(a.as_tensor()).unwrap();
        let mut second = Adam::new(vec![("p".into(), b.clone())], AdamConfig::default()).unwrap();
        second.restore(&state, steps).unwrap();
        first.step(&loss(&a).backward().unwrap()).unwrap();
        second.step(&loss(&b).backward().unwrap()).unwrap();
        assert_eq!(
            a.as_tensor().to_vec1::<f32>().unwrap(),
            b.as_tensor().to_vec1::<f32>().unwrap()
        );
        let mut third = Adam::new(vec![("q".into(), b)], AdamConfig::default()).unwrap();
        let err = third.restore(&state, steps).unwrap_err();
        assert_eq!(err.tensor, "adam.m.q", "{err}");
        assert_eq!(err.why, "is missing");
    }
}
