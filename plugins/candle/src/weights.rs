//! Tensors by name from a PyTorch state_dict: safetensors, or the zip
//! `.pth` that `torch.save(model.state_dict())` writes, from a file or from
//! a model built into the binary ([`crate::builtin`]). Every tensor is
//! taken by name and checked against the shape the network expects; what
//! is left over is an error too (a file of another network).

use crate::builtin::{self, BuiltinModel};
use crate::error::ModelError;
use candle_core::{DType, Device, Tensor};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where a model's weights come from: a file, or a model inside the
/// binary (`builtin:NAME`).
#[derive(Clone, Debug, PartialEq)]
pub enum WeightsSource {
    /// A safetensors file or a PyTorch `.pth` state_dict.
    File(PathBuf),
    /// A model compiled into the binary.
    Builtin(&'static BuiltinModel),
}

impl WeightsSource {
    /// `builtin:NAME` (an error listing the built-in models when there is
    /// no such model), or else a path.
    pub fn parse(spec: &str) -> Result<Self, ModelError> {
        match spec.strip_prefix(builtin::PREFIX) {
            Some(name) => builtin::find(name).map(Self::Builtin).ok_or_else(|| {
                ModelError::param(
                    "weights",
                    format!("a built-in model ({}) or a path", builtin::names()),
                    format!("{spec:?}, no such built-in model"),
                )
            }),
            None => Ok(Self::File(PathBuf::from(spec))),
        }
    }

    /// How errors name it: the path, or `builtin:NAME`.
    pub fn name(&self) -> PathBuf {
        match self {
            Self::File(path) => path.clone(),
            Self::Builtin(model) => PathBuf::from(format!("{}{}", builtin::PREFIX, model.name)),
        }
    }

    /// The metadata file that goes with the weights, as (where it is, its
    /// text): the `.toml` beside a file when there is one, a built-in
    /// model's own.
    pub fn metadata(&self) -> Result<Option<(PathBuf, String)>, ModelError> {
        match self {
            Self::File(path) => {
                let file = path.with_extension("toml");
                if !file.is_file() {
                    return Ok(None);
                }
                let text = std::fs::read_to_string(&file).map_err(|source| ModelError::Io {
                    path: file.clone(),
                    source,
                })?;
                Ok(Some((file, text)))
            }
            Self::Builtin(model) => Ok(Some((self.name(), model.metadata.to_string()))),
        }
    }

    /// Err naming the path (and the built-in models) where there are no
    /// weights to load.
    pub fn must_exist(&self) -> Result<(), ModelError> {
        if self.exists() {
            return Ok(());
        }
        Err(ModelError::NoWeights {
            path: self.name(),
            builtin: builtin::names(),
        })
    }

    /// Whether the weights are there to load.
    pub fn exists(&self) -> bool {
        match self {
            Self::File(path) => path.is_file(),
            Self::Builtin(_) => true,
        }
    }

    fn is_safetensors(&self) -> bool {
        match self {
            Self::File(path) => path.extension().is_some_and(|e| e == "safetensors"),
            Self::Builtin(_) => true,
        }
    }
}

impl From<&Path> for WeightsSource {
    fn from(path: &Path) -> Self {
        Self::File(path.to_path_buf())
    }
}

impl From<&PathBuf> for WeightsSource {
    fn from(path: &PathBuf) -> Self {
        Self::File(path.clone())
    }
}

impl From<PathBuf> for WeightsSource {
    fn from(path: PathBuf) -> Self {
        Self::File(path)
    }
}

impl From<&WeightsSource> for WeightsSource {
    fn from(source: &WeightsSource) -> Self {
        source.clone()
    }
}

/// The tensor names and shapes in a safetensors file's JSON header, read
/// from `read` (the first bytes of `path`).
fn safetensors_shapes(
    mut read: impl std::io::Read,
    path: PathBuf,
) -> Result<BTreeMap<String, Vec<usize>>, ModelError> {
    let not = |e: &dyn std::fmt::Display| ModelError::Format {
        path: path.clone(),
        why: format!("not a safetensors file ({e})"),
    };
    let mut len = [0u8; 8];
    read.read_exact(&mut len).map_err(|e| not(&e))?;
    let len = u64::from_le_bytes(len);
    if len > 100_000_000 {
        return Err(not(&format_args!("a {len}-byte header")));
    }
    let mut header = vec![0u8; len as usize];
    read.read_exact(&mut header).map_err(|e| not(&e))?;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&header).map_err(|e| not(&e))?;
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
}

