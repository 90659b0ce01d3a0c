//! Tensors by name from a PyTorch state_dict: safetensors, or the zip
//! `.pth` that `torch.save(model.state_dict())` writes. Every tensor is
//! taken by name and checked against the shape the network expects; what
//! is left over is an error too (a file of another network).

use candle_core::{DType, Device, Tensor};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The name and shape of every tensor in the weights file at `path`,
/// without reading the tensors: a safetensors file's JSON header, or a
/// `.pth` pickle's tensor records. For checking a profile before anything
/// loads.
pub fn shapes(path: &Path) -> Result<BTreeMap<String, Vec<usize>>, String> {
    let err = |m: String| format!("{}: {m}", path.display());
    if path.extension().is_some_and(|e| e == "safetensors") {
        use std::io::Read;
        let mut file = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
        let mut len = [0u8; 8];
        file.read_exact(&mut len)
            .map_err(|e| err(format!("not a safetensors file ({e})")))?;
        let len = u64::from_le_bytes(len);
        if len > 100_000_000 {
            return Err(err(format!("not a safetensors file (a {len}-byte header)")));
        }
        let mut header = vec![0u8; len as usize];
        file.read_exact(&mut header)
            .map_err(|e| err(format!("not a safetensors file ({e})")))?;
        let header: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&header)
            .map_err(|e| err(format!("not a safetensors file ({e})")))?;
        Ok(header
            .iter()
            .filter(|(k, _)| *k != "__metadata__")
            .filter_map(|(k, v)| {
                let shape = v.get("shape")?.as_array()?;
                let shape = shape
                    .iter()
                    .map(|d| d.as_u64().map(|d| d as usize))
                    .collect::<Option<Vec<_>>>()?;
                Some((k.strip_prefix("module.").unwrap_or(k).to_string(), shape))
            })
            .collect())
    } else {
        let infos = candle_core::pickle::read_pth_tensor_info(path, false, None).map_err(|e| {
            err(format!(
                "not a PyTorch state_dict file (torch.save(model.state_dict())): {e}"
            ))
        })?;
        Ok(infos
            .into_iter()
            .map(|i| {
                let name = i
                    .name
                    .strip_prefix("module.")
                    .unwrap_or(&i.name)
                    .to_string();
                (name, i.layout.dims().to_vec())
            })
            .collect())
    }
}

/// The tensors of one weights file, consumed as the network takes them.
pub struct Weights {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

impl Weights {
    /// Reads `path`: `.safetensors` by name, anything else as a PyTorch
    /// pickle (`.pth`, `.pt`, `.bin`). `module.` prefixes (a model saved
    /// from `nn.DataParallel`) are dropped.
    pub fn load(path: &Path) -> Result<Weights, String> {
        let err = |e: candle_core::Error| format!("{}: {e}", path.display());
        if !path.is_file() {
            return Err(format!("{}: no such weights file", path.display()));
        }
        let safetensors = path.extension().is_some_and(|e| e == "safetensors");
        let raw: Vec<(String, Tensor)> = if safetensors {
            candle_core::safetensors::load(path, &Device::Cpu)
                .map_err(err)?
                .into_iter()
                .collect()
        } else {
            candle_core::pickle::read_all(path).map_err(|e| {
                format!(
                    "{}: not a PyTorch state_dict file (torch.save(model.state_dict())): {e}",
                    path.display()
                )
            })?
        };
        let tensors = raw
            .into_iter()
            .map(|(k, v)| (k.strip_prefix("module.").unwrap_or(&k).to_string(), v))
            .collect();
        Ok(Weights {
            path: path.to_path_buf(),
            tensors,
        })
    }

    /// Weights from tensors already in memory (tests).
    pub fn from_tensors(path: &str, tensors: BTreeMap<String, Tensor>) -> Weights {
        Weights {
            path: PathBuf::from(path),
            tensors,
        }
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The shape of tensor `name`, if present.
    pub fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.tensors.get(name).map(|t| t.dims().to_vec())
    }

    /// Takes tensor `name` as f64, checking its shape.
    pub fn take(&mut self, name: &str, shape: &[usize]) -> Result<Tensor, String> {
        let t = self.tensors.remove(name).ok_or_else(|| {
            format!(
                "{}: tensor `{name}` is missing (expected shape {shape:?}); the file has {} tensors{}",
                self.path.display(),
                self.tensors.len(),
                self.tensors
                    .keys()
                    .next()
                    .map(|k| format!(", such as `{k}`"))
                    .unwrap_or_default()
            )
        })?;
        if t.dims() != shape {
            return Err(format!(
                "{}: tensor `{name}` has shape {:?}, expected {shape:?}",
                self.path.display(),
                t.dims()
            ));
        }
        t.to_dtype(DType::F64)
            .map_err(|e| format!("{}: tensor `{name}`: {e}", self.path.display()))
    }

    /// Drops `name` if present (batch norm's `num_batches_tracked`).
    pub fn skip(&mut self, name: &str) {
        self.tensors.remove(name);
    }

    /// Fails if any tensor was not taken.
    pub fn finish(self) -> Result<(), String> {
        if self.tensors.is_empty() {
            return Ok(());
        }
        let names: Vec<&str> = self.tensors.keys().take(5).map(String::as_str).collect();
        Err(format!(
            "{}: {} tensors are not part of a ResNet-18 ({}{}): is this a state_dict of another network?",
            self.path.display(),
            self.tensors.len(),
            names.join(", "),
            if self.tensors.len() > names.len() {
                ", ..."
            } else {
                ""
            }
        ))
    }
}
