//! `exohal train`: a terrain classifier trained with candle-nn on a
//! labelled image set, saved as a torchvision `state_dict` in safetensors
//! with its metadata beside it, ready for the candle plugin and for
//! PyTorch.
//!
//! The loop is PyTorch's usual one: Adam on cross-entropy, batch norm in
//! training mode, the learning rate divided by `lr_gamma`'s inverse every
//! `lr_step_epochs`, validation accuracy after every epoch, and the epoch
//! with the best validation accuracy kept. A checkpoint after every epoch
//! (weights, running statistics, Adam's moments and step, the history)
//! lets `--resume` carry on exactly where a run stopped: every random draw
//! comes from the seed and the epoch, so a resumed run trains as one that
//! never stopped. The test set is scored at the end by loading the saved
//! file through the plugin's own path (decode, fit, normalise, folded
//! network), so its figures are those of the file that ships.

mod adam;
mod data;
mod error;
mod net;

pub use adam::{Adam, AdamConfig};
pub use candle_core::Device;
pub use data::{Augment, Example, Images, Sets, Split, split};
pub use error::{StateError, TrainError};
pub use net::{TrainNet, max_pool_3x3_s2};

use crate::model::{IMAGENET_MEAN, IMAGENET_STD, MetaKeys, ModelMeta, TerrainModel};
use candle_core::{D, DType, Tensor};
use exohal_core::Terrain;
use exohal_core::confusion::{accuracy, precision};
use exohal_frames::images::{self, ImageSet};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to train.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfig {
    /// First-stage width (64: torchvision's ResNet-18).
    pub width: usize,
    /// Input side, pixels.
    pub input_size: u32,
    /// Epochs to train (a resumed run trains up to this many in all).
    pub epochs: usize,
    /// Pictures per batch.
    pub batch: usize,
    /// Adam's settings; `adam.lr` is the starting learning rate.
    pub adam: AdamConfig,
    /// The learning rate is multiplied by `lr_gamma` every this many epochs
    /// (0: never).
    pub lr_step_epochs: usize,
    /// That factor.
    pub lr_gamma: f64,
    /// Train, validation and test fractions, per class.
    pub split: Split,
    /// Seed of the split, the initial weights, the order and the
    /// augmentation.
    pub seed: u64,
    /// Augmentation of training pictures.
    pub augment: Augment,
    /// Normalisation.
    pub mean: [f32; 3],
    pub std: [f32; 3],
    /// Start from these weights (a torchvision state dict in safetensors of
    /// this width: a model trained before, to fine-tune) instead of a
    /// seeded draw.
    pub init: Option<PathBuf>,
}

impl TrainConfig {
    /// The paper's recipe (section "Computer Vision Training"): a full
    /// ResNet-18 at 400x400, Adam, batch 16, 60 epochs, learning rate 0.1
    /// divided by ten every 20 epochs, 80/10/10 split. (A learning rate of
    /// 0.1 is high for Adam; it is what the paper states.)
    pub fn paper() -> Self {
        Self {
            width: 64,
            input_size: 400,
            epochs: 60,
            batch: 16,
            adam: AdamConfig {
                lr: 0.1,
                ..AdamConfig::default()
            },
            lr_step_epochs: 20,
            lr_gamma: 0.1,
            split: Split::PAPER,
            seed: 0,
            augment: Augment::DEFAULT,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
            init: None,
        }
    }

    /// What a laptop CPU trains in minutes: width 16 (1/16 of the
    /// arithmetic), 96x96 input, 12 epochs at 1e-3, divided by ten every 5,
    /// the paper's batch and split.
    pub fn cpu() -> Self {
        Self {
            width: 16,
            input_size: 96,
            epochs: 12,
            adam: AdamConfig::default(),
            lr_step_epochs: 5,
            ..Self::paper()
        }
    }