/// The name and shape of every tensor in the weights at `source`, without
/// reading the tensors: a safetensors file's JSON header, or a `.pth`
/// pickle's tensor records. For checking a profile before anything loads.
pub fn shapes(
    source: impl Into<WeightsSource>,
) -> Result<BTreeMap<String, Vec<usize>>, ModelError> {
    let source = source.into();
    let format = |why: String| ModelError::Format {
        path: source.name(),
        why,
    };
    match &source {
        WeightsSource::Builtin(model) => safetensors_shapes(model.safetensors, source.name()),
        WeightsSource::File(path) if source.is_safetensors() => {
            let file = std::fs::File::open(path).map_err(|source| ModelError::Io {
                path: path.clone(),
                source,
            })?;
            safetensors_shapes(file, path.clone())
        }
        WeightsSource::File(path) => {
            let infos = candle_core::pickle::read_pth_tensor_info(path, false, None)
                .map_err(|e| format(not_a_state_dict(&e)))?;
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
}

/// Why a file candle could not read as a pickle is not a state_dict.
fn not_a_state_dict(e: &candle_core::Error) -> String {
    format!("not a PyTorch state_dict file (torch.save(model.state_dict())): {e}")
}

/// The tensors of one weights file, consumed as the network takes them.
pub struct Weights {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

impl Weights {
    /// Reads `source`: a built-in model, a `.safetensors` file by name,
    /// anything else as a PyTorch pickle (`.pth`, `.pt`, `.bin`). `module.`
    /// prefixes (a model saved from `nn.DataParallel`) are dropped.
    pub fn load(source: impl Into<WeightsSource>) -> Result<Weights, ModelError> {
        let source = source.into();
        let name = source.name();
        let err = |e: candle_core::Error| ModelError::Format {
            path: name.clone(),
            why: format!("not a safetensors file: {e}"),
        };
        let raw: Vec<(String, Tensor)> = match &source {
            WeightsSource::Builtin(model) => {
                candle_core::safetensors::load_buffer(model.safetensors, &Device::Cpu)
                    .map_err(err)?
                    .into_iter()
                    .collect()
            }
            WeightsSource::File(path) if !path.is_file() => {
                return Err(ModelError::NoWeights {
                    path: path.clone(),
                    builtin: builtin::names(),
                });
            }
            WeightsSource::File(path) if source.is_safetensors() => {
                candle_core::safetensors::load(path, &Device::Cpu)
                    .map_err(err)?
                    .into_iter()
                    .collect()
            }
            WeightsSource::File(path) => {
                candle_core::pickle::read_all(path).map_err(|e| ModelError::Format {
                    path: path.clone(),
                    why: not_a_state_dict(&e),
                })?
            }
        };
        let tensors = raw
            .into_iter()
            .map(|(k, v)| (k.strip_prefix("module.").unwrap_or(&k).to_string(), v))
            .collect();
        Ok(Weights {
            path: name,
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

    /// The file (or `builtin:NAME`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The shape of tensor `name`, if present.
    pub fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.tensors.get(name).map(|t| t.dims().to_vec())
    }

    /// Takes tensor `name` as f64, checking its shape.
    pub fn take(&mut self, name: &str, shape: &[usize]) -> Result<Tensor, ModelError> {
        let t = self
            .tensors
            .remove(name)
            .ok_or_else(|| ModelError::MissingTensor {
                path: self.path.clone(),
                tensor: name.to_string(),
                context: format!(
                    " (expected shape {shape:?}); the file has {} tensors{}",
                    self.tensors.len(),
                    self.tensors
                        .keys()
                        .next()
                        .map(|k| format!(", such as `{k}`"))
                        .unwrap_or_default()
                ),
            })?;
        if t.dims() != shape {
            return Err(ModelError::Shape {
                path: self.path.clone(),
                tensor: name.to_string(),
                found: t.dims().to_vec(),
                expected: format!("{shape:?}"),
            });
        }
        t.to_dtype(DType::F64).map_err(|source| ModelError::Tensor {
            path: self.path.clone(),
            what: format!("tensor `{name}`"),
            source: Box::new(source),
        })
    }

    /// Drops `name` if present (batch norm's `num_batches_tracked`).
    pub fn skip(&mut self, name: &str) {
        self.tensors.remove(name);
    }

    /// Fails if any tensor was not taken.
    pub fn finish(self) -> Result<(), ModelError> {
        if self.tensors.is_empty() {
            return Ok(());
        }
        Err(ModelError::Leftover {
            count: self.tensors.len(),
            names: self.tensors.into_keys().take(5).collect(),
            path: self.path,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_source_is_a_builtin_name_or_a_path() {
        let builtin = WeightsSource::parse("builtin:sim-terrain").unwrap();
        assert!(matches!(builtin, WeightsSource::Builtin(m) if m.name == "sim-terrain"));
        assert_eq!(builtin.name(), PathBuf::from("builtin:sim-terrain"));
        assert!(builtin.exists());
        let e = WeightsSource::parse("builtin:nope").unwrap_err();
        assert_eq!(e.key(), "weights");
        assert!(
            e.to_string().contains(
                "weights: expected a built-in model (builtin:sim-terrain) or a path, found \"builtin:nope\", no such built-in model"
            ),
            "{e}"
        );
        assert_eq!(
            WeightsSource::parse("models/x.pth").unwrap(),
            WeightsSource::File("models/x.pth".into())
        );
    }

    #[test]
    fn the_builtin_model_has_the_files_shapes_and_metadata() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../models/sim-terrain-resnet18.safetensors");
        let builtin = WeightsSource::parse("builtin:sim-terrain").unwrap();
        assert_eq!(shapes(&builtin).unwrap(), shapes(&file).unwrap());
        let (_, text) = builtin.metadata().unwrap().unwrap();
        let (_, beside) = WeightsSource::from(&file).metadata().unwrap().unwrap();
        assert_eq!(text, beside);
        let weights = Weights::load(&builtin).unwrap();
        assert_eq!(weights.path(), Path::new("builtin:sim-terrain"));
        assert_eq!(weights.shape("conv1.weight"), Some(vec![16, 3, 7, 7]));
    }
}
