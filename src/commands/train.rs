//! `exohal train`: the candle ResNet-18 terrain classifier trained on
//! labelled images.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct TrainArgs {
    /// The images: a folder per class, or with --index a CSV.
    #[arg(long)]
    data: PathBuf,
    /// A CSV index of `filename,category` rows (StairNet/ExoNet style).
    #[arg(long)]
    index: Option<PathBuf>,
    /// Where the model goes (MODEL.safetensors; MODEL.toml beside it).
    #[arg(long)]
    out: PathBuf,
    /// cpu or paper.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Epochs in all.
    #[arg(long)]
    epochs: Option<usize>,
    /// Pictures per batch.
    #[arg(long)]
    batch: Option<usize>,
    /// Starting learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Multiply the learning rate by --lr-gamma every this many epochs.
    #[arg(long)]
    lr_step: Option<usize>,
    /// That factor.
    #[arg(long)]
    lr_gamma: Option<f64>,
    /// Adam's L2 penalty (PyTorch's weight_decay).
    #[arg(long)]
    weight_decay: Option<f64>,
    /// First-stage width of the ResNet-18 (64: torchvision's).
    #[arg(long)]
    width: Option<usize>,
    /// Input side, pixels.
    #[arg(long)]
    input_size: Option<u32>,
    /// train,validation,test fractions per class.
    #[arg(long)]
    split: Option<String>,
    /// Seed of the split, initial weights, order and augmentation.
    #[arg(long)]
    seed: Option<u64>,
    /// Train on the pictures as they are.
    #[arg(long)]
    no_augment: bool,
    /// Also crop a random square of at least this fraction of the side and
    /// scale it back (1: no crop, the default; labels that depend on what
    /// is at a picture's edges, as the terrain ahead does, suffer crops).
    #[arg(long)]
    crop: Option<f64>,
    /// The checkpoint folder (default MODEL.checkpoint beside MODEL).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Carry on from the checkpoint.
    #[arg(long)]
    resume: bool,
    /// Start from these weights (MODEL.safetensors of the same width, e.g.
    /// a model trained before) instead of a seeded draw: fine-tuning.
    #[arg(long, value_name = "MODEL.safetensors", conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Also write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn train(args: &TrainArgs) -> Result<()> {
    use exohal_candle::train::{Augment, Split, TrainConfig};
    let mut config = match args.preset.as_str() {
        "cpu" => TrainConfig::cpu(),
        "paper" => TrainConfig::paper(),
        other => anyhow::bail!("--preset {other:?}: expected cpu or paper"),
    };
    if let Some(v) = args.epochs {
        config.epochs = v;
    }
    if let Some(v) = args.batch {
        config.batch = v;
    }
    if let Some(v) = args.lr {
        config.adam.lr = v;
    }
    if let Some(v) = args.lr_step {
        config.lr_step_epochs = v;
    }
    if let Some(v) = args.lr_gamma {
        config.lr_gamma = v;
    }
    if let Some(v) = args.weight_decay {
        config.adam.weight_decay = v;
    }
    if let Some(v) = args.width {
        config.width = v;
    }
    if let Some(v) = args.input_size {
        config.input_size = v;
    }
    if let Some(v) = &args.split {
        config.split = Split::parse(v).map_err(anyhow::Error::msg)?;
    }
    if let Some(v) = args.seed {
        config.seed = v;
    }
    if let Some(crop) = args.crop {
        if !(0.3..=1.0).contains(&crop) {
            anyhow::bail!("--crop: expected a fraction from 0.3 to 1, got {crop}");
        }
        config.augment.min_crop = crop;
    }
    if args.no_augment {
        config.augment = Augment::NONE;
    }
    config.init = args.init.clone();
    let checkpoint = args
        .checkpoint
        .clone()
        .unwrap_or_else(|| exohal_candle::train::default_checkpoint_dir(&args.out));
    let report = exohal::train_cli::train(
        &args.data,
        args.index.as_deref(),
        &args.out,
        &checkpoint,
        args.resume,
        &config,
    )
    .map_err(anyhow::Error::msg)?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n").with_context(|| path.display().to_string())?;
    }
    Ok(())
}