    /// The learning rate of `epoch` (from 0).
    pub fn lr_at(&self, epoch: usize) -> f64 {
        let drops = epoch.checked_div(self.lr_step_epochs).unwrap_or(0);
        self.adam.lr * self.lr_gamma.powi(drops as i32)
    }

    fn check(&self) -> Result<(), TrainError> {
        let out_of_range = |setting, expected, found: &dyn std::fmt::Display| {
            Err(TrainError::Setting {
                setting,
                expected,
                found: found.to_string(),
            })
        };
        if self.width == 0 || self.width > 512 {
            return out_of_range("width", "1 to 512", &self.width);
        }
        if !(32..=1024).contains(&self.input_size) {
            return out_of_range("input size", "32 to 1024 pixels", &self.input_size);
        }
        if self.batch < 2 {
            return out_of_range(
                "batch",
                "at least 2 (batch norm needs two pictures)",
                &self.batch,
            );
        }
        if !(self.adam.lr.is_finite() && self.adam.lr > 0.0) {
            return out_of_range("learning rate", "a positive number", &self.adam.lr);
        }
        if !(self.lr_gamma.is_finite() && self.lr_gamma > 0.0) {
            return out_of_range("learning-rate factor", "a positive number", &self.lr_gamma);
        }
        Ok(())
    }

    /// The metadata the saved model carries.
    pub fn meta_keys(&self) -> MetaKeys {
        MetaKeys {
            classes: Some(
                Terrain::ALL
                    .iter()
                    .map(|t| t.abbreviation().to_string())
                    .collect(),
            ),
            input_size: Some(self.input_size),
            width: Some(self.width),
            mean: Some(self.mean),
            std: Some(self.std),
        }
    }
}

/// One epoch's figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// From 1.
    pub epoch: usize,
    pub lr: f64,
    /// Mean cross-entropy over the epoch's batches.
    pub train_loss: f64,
    /// Accuracy on the augmented training batches as they were trained.
    pub train_accuracy: f64,
    /// Accuracy and mean loss on the validation set (None without one).
    pub validation_accuracy: Option<f64>,
    pub validation_loss: Option<f64>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// What training reports as it goes.
pub trait Observer {
    /// Epoch `epoch` (from 1) of `epochs` starts, `batches` long.
    fn epoch_started(&mut self, _epoch: usize, _epochs: usize, _batches: usize) {}
    /// A batch is done, with its loss.
    fn batch_done(&mut self, _loss: f64) {}
    /// An epoch is done.
    fn epoch_done(&mut self, _record: &EpochRecord) {}
    /// Anything else worth saying.
    fn note(&mut self, _text: &str) {}
}

/// Reports nothing.
pub struct Quiet;
impl Observer for Quiet {}

/// What came of training.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    pub model: PathBuf,
    pub metadata: PathBuf,
    pub width: usize,
    pub input_size: u32,
    pub train_images: usize,
    pub validation_images: usize,
    pub test_images: usize,
    pub epochs: Vec<EpochRecord>,
    /// The epoch whose weights were kept (best validation accuracy; the
    /// last one without a validation set).
    pub kept_epoch: usize,
    /// `test_confusion[truth][decided]`, in IS, LG, DS order, of the saved
    /// model on the test set.
    pub test_confusion: [[u64; 3]; 3],
    /// Per-class precision on the test set, TP / (TP + FP).
    pub test_precision: BTreeMapClasses,
    pub test_accuracy: Option<f64>,
}

/// Per-class figures keyed IS, LG, DS.
pub type BTreeMapClasses = std::collections::BTreeMap<&'static str, Option<f64>>;

/// What a checkpoint folder holds besides the tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct CheckpointState {
    format: u32,
    width: usize,
    input_size: u32,
    batch: usize,
    seed: u64,
    /// The training set's files, in order, hashed.
    data_fingerprint: String,
    epochs_done: usize,
    adam_steps: u64,
    batches_seen: i64,
    history: Vec<EpochRecord>,
    best_epoch: usize,
    best_validation_accuracy: Option<f64>,
}

