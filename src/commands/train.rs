//! `exohal train`: the candle ResNet-18 terrain classifier trained on
//! labelled images.

use anyhow::{Context, Result};
use clap::Args;
use exohal_candle::train::{EpochRecord, Observer, TrainConfig, TrainReport};
use exohal_hal::run::report::percent;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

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
    let report = train_and_print(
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

/// Progress on stderr (bars only on a terminal), figures on stdout.
struct Terminal {
    bar: Option<ProgressBar>,
}

impl Observer for Terminal {
    fn epoch_started(&mut self, epoch: usize, epochs: usize, batches: usize) {
        let bar = ProgressBar::new(batches as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "epoch {prefix} [{bar:30}] {pos}/{len} batches {msg} ({elapsed}, {eta} left)",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("{epoch}/{epochs}"));
        self.bar = Some(bar);
    }

    fn batch_done(&mut self, loss: f64) {
        if let Some(bar) = &self.bar {
            bar.set_message(format!("loss {loss:.3}"));
            bar.inc(1);
        }
    }

    fn epoch_done(&mut self, r: &EpochRecord) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        let validation = match (r.validation_accuracy, r.validation_loss) {
            (Some(a), Some(l)) => format!("validation loss {l:.3} accuracy {:.1} %", 100.0 * a),
            _ => "no validation set".into(),
        };
        println!(
            "epoch {:>3}  lr {:.0e}  train loss {:.3} accuracy {:.1} %  {validation}  {:.1} s",
            r.epoch,
            r.lr,
            r.train_loss,
            100.0 * r.train_accuracy,
            r.seconds
        );
    }

    fn note(&mut self, text: &str) {
        println!("{text}");
    }
}

/// Trains on the CPU with `config` and prints the report.
fn train_and_print(
    data: &Path,
    index: Option<&Path>,
    out: &Path,
    checkpoint: &Path,
    resume: bool,
    config: &TrainConfig,
) -> Result<TrainReport, String> {
    println!(
        "ResNet-18 width {}, {}x{} input, batch {}, Adam lr {} x{} every {} epochs, {} epochs, seed {}",
        config.width,
        config.input_size,
        config.input_size,
        config.batch,
        config.adam.lr,
        config.lr_gamma,
        config.lr_step_epochs,
        config.epochs,
        config.seed
    );
    let mut terminal = Terminal { bar: None };
    let device = exohal_candle::train::Device::Cpu;
    let report = exohal_candle::train::train(
        data,
        index,
        out,
        checkpoint,
        resume,
        config,
        &device,
        &mut terminal,
    )
    .map_err(|e| e.to_string())?;
    print!("{}", render(&report));
    Ok(report)
}

/// The end of the report as text.
fn render(report: &TrainReport) -> String {
    let mut text = format!(
        "kept epoch {} -> {} (metadata {})\n",
        report.kept_epoch,
        report.model.display(),
        report.metadata.display()
    );
    if report.test_images == 0 {
        text.push_str("no test set (--split gave it no images)\n");
        return text;
    }
    text.push_str(&format!(
        "test set, {} images, through the classifier plugin's path: accuracy {}\n",
        report.test_images,
        percent(report.test_accuracy)
    ));
    exohal_core::confusion::render(&mut text, &report.test_confusion, "decided", "  ");
    text.push_str(&format!(
        "precision: IS {}, LG {}, DS {}\n",
        percent(report.test_precision["IS"]),
        percent(report.test_precision["LG"]),
        percent(report.test_precision["DS"])
    ));
    text
}