const CHECKPOINT_FORMAT: u32 = 1;

fn fingerprint(sets: &Sets) -> String {
    // FNV-1a over the set, label and path of every picture.
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            hash ^= u64::from(*b);
            hash = hash.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for (tag, set) in [
        (b"t", &sets.train),
        (b"v", &sets.validation),
        (b"s", &sets.test),
    ] {
        for e in set {
            eat(tag);
            eat(&[e.label as u8]);
            eat(e.path.to_string_lossy().as_bytes());
        }
    }
    format!("{hash:016x}")
}

/// Draws every weight as torchvision initialises a ResNet: convolutions
/// Kaiming-normal with fan-out (`N(0, 2 / fan_out)`), batch norm at
/// identity, the linear head uniform in `±1/sqrt(fan_in)`; from `seed`, so
/// that a run starts the same every time (candle's CPU generator cannot be
/// seeded).
fn initialise(net: &TrainNet, seed: u64, device: &Device) -> Result<(), TrainError> {
    let mut rng = StdRng::seed_from_u64(seed ^ 0x1417_1A15_E000_0001);
    let mut state = net.state_dict(0)?;
    let mut names: Vec<String> = state.keys().cloned().collect();
    names.sort();
    for name in names {
        let shape = state[&name].dims().to_vec();
        let n: usize = shape.iter().product();
        // Batch norm starts at identity as candle-nn builds it.
        let values: Vec<f32> = if shape.len() == 4 {
            let fan_out = shape[0] * shape[2] * shape[3];
            let normal = Normal::new(0.0, (2.0 / fan_out.max(1) as f64).sqrt())
                .map_err(|e| TrainError::Init(StateError::new(&name, e.to_string())))?;
            (0..n).map(|_| normal.sample(&mut rng) as f32).collect()
        } else if name.starts_with("fc.") {
            let bound = 1.0 / ((net.width() * 8) as f64).sqrt();
            (0..n)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect()
        } else {
            continue;
        };
        let t = Tensor::from_vec(values, shape, device)?;
        state.insert(name, t);
    }
    net.load_state(&state).map_err(TrainError::Init)
}

/// Loads a checkpoint's tensors.
fn read_tensors(path: &Path, device: &Device) -> Result<HashMap<String, Tensor>, TrainError> {
    candle_core::safetensors::load(path, device).map_err(|source| TrainError::Tensors {
        path: path.to_path_buf(),
        source: Box::new(source),
    })
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_tensors(tensors: &HashMap<String, Tensor>, path: &Path) -> Result<(), TrainError> {
    // Write beside, then rename: a run killed mid-write keeps the last
    // good checkpoint.
    let partial = path.with_extension("partial");
    candle_core::safetensors::save(tensors, &partial).map_err(|source| TrainError::Tensors {
        path: partial.clone(),
        source: Box::new(source),
    })?;
    std::fs::rename(&partial, path).map_err(io(path))
}

fn write_text(text: &str, path: &Path) -> Result<(), TrainError> {
    let partial = path.with_extension("partial");
    std::fs::write(&partial, text).map_err(io(&partial))?;
    std::fs::rename(&partial, path).map_err(io(path))
}

/// The network's state dict without `num_batches_tracked`, for
/// [`TrainNet::load_state`].
fn state_only(mut tensors: HashMap<String, Tensor>) -> HashMap<String, Tensor> {
    tensors.retain(|k, _| !k.starts_with("adam."));
    tensors
}

/// Confusion `[truth][decided]` and mean loss of `net` (eval mode) on
/// `examples`.
fn evaluate(
    net: &TrainNet,
    images: &mut Images,
    examples: &[(usize, &Example)],
    config: &TrainConfig,
    device: &Device,
) -> Result<([[u64; 3]; 3], f64), TrainError> {
    let mut confusion = [[0u64; 3]; 3];
    let mut loss_sum = 0.0;
    let mut rng = StdRng::seed_from_u64(0);
    let mut buffer = Vec::new();
    for chunk in examples.chunks(32) {
        let (x, y) = data::batch(
            images,
            chunk,
            Augment::NONE,
            &mut rng,
            config.mean,
            config.std,
            &mut buffer,
            device,
        )?;
        let logits = net.forward_t(&x, false)?;
        let loss =
            candle_nn::loss::cross_entropy(&logits, &y).and_then(|l| l.to_scalar::<f32>())?;
        loss_sum += f64::from(loss) * chunk.len() as f64;
        let decided: Vec<u32> = logits.argmax(D::Minus1).and_then(|t| t.to_vec1())?;
        for ((_, e), d) in chunk.iter().zip(decided) {
            confusion[e.label][d as usize] += 1;
        }
    }
    Ok((confusion, loss_sum / examples.len().max(1) as f64))
}

/// Where `out`'s checkpoints go by default: `MODEL.checkpoint/`.
pub fn default_checkpoint_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".checkpoint");
    out.with_file_name(name)
}

/// Trains on the images under `data` (a folder per class, or the CSV
/// `index`), writes the kept weights to `out` (`.safetensors`) and their
/// metadata beside it, checkpointing into `checkpoints`; with `resume`,
/// carries on from the checkpoint there.
#[allow(clippy::too_many_arguments)]
pub fn train(
    data: &Path,
    index: Option<&Path>,
    out: &Path,
    checkpoints: &Path,
    resume: bool,
    config: &TrainConfig,
    device: &Device,
    observer: &mut dyn Observer,
) -> Result<TrainReport, TrainError> {
    config.check()?;
    if out.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        return Err(TrainError::OutputName(out.to_path_buf()));
    }
    let set = ImageSet::open(data, index)?;
    let sets = split(&set, config.split, config.seed)?;
    let print = fingerprint(&sets);
    observer.note(&format!(
        "{} images: {} train, {} validation, {} test (IS/LG/DS {:?})",
        set.items.len(),
        sets.train.len(),
        sets.validation.len(),
        sets.test.len(),
        Terrain::ALL.map(|t| set.items.iter().filter(|i| i.truth == Some(t)).count()),
    ));

    let net = TrainNet::new(config.width, Terrain::ALL.len(), device)?;
    let mut adam = Adam::new(net.trainable(), config.adam)?;
    std::fs::create_dir_all(checkpoints).map_err(io(checkpoints))?;
    let state_path = checkpoints.join("state.json");
    let last_path = checkpoints.join("last.safetensors");
    let best_path = checkpoints.join("best.safetensors");
    let mut state = CheckpointState {
        format: CHECKPOINT_FORMAT,
        width: config.width,
        input_size: config.input_size,
        batch: config.batch,
        seed: config.seed,
        data_fingerprint: print.clone(),
        epochs_done: 0,
        adam_steps: 0,
        batches_seen: 0,
        history: Vec::new(),
        best_epoch: 0,
        best_validation_accuracy: None,
    };
    if resume {
        let checkpoint = |why: String| TrainError::Checkpoint {
            path: state_path.clone(),
            why,
        };
        let text = std::fs::read_to_string(&state_path).map_err(|e| {
            checkpoint(format!(
                "no checkpoint here for --resume to carry on from ({e})"
            ))
        })?;
        let saved: CheckpointState = serde_json::from_str(&text)
            .map_err(|e| checkpoint(format!("not a checkpoint's state: {e}")))?;
        let differs = |what: &str, a: String, b: String| {
            Err(checkpoint(format!(
                "the checkpoint was trained with {what} {a}, this run asks for {b}"
            )))
        };
        if saved.format != CHECKPOINT_FORMAT {
            return differs(
                "format",
                saved.format.to_string(),
                CHECKPOINT_FORMAT.to_string(),
            );
        }
        if saved.width != config.width {
            return differs("width", saved.width.to_string(), config.width.to_string());
        }
        if saved.input_size != config.input_size {
            return differs(
                "input size",
                saved.input_size.to_string(),
                config.input_size.to_string(),
            );
        }
        if saved.batch != config.batch {
            return differs("batch", saved.batch.to_string(), config.batch.to_string());
        }
        if saved.seed != config.seed {
            return differs("seed", saved.seed.to_string(), config.seed.to_string());
        }
        if saved.data_fingerprint != print {
            return differs(
                "a data set of fingerprint",
                saved.data_fingerprint.clone(),
                format!("{print} (other files or another split)"),
            );
        }
        let tensors = read_tensors(&last_path, device)?;
        let in_checkpoint = |source| TrainError::State {
            path: last_path.clone(),
            source,
        };
        adam.restore(&tensors, saved.adam_steps)
            .map_err(in_checkpoint)?;
        net.load_state(&state_only(tensors))
            .map_err(in_checkpoint)?;
        observer.note(&format!(
            "resuming after epoch {} of {}",
            saved.epochs_done, config.epochs
        ));
        state = saved;
    } else {
        if state_path.exists() {
            return Err(TrainError::Checkpoint {
                path: state_path,
                why: "a checkpoint is there; pass --resume to carry on from it, or another checkpoint folder".into(),
            });
        }
        match &config.init {
            Some(path) => {
                let starting = |e: TrainError| TrainError::StartingWeights(Box::new(e));
                let tensors = read_tensors(path, device).map_err(starting)?;
                net.load_state(&tensors).map_err(|source| {
                    starting(TrainError::State {
                        path: path.clone(),
                        source,
                    })
                })?;
                observer.note(&format!("starting from {}", path.display()));
            }
            None => initialise(&net, config.seed, device)?,
        }
    }

    // The cache slots: train pictures first, then validation, then test.
    let mut images = Images::new(
        sets.train.len() + sets.validation.len() + sets.test.len(),
        config.input_size,
    );
    let train_slots: Vec<(usize, &Example)> = sets.train.iter().enumerate().collect();
    let validation_slots: Vec<(usize, &Example)> = sets
        .validation
        .iter()
        .enumerate()
        .map(|(i, e)| (sets.train.len() + i, e))
        .collect();
    let batches = sets.train.len().div_ceil(config.batch);
    let mut buffer = Vec::new();
    for epoch in state.epochs_done..config.epochs {
        let started = Instant::now();
        let lr = config.lr_at(epoch);
        adam.config.lr = lr;
        // Every draw of this epoch comes from the seed and the epoch.
        let mut rng = StdRng::seed_from_u64(
            config.seed ^ (epoch as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let mut order = train_slots.clone();
        order.shuffle(&mut rng);
        observer.epoch_started(epoch + 1, config.epochs, batches);
        let (mut loss_sum, mut right, mut seen) = (0.0, 0u64, 0usize);
        for chunk in order.chunks(config.batch) {
            // A last batch of one picture cannot be batch-normalised.
            if chunk.len() < 2 {
                continue;
            }
            let (x, y) = data::batch(
                &mut images,
                chunk,
                config.augment,
                &mut rng,
                config.mean,
                config.std,
                &mut buffer,
                device,
            )?;
            let logits = net.forward_t(&x, true)?;
            let loss = candle_nn::loss::cross_entropy(&logits, &y)?;
            let grads = loss.backward()?;
            adam.step(&grads)?;
            state.batches_seen += 1;
            let loss = f64::from(loss.to_scalar::<f32>()?);
            if !loss.is_finite() {
                return Err(TrainError::Diverged {
                    epoch: epoch + 1,
                    loss,
                    lr,
                });
            }
            let hits = logits
                .argmax(D::Minus1)
                .and_then(|d| d.eq(&y))
                .and_then(|h| h.to_dtype(DType::U32))
                .and_then(|h| h.sum_all())
                .and_then(|h| h.to_scalar::<u32>())?;
            loss_sum += loss * chunk.len() as f64;
            right += u64::from(hits);
            seen += chunk.len();
            observer.batch_done(loss);
        }
        let (validation_accuracy, validation_loss) = if validation_slots.is_empty() {
            (None, None)
        } else {
            let (confusion, loss) = evaluate(&net, &mut images, &validation_slots, config, device)?;
            (accuracy(&confusion), Some(loss))
        };
        let record = EpochRecord {
            epoch: epoch + 1,
            lr,
            train_loss: loss_sum / seen.max(1) as f64,
            train_accuracy: right as f64 / seen.max(1) as f64,
            validation_accuracy,
            validation_loss,
            seconds: started.elapsed().as_secs_f64(),
        };
        observer.epoch_done(&record);
        let improved = match (validation_accuracy, state.best_validation_accuracy) {
            (None, _) => true,
            (Some(_), None) => true,
            (Some(a), Some(b)) => a >= b,
        };
        let weights = net.state_dict(state.batches_seen)?;
        if improved {
            state.best_epoch = epoch + 1;
            state.best_validation_accuracy = validation_accuracy;
            write_tensors(&weights, &best_path)?;
        }
        let (moments, steps) = adam.state()?;
        let mut all = weights;
        all.extend(moments);
        write_tensors(&all, &last_path)?;
        state.epochs_done = epoch + 1;
        state.adam_steps = steps;
        state.history.push(record);
        let json = serde_json::to_string_pretty(&state).map_err(|e| TrainError::Serialise {
            path: state_path.clone(),
            why: e.to_string(),
        })?;
        write_text(&json, &state_path)?;
    }
    if state.best_epoch == 0 {
        return Err(TrainError::Checkpoint {
            path: checkpoints.to_path_buf(),
            why: format!(
                "no epoch trained (the checkpoint has {} of {} already)",
                state.epochs_done, config.epochs
            ),
        });
    }

    // The kept weights and their metadata.
    std::fs::copy(&best_path, out).map_err(io(out))?;
    let metadata = ModelMeta::file_beside(out);
    let keys = config.meta_keys();
    let mut text = format!(
        "# Trained by `exohal train` on {} ({} images), epoch {} of {} kept.\n",
        data.display(),
        set.items.len(),
        state.best_epoch,
        state.epochs_done
    );
    let keys = toml::to_string(&keys).map_err(|e| TrainError::Serialise {
        path: metadata.clone(),
        why: e.to_string(),
    })?;
    text.push_str(&keys);
    write_text(&text, &metadata)?;

    // The test set, through the classifier plugin's own path.
    let meta = ModelMeta::resolve(out, &MetaKeys::default())?;
    let mut model = TerrainModel::load(out, meta, device)?;
    let mut test_confusion = [[0u64; 3]; 3];
    for e in &sets.test {
        let (w, h, rgb) = images::load(&e.path)?;
        let p = model.probabilities(&rgb, w, h)?;
        let decided = p
            .iter()
            .enumerate()
            .fold(
                (0, f32::MIN),
                |best, (i, &v)| if v > best.1 { (i, v) } else { best },
            )
            .0;
        test_confusion[e.label][decided] += 1;
    }
    let test_precision = precision(&test_confusion);
    Ok(TrainReport {
        model: out.to_path_buf(),
        metadata,
        width: config.width,
        input_size: config.input_size,
        train_images: sets.train.len(),
        validation_images: sets.validation.len(),
        test_images: sets.test.len(),
        epochs: state.history,
        kept_epoch: state.best_epoch,
        test_accuracy: accuracy(&test_confusion),
        test_confusion,
        test_precision: Terrain::ALL
            .iter()
            .map(|t| (t.abbreviation(), test_precision[t.index()]))
            .collect(),
    })
}
